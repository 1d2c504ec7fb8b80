"""A matrix of damaged inputs over every verb that reads a file or writes a directory.

Each case damages a copy of a good input (truncate, corrupt bytes, delete, the wrong kind of file,
a hostile field) or points a verb's output at a place it cannot write (under a regular file, a
read-only file system), runs the command in process, and asserts what a user is owed: exit 2, one
line on stderr that names the file or value, no traceback, and every file that existed before
byte-identical afterwards. The matrix is generated from the tables below, not written case by case.
(Damaged model directories and ONNX files: tests/test_model_files.py.)
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import trimesh

from asmgrasp.cell import get_cell
from asmgrasp.cli import main

#: A directory on a read-only file system (sysfs is mounted read-only in containers and CI).
READ_ONLY = Path("/sys/kernel")


@pytest.fixture(scope="module")
def good(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Good inputs: gear parts, a shape, a mesh, a small grasp dataset."""
    root = tmp_path_factory.mktemp("good")
    assert (
        main(["parts", "generate", "--family", "gear", "--count", "2", "--seed", "3", "--out", str(root / "parts"), "--quiet"])
        == 0
    )
    assert (
        main(["parts", "generate", "--family", "shape", "--count", "1", "--seed", "3", "--out", str(root / "shapes"), "--quiet"])
        == 0
    )
    ring = trimesh.creation.annulus(r_min=4.0, r_max=20.0, height=8.0, sections=48)
    ring.apply_translation([0, 0, 4.0])
    ring.export(root / "ring.stl")
    (root / "cell.toml").write_text(get_cell("robotiq_2f85").to_toml())
    args = ["collect", "grasps", "--generate", "gear:2", "--trials-per-part", "2", "--seed", "0", "--workers", "1"]
    assert main([*args, "--no-progress", "--out", str(root / "ds")]) == 0
    return root


def _snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(root.rglob("*")) if p.is_file()}


# --- damages: each takes the workspace and returns nothing (it damages files in place) ------------


def _truncate(rel: str, keep: float) -> Callable[[Path], None]:
    def damage(w: Path) -> None:
        f = w / rel
        data = f.read_bytes()
        f.write_bytes(data[: int(len(data) * keep)])

    return damage


def _corrupt(rel: str, at: float) -> Callable[[Path], None]:
    def damage(w: Path) -> None:
        f = w / rel
        data = bytearray(f.read_bytes())
        k = int(len(data) * at)
        n = min(4096, len(data) - k)
        data[k : k + n] = bytes(np.random.default_rng(k).integers(0, 256, n, dtype=np.uint8))
        f.write_bytes(bytes(data))

    return damage


def _delete(rel: str) -> Callable[[Path], None]:
    def damage(w: Path) -> None:
        p = w / rel
        shutil.rmtree(p) if p.is_dir() else p.unlink()

    return damage


def _replace(rel: str, content: bytes) -> Callable[[Path], None]:
    def damage(w: Path) -> None:
        (w / rel).write_bytes(content)

    return damage


def _edit_json(rel: str, key: str, value: Any) -> Callable[[Path], None]:
    def damage(w: Path) -> None:
        data = json.loads((w / rel).read_text())
        data[key] = value
        (w / rel).write_text(json.dumps(data))

    return damage


def _edit_toml(rel: str, old: str, new: str) -> Callable[[Path], None]:
    def damage(w: Path) -> None:
        text = (w / rel).read_text()
        assert old in text, old
        (w / rel).write_text(text.replace(old, new, 1))

    return damage


def _first_chunk(kind: str) -> Callable[[Path], str]:
    def find(w: Path) -> str:
        files = sorted(p for p in (w / "ds" / kind / "c").rglob("*") if p.is_file())
        return str(files[0].relative_to(w))

    return find


def _chunk_damage(kind: str, how: str) -> Callable[[Path], None]:
    def damage(w: Path) -> None:
        rel = _first_chunk(kind)(w)
        {"truncate": _truncate(rel, 0.5), "delete": _delete(rel)}[how](w)

    return damage


PART = "parts/gear_00000.json"
MESH = "ring.stl"
CELL = "cell.toml"

READ_DAMAGES: dict[str, Callable[[Path], None]] = {
    "part-truncated": _truncate(PART, 0.5),
    "part-garbage": _replace(PART, b"\x89PNG\r\n\x1a\n not json"),
    "part-empty": _replace(PART, b""),
    "part-stl-missing": _delete("parts/gear_00000.stl"),
    "part-stl-truncated": _truncate("parts/gear_00000.stl", 0.7),
    "part-mesh-traversal": _edit_json(PART, "mesh", "../../../etc/passwd"),
    "part-unknown-family": _edit_json(PART, "family", "sprocket"),
    "part-negative-volume": _edit_json(PART, "volume", -1),
    "part-com-moved": _edit_json(PART, "center_of_mass", [1.0, 1.0, 1.0]),  # not its pieces': the sim would not use it
    "part-huge-density": _edit_json(PART, "nominal_density", 1e30),
    "part-pieces-not-a-list": _edit_json(PART, "pieces", "none"),
    "mesh-truncated": _truncate(MESH, 0.3),
    "mesh-garbage": _corrupt(MESH, 0.5),  # random bytes in the triangles: NaNs, 1e38 coordinates
    "mesh-empty": _replace(MESH, b""),
    "mesh-missing": _delete(MESH),
    "mesh-json": _replace(MESH, b'{"not": "a mesh"}'),
    "cell-truncated": _truncate(CELL, 0.5),
    "cell-garbage": _replace(CELL, b"\x89PNG\r\n\x1a\n not toml \xff"),
    "cell-empty": _replace(CELL, b""),
    "cell-missing": _delete(CELL),
    "cell-unknown-key": _edit_toml(CELL, "grip_force = 20.0", "grip_force = 20.0\ngrip_torque = 3.0"),
    "cell-negative-force": _edit_toml(CELL, "grip_force = 20.0", "grip_force = -20.0"),
    "cell-opening-under-pads": _edit_toml(CELL, "max_opening = 0.085", "max_opening = 0.01"),
    "cell-nan": _edit_toml(CELL, "hand_mass = 0.925", "hand_mass = nan"),
    "cell-string-number": _edit_toml(CELL, "pad_width = 0.022", 'pad_width = "22 mm"'),
    "cell-bad-pose-model": _edit_toml(CELL, 'pose_error = "exact"', 'pose_error = "kalman"'),
    "dataset-chunk-deleted": _chunk_damage("real", "delete"),
    "dataset-chunk-truncated": _chunk_damage("depth", "truncate"),
    "dataset-no-zarr-json": _delete("ds/zarr.json"),
    "dataset-depth-array-deleted": _delete("ds/depth"),
    "dataset-units-json-garbage": _replace("ds/units.json", b"[{"),
}

#: Which verbs read which damaged input (arguments relative to the workspace ``{w}``).
READERS: dict[str, list[str]] = {
    "part": [
        "plan --part {w}/parts/gear_00000.json --family gear --candidates 50",
        "sim grasp --part {w}/parts/gear_00000.json --grasp 0,0,0,0 --seed 1",
        "sim insert --part {w}/parts/gear_00000.json --grasp 0,0,0,0 --seed 1 --estimate true",
        "sim show --part {w}/parts/gear_00000.json --grasp 0,0,0,0 --seed 1 --out {w}/show.png",
        "parts show {w}/parts --out {w}/sheet.png",
        "evaluate --family gear --parts-dir {w}/parts --trials 1 --candidates 10 --oracle-candidates 1 --workers 1 "
        "--no-progress --out {w}/ev",
    ],
    "mesh": [
        "plan --mesh {w}/ring.stl --family gear --units mm --candidates 50",
        "sim insert --mesh {w}/ring.stl --family gear --units mm --grasp 0,0,0,0 --seed 1 --estimate true",
        "parts import {w}/ring.stl --family gear --units mm --out {w}/imported",
    ],
    "cell": [
        "cell show {w}/cell.toml",
        "plan --part {w}/parts/gear_00000.json --family gear --candidates 50 --cell {w}/cell.toml",
        "sim grasp --part {w}/parts/gear_00000.json --grasp 0,0,0,0 --seed 1 --cell {w}/cell.toml",
        "sim show --part {w}/parts/gear_00000.json --grasp 0,0,0,0 --seed 1 --cell {w}/cell.toml --out {w}/show.png",
        "collect grasps --generate gear:1 --trials-per-part 1 --seed 0 --workers 1 --no-progress --cell {w}/cell.toml "
        "--out {w}/cds",
        "evaluate --family gear --parts 1 --trials 1 --candidates 10 --oracle-candidates 1 --workers 1 --no-progress "
        "--cell {w}/cell.toml --out {w}/ev",
        "evaluate --family gear --parts 1 --trials 1 --candidates 10 --oracle-candidates 1 --workers 1 --no-progress "
        "--world {w}/cell.toml --out {w}/ev",
    ],
    "dataset": [
        "data stats {w}/ds",
        "data stats {w}/ds --json",
        "train gqn --data {w}/ds --out {w}/gqn --epochs 1 --no-progress",
    ],
}


def _read_cases() -> list[tuple[str, str]]:
    cases = []
    for damage in READ_DAMAGES:
        kind = damage.split("-")[0]
        for verb in READERS[kind]:
            if damage in ("part-stl-truncated",) and verb.startswith("parts show"):
                continue
            cases.append((damage, verb))
    return cases


def _run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    capsys.readouterr()
    code = main(args)
    err = capsys.readouterr().err
    return code, [line for line in err.splitlines() if line.strip()]


def _assert_refused(code: int, lines: list[str], *names: str) -> None:
    assert code == 2, lines
    assert len(lines) == 1 and lines[0].startswith("asmgrasp: error: "), lines
    assert "Traceback" not in lines[0]
    assert any(n in lines[0] for n in names), (names, lines[0])


@pytest.mark.parametrize(("damage", "verb"), _read_cases(), ids=[f"{d}|{v.split(' {')[0]}" for d, v in _read_cases()])
def test_a_damaged_input_is_refused_in_one_line(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], damage: str, verb: str
) -> None:
    w = tmp_path / "w"
    shutil.copytree(good, w)
    READ_DAMAGES[damage](w)
    before = _snapshot(w)
    code, lines = _run(verb.format(w=w).split(), capsys)
    if verb.startswith("evaluate") and damage.startswith("part-") and damage != "part-unknown-family":
        names: tuple[str, ...] = ("gear_00000",)
    elif damage.startswith("part-"):
        names = ("gear_00000",)
    elif damage.startswith("mesh-"):
        names = ("ring.stl",)
    elif damage.startswith("cell-"):
        names = ("cell.toml",)
    else:
        names = ("ds",)
    if damage == "part-unknown-family" and verb.startswith(("parts show", "evaluate")):
        # directories skip what is not a part of theirs: the other gear is shown/evaluated
        assert code == 0 or (code == 2 and len(lines) == 1), lines
    else:
        _assert_refused(code, lines, *names)
    after = _snapshot(w)
    assert {k: v for k, v in after.items() if k in before} == before  # nothing that existed was rewritten


WRITERS = {  # verb, with {out} where it writes
    "collect": "collect grasps --generate gear:1 --trials-per-part 1 --seed 0 --workers 1 --no-progress --out {out}",
    "data stats": "data stats {w}/ds --out {out}",
    "train": "train gqn --data {w}/ds --out {out} --epochs 1 --no-progress",
    "evaluate": "evaluate --family gear --parts 1 --trials 1 --candidates 10 --oracle-candidates 1 --workers 1 --no-progress "
    "--out {out}",
    "export": "export --onnx {out}",
    "parts generate": "parts generate --family gear --count 1 --seed 0 --out {out} --quiet",
    "parts import": "parts import {w}/ring.stl --family gear --units mm --out {out}",
    "fixtures generate": "fixtures generate --out {out}",
    "reproduce": "reproduce --scale tiny --out {out} --no-progress",
    "demo": "demo --out {out}",
    "plan --out": "plan --part {w}/parts/gear_00000.json --family gear --candidates 50 --out {out}/plan.png",
    "sim show": "sim show --part {w}/parts/gear_00000.json --grasp 0,0,0,0 --seed 1 --out {out}/show.png",
    "parts show": "parts show {w}/parts --out {out}/sheet.png",
    "fixtures show": "fixtures show --out {out}/fx.png",
}
TARGETS = ("under-a-file", "read-only")


@pytest.mark.parametrize("target", TARGETS)
@pytest.mark.parametrize("verb", sorted(WRITERS))
def test_an_output_that_cannot_be_written_is_refused_before_work(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], verb: str, target: str
) -> None:
    w = tmp_path / "w"
    shutil.copytree(good, w)
    (w / "afile").write_text("a regular file\n")
    out = w / "afile" / "sub" if target == "under-a-file" else READ_ONLY / "asmgrasp-out"
    if target == "read-only" and not READ_ONLY.is_dir():
        pytest.skip(f"no read-only file system at {READ_ONLY}")
    before = _snapshot(w)
    code, lines = _run(WRITERS[verb].format(w=w, out=out).split(), capsys)
    _assert_refused(code, lines, str(out), "afile", str(READ_ONLY))
    assert _snapshot(w) == before  # nothing written, nothing changed


def test_a_damaged_dataset_is_redone_by_the_same_command(good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    w = tmp_path / "w"
    shutil.copytree(good, w)
    from asmgrasp.data.store import Dataset

    digest = Dataset(w / "ds").digest()
    _chunk_damage("depth", "truncate")(w)
    code, lines = _run(["data", "stats", str(w / "ds")], capsys)
    _assert_refused(code, lines, "unit 0 (part gear_00000)")
    args = ["collect", "grasps", "--generate", "gear:2", "--trials-per-part", "2", "--seed", "0", "--workers", "1"]
    assert main([*args, "--no-progress", "--out", str(w / "ds")]) == 0
    assert "redoing 1 damaged unit(s): 0 (gear_00000" in capsys.readouterr().err
    assert Dataset(w / "ds").digest() == digest and Dataset(w / "ds").complete
    # bytes changed in place (same size) are found by --verify, which reads every chunk
    rel = _first_chunk("int")(w)
    data = bytearray((w / rel).read_bytes())
    data[-1] ^= 0xFF
    (w / rel).write_bytes(bytes(data))
    assert main(["data", "stats", str(w / "ds"), "--json"]) in (0, 2)  # the cheap check sees sizes only
    code, lines = _run(["data", "stats", str(w / "ds"), "--verify"], capsys)
    _assert_refused(code, lines, "SHA-256 differs")


# --- pictures are written only over pictures ------------------------------------------------------

PICTURE_WRITERS = {
    "plan --out": "plan --part {w}/parts/gear_00000.json --family gear --candidates 20 --out {out}",
    "sim show": "sim show --part {w}/parts/gear_00000.json --grasp 0,0,0,0 --seed 1 --out {out}",
    "parts show": "parts show {w}/parts --out {out}",
    "fixtures show": "fixtures show --out {out}",
}


def _fifo(w: Path) -> Path:
    import os

    os.mkfifo(w / "pipe.png")
    return w / "pipe.png"


def _symlink(w: Path) -> Path:
    (w / "link.png").symlink_to(w / "parts" / "gear_00000.json")
    return w / "link.png"


def _disguised(w: Path) -> Path:
    shutil.copy(w / "parts" / "gear_00000.json", w / "part.png")
    return w / "part.png"


#: What a hostile --out points at, and the words the refusal must use.
PICTURE_TARGETS: dict[str, tuple[Callable[[Path], Path], str]] = {
    "a-part-file": (lambda w: w / "parts" / "gear_00000.json", "must be a .png"),
    "a-mesh": (lambda w: w / "ring.stl", "must be a .png"),
    "a-part-named-png": (_disguised, "is not a PNG picture"),
    "a-symlink-to-a-part": (_symlink, "symbolic link"),
    "a-fifo": (_fifo, "not a regular file"),
    "a-dataset": (lambda w: w / "ds", "is a directory"),
    "a-new-name-not-png": (lambda w: w / "plan.jpg", "must be a .png"),
}


@pytest.mark.parametrize("target", sorted(PICTURE_TARGETS))
@pytest.mark.parametrize("verb", sorted(PICTURE_WRITERS))
def test_a_picture_is_never_written_over_what_is_not_a_picture(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], verb: str, target: str
) -> None:
    w = tmp_path / "w"
    shutil.copytree(good, w)
    make, words = PICTURE_TARGETS[target]
    out = make(w)
    before = _snapshot(w)
    kinds = {str(p): (p.is_symlink(), p.is_file(), p.is_dir()) for p in w.rglob("*")}
    code, lines = _run(PICTURE_WRITERS[verb].format(w=w, out=out).split(), capsys)
    _assert_refused(code, lines, words)
    assert str(out) in lines[0] or out.name in lines[0]
    assert _snapshot(w) == before
    assert {str(p): (p.is_symlink(), p.is_file(), p.is_dir()) for p in w.rglob("*")} == kinds  # the link and pipe too


def test_a_picture_replaces_a_picture_and_a_device_is_never_touched(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import os
    import stat

    from asmgrasp.io import PNG_MAGIC

    out = tmp_path / "fx.png"
    assert main(["fixtures", "show", "--out", str(out)]) == 0
    first = out.read_bytes()
    assert first.startswith(PNG_MAGIC)
    out.write_bytes(PNG_MAGIC + b"an older picture")
    assert main(["fixtures", "show", "--out", str(out)]) == 0  # a picture is replaced, as a user expects
    assert out.read_bytes() == first
    try:  # a character device of our own (the null device's numbers), never the system's /dev/null
        os.mknod(tmp_path / "dev.png", 0o600 | stat.S_IFCHR, os.makedev(1, 3))
    except (PermissionError, OSError):
        pytest.skip("cannot make a device node here (not root)")
    code, lines = _run(["fixtures", "show", "--out", str(tmp_path / "dev.png")], capsys)
    _assert_refused(code, lines, "not a regular file")
    assert stat.S_ISCHR(os.lstat(tmp_path / "dev.png").st_mode)


# --- output directories are recognised by a marker --------------------------------------------------

DIR_WRITERS = {k: v for k, v in WRITERS.items() if "{out}/" not in v}


def _users_folder(w: Path) -> Path:
    folder = w / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("a user's notes\n")
    shutil.copy(w / "ring.stl", folder / "ring.stl")
    return folder


@pytest.mark.parametrize("target", ["a-users-folder", "a-parts-dir"])
@pytest.mark.parametrize("verb", sorted(DIR_WRITERS))
def test_a_directory_that_is_not_the_verbs_own_is_refused_untouched(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], verb: str, target: str
) -> None:
    if target == "a-parts-dir" and verb in ("parts generate", "parts import", "fixtures generate"):
        pytest.skip("a parts directory is where these write")
    w = tmp_path / "w"
    shutil.copytree(good, w)
    out = _users_folder(w) if target == "a-users-folder" else w / "parts"
    before = _snapshot(w)
    listing = sorted(p.name for p in out.iterdir())
    code, lines = _run(WRITERS[verb].format(w=w, out=out).split(), capsys)
    _assert_refused(code, lines, str(out))
    assert _snapshot(w) == before and sorted(p.name for p in out.iterdir()) == listing  # no marker, nothing added


def test_a_claimed_directory_is_written_again_and_another_kind_is_refused(tmp_path: Path) -> None:
    from asmgrasp.errors import InputError
    from asmgrasp.io import MARKER, claim_output_dir

    out = claim_output_dir(tmp_path / "run", "report", create=True)
    (out / "metrics.json").write_text("{}")
    assert claim_output_dir(out, "report") == out and (out / MARKER).is_file()  # a rerun
    with pytest.raises(InputError, match="is an evaluation report, not a reproduction run"):
        claim_output_dir(out, "run")
    legacy = tmp_path / "legacy"  # written before markers: recognised by what it holds
    legacy.mkdir()
    for name in ("metrics.json", "trials.jsonl", "report.md", "variants.png"):
        (legacy / name).write_text("x")
    assert claim_output_dir(legacy, "report") == legacy
    (out / MARKER).write_text("not json")
    with pytest.raises(InputError, match=r"marker \.asmgrasp is damaged"):
        claim_output_dir(out, "report")


def test_parts_import_never_overwrites_its_own_mesh_or_another_part(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    w = tmp_path / "w"
    shutil.copytree(good, w)
    folder = w / "cad"
    folder.mkdir()
    shutil.copy(w / "ring.stl", folder / "ring.stl")
    before = _snapshot(w)
    code, lines = _run(
        ["parts", "import", str(folder / "ring.stl"), "--family", "gear", "--units", "mm", "--out", str(folder)], capsys
    )
    _assert_refused(code, lines, str(folder))
    assert _snapshot(w) == before
    args = ["parts", "import", str(w / "ring.stl"), "--family", "gear", "--units", "mm", "--out", str(w / "parts")]
    assert main([*args, "--name", "gear_00000"]) == 2  # a generated part of that name: not replaced
    assert "already a part made from another mesh" in capsys.readouterr().err
    assert _snapshot(w) == before
    assert main(args) == 0 and main(args) == 0  # the same mesh again replaces its own part
    assert main([*args, "--name", "gear_00000", "--force"]) == 0
    assert _snapshot(w)["parts/gear_00000.json"] != before["parts/gear_00000.json"]


# --- meshes the reader refuses, in every reader ------------------------------------------------------


def _ply(faces: str, vertices: int = 4) -> bytes:
    head = (
        f"ply\nformat ascii 1.0\nelement vertex {vertices}\nproperty float x\nproperty float y\nproperty float z\n"
        f"element face {len(faces.strip().splitlines())}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    return (head + "0 0 0\n20 0 0\n0 20 0\n0 0 20\n" + faces).encode()


def _stl(mesh: trimesh.Trimesh) -> bytes:
    return bytes(trimesh.exchange.stl.export_stl(mesh))


def _two_boxes(gap: float) -> bytes:
    a = trimesh.creation.box([20.0, 20.0, 10.0])
    b = a.copy()
    b.apply_translation([20.0 + gap, 5.0, 0.0])
    both = trimesh.util.concatenate([a, b])
    both.apply_translation([0, 0, 5.0])
    return _stl(both)


BAD_MESHES: dict[str, tuple[str, bytes, str]] = {  # file name, bytes, what the one line must say
    "ply-index-999": ("bad.ply", _ply("3 0 1 2\n3 0 1 999\n3 0 2 3\n3 1 2 3\n"), "refer to vertices it does not have"),
    "ply-index-negative": ("bad.ply", _ply("3 0 1 2\n3 0 -5 2\n3 0 2 3\n3 1 2 3\n"), "refer to vertices it does not have"),
    "stl-binary-garbage": ("bad.stl", bytes(np.random.default_rng(5).integers(0, 256, 5000, dtype=np.uint8)), "bad.stl"),
    "obj-binary-garbage": ("bad.obj", bytes(np.random.default_rng(6).integers(0, 256, 5000, dtype=np.uint8)), "bad.obj"),
    "self-intersecting": ("bad.stl", _two_boxes(-10.0), "intersects itself"),
    "two-bodies": ("bad.stl", _two_boxes(30.0), "holds 2 separate bodies"),
    "obj-vertex-zero": ("bad.obj", b"v 0 0 0\nv 20 0 0\nv 0 20 0\nv 0 0 20\nf 0 1 2\nf 0 1 3\nf 0 2 3\nf 1 2 3\n", "vertex 0"),
    "ply-version-2": ("bad.ply", _ply("3 0 1 2\n3 0 1 3\n3 0 2 3\n3 1 2 3\n").replace(b"ascii 1.0", b"ascii 2.0"), "version"),
    "ply-cut-short": ("bad.ply", _ply("3 0 2 1\n3 0 1 3\n3 0 3 2\n").replace(b"element face 3", b"element face 40"), "cut short"),
}

MESH_READERS = [
    "plan --mesh {m} --family gear --units mm --candidates 20",
    "sim insert --mesh {m} --family gear --units mm --grasp 0,0,0,0 --seed 1 --estimate true",
    "parts import {m} --family gear --units mm --out {w}/imported",
    "tasks import {m} --units mm --part {w}/parts/shape_00000.json --out {w}/task",  # the fixture's mesh
]


@pytest.mark.parametrize("verb", MESH_READERS, ids=[v.split(" {")[0].split(" --")[0] for v in MESH_READERS])
@pytest.mark.parametrize("case", sorted(BAD_MESHES))
def test_a_bad_mesh_is_refused_in_one_line_by_every_reader(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, verb: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    import warnings

    monkeypatch.setenv("ASMGRASP_CACHE", str(tmp_path / "cache"))
    name, data, words = BAD_MESHES[case]
    mesh = tmp_path / name
    mesh.write_bytes(data)
    if "tasks import" in verb:  # a good part for the bad fixture
        from asmgrasp.parts import generate_part
        from asmgrasp.parts.files import write_part
        from asmgrasp.parts.registry import FAMILIES

        (tmp_path / "parts").mkdir()
        write_part(generate_part(FAMILIES["shape"], 0, 0), tmp_path / "parts")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning reaches the user before the one line
        code, lines = _run(verb.format(m=mesh, w=tmp_path).split(), capsys)
    _assert_refused(code, lines, words)
    assert name in lines[0]
    assert mesh.read_bytes() == data and not (tmp_path / "imported" / "bad.json").exists()
    assert not (tmp_path / "task").exists()


def test_two_bodies_import_with_body_largest_and_a_closed_bore_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("ASMGRASP_CACHE", str(tmp_path / "cache"))
    small = trimesh.creation.box([10.0, 10.0, 10.0])
    small.apply_translation([60.0, 0, 5.0])
    ring = trimesh.creation.annulus(r_min=4.0, r_max=20.0, height=8.0, sections=48)
    ring.apply_translation([0, 0, 4.0])
    (tmp_path / "two.stl").write_bytes(_stl(trimesh.util.concatenate([ring, small])))
    args = ["parts", "import", str(tmp_path / "two.stl"), "--family", "gear", "--units", "mm", "--out", str(tmp_path / "p")]
    code, lines = _run(args, capsys)
    _assert_refused(code, lines, "holds 2 separate bodies (1: 40.0 x 40.0 x 8.0 mm")
    assert main([*args, "--body", "largest"]) == 0
    out = capsys.readouterr()
    assert "kept body 1 of 2 (40.0 x 40.0 x 8.0 mm)" in out.err and "bore 7.98 mm" in out.err
    (tmp_path / "ring.stl").write_bytes(_stl(ring))
    bad = ["parts", "import", str(tmp_path / "ring.stl"), "--family", "gear", "--units", "mm", "--out", str(tmp_path / "q")]
    code, lines = _run([*bad, "--insertion-frame", "12,0,0", "--bore", "8"], capsys)  # the frame in the wall
    _assert_refused(code, lines, "leave 0.00 mm of its 8.00 mm bore clear")


def test_a_pipe_named_like_a_mesh_is_refused_not_read(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    os.mkfifo(tmp_path / "pipe.stl")
    cmd = [sys.executable, "-m", "asmgrasp", "parts", "import", str(tmp_path / "pipe.stl"), "--family", "gear"]
    run = subprocess.run([*cmd, "--out", str(tmp_path / "p")], capture_output=True, text=True, timeout=120)
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    _assert_refused(run.returncode, lines, "is not a regular file")


# --- values that would be taken silently -------------------------------------------------------------

VALUE_CASES = {  # arguments ({w}: the workspace), what the one line must say
    "frame-huge": ("parts import {w}/ring.stl --family gear --units mm --insertion-frame 0,0,0,1e30 --out {w}/p", "YAW"),
    "frame-far": ("parts import {w}/ring.stl --family gear --units mm --insertion-frame 5000,0,0 --out {w}/p", "X must be"),
    "pose-with-part": ("plan --part {w}/parts/gear_00000.json --family gear --pose 0.1,0,0", "--pose is for --mesh"),
    "frame-with-part": (
        "plan --part {w}/parts/gear_00000.json --family gear --insertion-frame 0,0,0",
        "--insertion-frame is for",
    ),
    "units-with-part": (
        "sim insert --part {w}/parts/gear_00000.json --grasp 0,0,0,0 --seed 1 --estimate true --units mm",
        "--units is for --mesh",
    ),
    "sim-family-mismatch": (
        "sim insert --part {w}/parts/gear_00000.json --family bracket --grasp 0,0,0,0 --seed 1 --estimate true",
        "does not match the part",
    ),
    "grasp-under-the-table": ("sim grasp --part {w}/parts/gear_00000.json --grasp 0,0,-0.3,0 --seed 1", "inside the table"),
    "insert-under-the-table": (
        "sim insert --part {w}/parts/gear_00000.json --grasp 0,0,-0.05,0 --seed 1 --estimate true",
        "inside the table",
    ),
    "pose-before-import": ("plan --mesh {w}/ring.stl --family gear --units mm --pose 9,0,0", "--pose X"),
    "verify-over-range": ("plan --part {w}/parts/gear_00000.json --family gear --verify 65", "--verify must be"),
    "max-faces": ("parts import {w}/ring.stl --family gear --units mm --max-faces 10 --out {w}/p", "--max-faces"),
    "feature-not-there": (  # the ring as a fixture has one feature, its bore
        "tasks import {w}/ring.stl --units mm --part {w}/parts/gear_00000.json --decompose slice --feature 7 --out {w}/p",
        "--feature 7: ",
    ),
    "frame-below-the-table": (
        "tasks import {w}/ring.stl --units mm --part {w}/parts/gear_00000.json --decompose slice --frame 0,0,-50 --out {w}/p",
        "below the table",
    ),
    "frame-far-away": (
        "tasks import {w}/ring.stl --units mm --part {w}/parts/gear_00000.json --decompose slice --frame 1000,0,5 --out {w}/p",
        "from the nearest mating feature",
    ),
    "depth-beside-frame": (
        "tasks import {w}/ring.stl --units mm --part {w}/parts/gear_00000.json --decompose slice --frame 0,0,5 --depth 3 "
        "--out {w}/p",
        "--depth is for --frame auto",
    ),
    "features-depth-without-part": ("tasks features {w}/ring.stl --units mm --depth 5", "give --part too"),
    "search-negative-force": ("plan --part {w}/parts/gear_00000.json --search spiral:force=-1", "the search's force"),
    "search-negative-twist": (
        "evaluate --family gear --parts 1 --trials 1 --search spiral:twist=-0.5 --out {w}/p",
        "the search's twist",
    ),
    "search-negative-turn": (
        "plan --task {w}/nowhere --search spiral:turn=-0.2 --out {w}/p.png",
        "the search's turn",
    ),
    "search-unknown-key": (
        "evaluate --family gear --parts 1 --trials 1 --search spiral:spin=1 --out {w}/p",
        "--search 'spiral:spin=1'",
    ),
    "search-pitch-over-radius": (
        "tasks import {w}/ring.stl --units mm --part {w}/parts/gear_00000.json --search spiral:pitch=0.005 --out {w}/p",
        "the search's pitch",
    ),
    "body-word": ("parts import {w}/ring.stl --family gear --units mm --body smallest --out {w}/p", "--body must be"),
    "body-of-one": ("parts import {w}/ring.stl --family gear --units mm --body 3 --out {w}/p", "holds one body"),
    "bore-on-a-shape": ("parts import {w}/ring.stl --family shape --units mm --bore 8 --out {w}/p", "--bore is for"),
    "name-dotdot": ("parts import {w}/ring.stl --family gear --units mm --name .. --out {w}/p", "--name must be"),
    "generate-huge": (
        "collect grasps --generate gear:99999999999 --trials-per-part 1 --seed 0 --workers 1 --out {w}/p",
        "--generate gear's count",
    ),
    "address-without-ray": (
        "collect grasps --generate gear:1 --trials-per-part 1 --seed 0 --workers 1 --address 127.0.0.1:1 --out {w}/p",
        "needs --backend ray",
    ),
    "train-init-not-a-model": ("train gdn --data {w}/ds --init {w}/ds --out {w}/p --epochs 1", "is not a model directory"),
}


@pytest.mark.parametrize("case", sorted(VALUE_CASES))
def test_a_value_that_would_be_ignored_or_clamped_is_refused(
    good: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("ASMGRASP_CACHE", str(tmp_path / "cache"))
    w = tmp_path / "w"
    shutil.copytree(good, w)
    before = _snapshot(w)
    args, words = VALUE_CASES[case]
    code, lines = _run(args.format(w=w).split(), capsys)
    _assert_refused(code, lines, words)
    assert _snapshot(w) == before and not (w / "p").exists()


# --- locate: a real camera's files, refused in one line -----------------------------------------------

#: The camera of the locate scene: a small image, looking straight down at a table 0.6 m away.
LW, LH, LF = 96, 72, 300.0
LK = [LF, 0.0, (LW - 1) / 2, 0.0, LF, (LH - 1) / 2, 0.0, 0.0, 1.0]
IMAGE_TOPIC = "/camera/depth/image_rect_raw"
INFO_TOPIC = "/camera/depth/camera_info"


def _png(path: Path, values: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(values).save(path)


def _locate_bag(path: Path, depth_mm: np.ndarray, image: bool = True) -> None:
    """A ROS 2 bag (sqlite3) as rosbags' Writer writes it: the camera's CameraInfo and, with
    ``image``, its 16UC1 depth image."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    t = ts.types
    header = t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=100, nanosec=0), frame_id="camera")
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    info = t["sensor_msgs/msg/CameraInfo"](
        header=header,
        height=LH,
        width=LW,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=np.array(LK),
        r=np.eye(3).ravel(),
        p=np.zeros(12),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )
    messages: list[tuple[str, Any]] = [(INFO_TOPIC, info)]
    if image:
        data = depth_mm.astype("<u2").view(np.uint8).reshape(-1)
        kw = {"height": LH, "width": LW, "encoding": "16UC1", "is_bigendian": 0, "step": 2 * LW, "data": data}
        messages.append((IMAGE_TOPIC, t["sensor_msgs/msg/Image"](header=header, **kw)))
    with Writer(path, version=9) as writer:
        conns: dict[str, Any] = {}
        for i, (topic, msg) in enumerate(messages):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msg.__msgtype__, typestore=ts)
            writer.write(conns[topic], 100 * 10**9 + i * 10**6, ts.serialize_cdr(msg, msg.__msgtype__))


@pytest.fixture(scope="module")
def camera_scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A locate request's files, good and damaged: a 40 x 40 x 20 mm box (an STL in mm) on a table
    0.6 m below the camera, as a 16-bit PNG (mm) with BOP's camera.json, and as a ROS 2 bag."""
    root = tmp_path_factory.mktemp("camera")
    box = trimesh.creation.box([40.0, 40.0, 20.0])
    box.export(root / "box.stl")
    u, v = np.meshgrid(np.arange(LW), np.arange(LH))
    x, y = (u - LK[2]) * 0.58 / LF, (v - LK[5]) * 0.58 / LF
    depth = np.full((LH, LW), 600, np.uint16)  # mm
    depth[(abs(x) < 0.02) & (abs(y) < 0.02)] = 580  # the box's top
    _png(root / "depth.png", depth)
    (root / "camera.json").write_text(json.dumps({"cam_K": LK, "width": LW, "height": LH, "depth_scale": 1.0}))
    _locate_bag(root / "bag", depth)
    # damaged and wrong inputs
    _png(root / "table.png", np.full((LH, LW), 600, np.uint16))  # no part in view
    _png(root / "small.png", np.full((60, 80), 600, np.uint16))  # another camera's size
    holes = np.zeros_like(depth)
    holes[:5, :5] = 600
    _png(root / "holes.png", holes)  # measured only in a corner
    np.save(root / "nan.npy", np.full((LH, LW), np.nan, np.float32))
    (root / "camera_50mm.json").write_text(json.dumps({"cam_K": LK, "width": LW, "height": LH, "depth_scale": 50.0}))
    _png(root / "empty_mask.png", np.zeros((LH, LW), np.uint8))
    np.save(root / "empty_mask.npy", np.zeros((LH, LW), bool))
    _png(root / "small_mask.png", np.full((60, 80), 255, np.uint8))
    _png(root / "mask.png", np.full((LH, LW), 255, np.uint8))
    _locate_bag(root / "info_only_bag", depth, image=False)
    (root / "not_a_camera.json").write_text(json.dumps({"fov": 60, "name": "camera"}))
    (root / "not_a_camera.yaml").write_text("- 1\n- 2\n")
    (root / "not_a_mesh.stl").write_text(json.dumps({"not": "a mesh"}))
    (root / "empty.stl").write_bytes(b"")
    return root


GOOD_CAMERA = "--camera {w}/camera.json --mesh {w}/box.stl --units mm"
#: ``asmgrasp locate`` arguments ({w}: the workspace), then what the one line must say (the value named).
LOCATE_CASES: dict[str, tuple[str, ...]] = {
    "depth-size-differs": (
        f"--depth {{w}}/small.png {GOOD_CAMERA}",
        "small.png",
        "is 80x60 pixels (width x height) but its camera's image is 96x72",
    ),
    "depth-scale-table-at-30-m": (
        f"--depth {{w}}/depth.png {GOOD_CAMERA} --depth-scale 0.05",
        "depth.png (16-bit PNG; 0.05 m per unit given)",
        "the depth scale 0.05 m per unit puts the median depth at 30.0 m",
    ),
    "camera-depth-scale-table-at-30-m": (
        "--depth {w}/depth.png --camera {w}/camera_50mm.json --mesh {w}/box.stl --units mm",
        "camera_50mm.json",
        "the depth scale 0.05 m per unit puts the median depth at 30.0 m",
    ),
    "depth-all-nan": (
        f"--depth {{w}}/nan.npy {GOOD_CAMERA}",
        "nan.npy",
        "has no measurement: all 6,912 pixels are NaN, inf, 0 or negative",
    ),
    "roi-empty": (f"--depth {{w}}/depth.png {GOOD_CAMERA} --roi 10,10,0,5", "the ROI '10,10,0,5' is empty"),
    "roi-not-four-numbers": (
        f"--depth {{w}}/depth.png {GOOD_CAMERA} --roi 10,10,20",
        "X,Y,W,H in pixels (4 numbers), got '10,10,20'",
    ),
    "roi-outside-the-image": (
        f"--depth {{w}}/depth.png {GOOD_CAMERA} --roi 200,200,10,10",
        "the ROI '200,200,10,10' lies outside the 96x72 image",
    ),
    "roi-left-of-the-image": (
        f"--depth {{w}}/depth.png {GOOD_CAMERA} --roi -50,-50,10,10",
        "the ROI '-50,-50,10,10' lies outside",
    ),
    "roi-without-measurement": (
        f"--depth {{w}}/holes.png {GOOD_CAMERA} --roi 40,30,10,10",
        "the ROI '40,30,10,10' holds no depth measurement",
    ),
    "mask-empty": (f"--depth {{w}}/depth.png {GOOD_CAMERA} --mask {{w}}/empty_mask.png", "empty_mask.png' has no nonzero pixel"),
    "mask-empty-npy": (
        f"--depth {{w}}/depth.png {GOOD_CAMERA} --mask {{w}}/empty_mask.npy",
        "empty_mask.npy' has no nonzero pixel",
    ),
    "mask-another-size": (
        f"--depth {{w}}/depth.png {GOOD_CAMERA} --mask {{w}}/small_mask.png",
        "small_mask.png' is 80x60 pixels (width x height); the depth image is 96x72",
    ),
    "roi-and-mask": (
        f"--depth {{w}}/depth.png {GOOD_CAMERA} --roi 1,1,20,20 --mask {{w}}/mask.png",
        "argument --mask: not allowed with argument --roi",
    ),
    "bag-without-the-topic": (
        "--depth {w}/bag --topic /camera/color/image_raw --mesh {w}/box.stl --units mm",
        f"no topic /camera/color/image_raw in bag '{{w}}/bag'; its image topics: {IMAGE_TOPIC}",
    ),
    "bag-topic-not-an-image": (
        f"--depth {{w}}/bag --topic {INFO_TOPIC} --mesh {{w}}/box.stl --units mm",
        f"topic {INFO_TOPIC} of bag '{{w}}/bag' is sensor_msgs/msg/CameraInfo; expected sensor_msgs/msg/Image",
    ),
    "bag-without-an-image": (
        "--depth {w}/info_only_bag --mesh {w}/box.stl --units mm",
        "bag '{w}/info_only_bag' has no sensor_msgs/msg/Image topic",
    ),
    "camera-not-a-camera": (
        "--depth {w}/depth.png --camera {w}/not_a_camera.json --mesh {w}/box.stl --units mm",
        "not_a_camera.json' is neither BOP's camera.json",
    ),
    "camera-a-list": (
        "--depth {w}/depth.png --camera {w}/not_a_camera.yaml --mesh {w}/box.stl --units mm",
        "not_a_camera.yaml' holds a list of 2; expected a mapping",
    ),
    "camera-a-depth-image": (
        "--depth {w}/depth.png --camera {w}/depth.png --mesh {w}/box.stl --units mm",
        "camera file '{w}/depth.png' is not UTF-8 text; expected JSON or YAML",
    ),
    "camera-three-numbers": (
        "--depth {w}/depth.png --camera 300,300,47.5 --mesh {w}/box.stl --units mm",
        "the camera '300,300,47.5' has 3 numbers; expected fx,fy,cx,cy",
    ),
    "camera-missing": ("--depth {w}/depth.png --mesh {w}/box.stl --units mm", "no camera: give --camera"),
    "mesh-not-a-mesh": (
        "--depth {w}/depth.png --camera {w}/camera.json --mesh {w}/not_a_mesh.stl",
        "not_a_mesh.stl",
        "no triangle mesh",
    ),
    "mesh-empty": ("--depth {w}/depth.png --camera {w}/camera.json --mesh {w}/empty.stl", "empty.stl", "no triangle mesh"),
    "mesh-a-depth-image": (
        "--depth {w}/depth.png --camera {w}/camera.json --mesh {w}/depth.png",
        "cannot read mesh '{w}/depth.png'",
    ),
    "mesh-units-unknown": (
        "--depth {w}/depth.png --camera {w}/camera.json --mesh {w}/box.stl --units furlong",
        "--units",
        "'furlong'",
    ),
}


def _locate(args: str, w: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str], str]:
    """``asmgrasp locate ARGS`` through the command line's main: the exit status (argparse's
    refusals included), stderr's lines, stdout."""
    import warnings

    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning reaches the user before the one line
        try:
            code = main(["locate", *args.format(w=w).split()])
        except SystemExit as exc:  # argparse's usage errors
            code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, [line for line in out.err.splitlines() if line.strip()], out.out


@pytest.mark.parametrize("out", ["new", "older-picture"])
@pytest.mark.parametrize("case", sorted(LOCATE_CASES))
def test_locate_refuses_a_bad_input_in_one_line_and_writes_nothing(
    camera_scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], case: str, out: str
) -> None:
    from asmgrasp.io import PNG_MAGIC

    w = tmp_path / "w"
    shutil.copytree(camera_scene, w)
    picture = w / "located.png"
    if out == "older-picture":
        picture.write_bytes(PNG_MAGIC + b"an older picture")
    before = _snapshot(w)
    args, *words = LOCATE_CASES[case]
    code, lines, printed = _locate(f"{args} --out {{w}}/located.png", w, capsys)
    _assert_refused(code, lines, words[0].format(w=w))
    assert all(part.format(w=w) in lines[0] for part in words), (words, lines[0])
    assert printed == ""
    assert _snapshot(w) == before  # no picture written, none replaced, no input touched
    assert picture.exists() == (out == "older-picture")


@pytest.mark.parametrize("depth", ["depth.png", "bag"])
def test_locate_answers_on_the_good_inputs(
    camera_scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], depth: str
) -> None:
    """The inputs the cases above damage are good: the box is located, its picture written."""
    from asmgrasp.io import PNG_MAGIC

    camera = "--camera {w}/camera.json" if depth.endswith(".png") else ""
    args = f"--depth {{w}}/{depth} {camera} --mesh {{w}}/box.stl --units mm --json --out {tmp_path}/located.png"
    code, lines, printed = _locate(args, camera_scene, capsys)
    assert code == 0 and lines == []
    answer = json.loads(printed)
    assert answer["pose"] is not None
    np.testing.assert_allclose(np.asarray(answer["pose"])[:3, 3], [0.0, 0.0, 0.59], atol=0.002)  # the box's centre
    assert (tmp_path / "located.png").read_bytes().startswith(PNG_MAGIC)


def test_locate_answers_not_located_when_the_part_is_not_in_view(
    camera_scene: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A depth image of only a table is no error: the answer is "not located", not trusted, with a
    reason, exit 0, nothing on stderr."""
    args = f"--depth {{w}}/table.png {GOOD_CAMERA}"
    code, lines, printed = _locate(args, camera_scene, capsys)
    assert code == 0 and lines == []
    assert printed.startswith("not located: ") and len(printed.strip()) > len("not located: ")
    code, lines, printed = _locate(f"{args} --json", camera_scene, capsys)
    assert code == 0 and lines == []
    answer = json.loads(printed)
    assert answer["pose"] is None and answer["trusted"] is False and answer["reason"]
    assert "table.png" in answer["sources"]["depth"]
