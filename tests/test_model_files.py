"""Damaged model files end in one line ``asmgrasp: error: ...`` naming the file and exit 2, never a
traceback, and nothing is rewritten (issue 15).

A matrix of damages is generated over the files of a copy of the shipped models (and of their ONNX
export): truncations to several lengths, random bytes in the header and in the body, a header
claiming 2^60 bytes, deleted files, weights swapped between networks, broken configs. Each damaged
copy goes through the command line in process (``plan --models``, ``plan --onnx``, ``export
--models``, ``evaluate --models``, ``train --init``, ``collect insertions --estimate``).
"""

from __future__ import annotations

import json
import random
import shutil
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from asmgrasp.cli import main
from asmgrasp.models.io import WEIGHTS_DIGEST, load_model, save_model, shipped_models_dir
from asmgrasp.parts import generate_part, get_family, write_part

NETWORKS = ("gqn", "gdn", "iqn_bracket", "iqn_gear", "iqn_shape")
WHITESPACE = b" \t\r\n"


@dataclass(frozen=True)
class Damage:
    """What is done to a copy of a models (or ONNX export) directory, and the file it damages."""

    id: str
    file: str  # relative to the directory: the file the message must name
    apply: Callable[[Path], None]
    also: str | None = None  # another file the message must name (weights that do not fit a config)


# --- the damages ---------------------------------------------------------------------------------------


def _truncate(rel: str, size: int | Callable[[bytes], int]) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        data = (root / rel).read_bytes()
        n = size(data) if callable(size) else size
        (root / rel).write_bytes(data[:n])

    return apply


def _replace(rel: str, make: Callable[[bytes], bytes]) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        (root / rel).write_bytes(make((root / rel).read_bytes()))

    return apply


def _delete(rel: str) -> Callable[[Path], None]:
    return lambda root: (root / rel).unlink()


def _copy(src: str, dst: str) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        shutil.copyfile(root / src, root / dst)

    return apply


def _nothing(root: Path) -> None:
    """A damage done by hand in the test."""


def _swap(a: str, b: str) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        x, y = (root / a).read_bytes(), (root / b).read_bytes()
        (root / a).write_bytes(y)
        (root / b).write_bytes(x)

    return apply


def _header_end(data: bytes) -> int:
    return 8 + int.from_bytes(data[:8], "little")


def _corrupt(data: bytes, positions: list[int], rng: random.Random) -> bytes:
    out = bytearray(data)
    for p in positions:
        out[p] = (out[p] + rng.randrange(1, 256)) % 256
    return bytes(out)


def _corrupt_header(seed: int, count: int) -> Callable[[bytes], bytes]:
    """``count`` random bytes of the length field or of the header's JSON changed (not its padding:
    a space turned into a tab would leave the file as good as it was)."""

    def make(data: bytes) -> bytes:
        rng = random.Random(seed)
        spots = [p for p in range(_header_end(data)) if p < 8 or data[p] not in WHITESPACE]
        return _corrupt(data, rng.sample(spots, count), rng)

    return make


def _corrupt_body(seed: int, count: int) -> Callable[[bytes], bytes]:
    def make(data: bytes) -> bytes:
        rng = random.Random(seed)
        return _corrupt(data, rng.sample(range(_header_end(data), len(data)), count), rng)

    return make


def _corrupt_anywhere(seed: int, count: int) -> Callable[[bytes], bytes]:
    def make(data: bytes) -> bytes:
        rng = random.Random(seed)
        return _corrupt(data, rng.sample(range(len(data)), count), rng)

    return make


def _nan_in_body(data: bytes) -> bytes:
    at = _header_end(data) + 4 * 17
    return data[:at] + struct.pack("<f", float("nan")) + data[at + 4 :]


def _constant(data: bytes) -> Callable[[bytes], bytes]:
    return lambda old: data


def _random_bytes(seed: int) -> Callable[[bytes], bytes]:
    return lambda data: random.Random(seed).randbytes(len(data))


def _edit_json(rel: str, edit: Callable[[dict], object]) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        config = json.loads((root / rel).read_text())
        (root / rel).write_text(json.dumps(edit(config)))

    return apply


def _set(config: dict, key: str, value: object) -> dict:
    out = json.loads(json.dumps(config))
    *path, last = key.split(".")
    where = out
    for k in path:
        where = where[k]
    if value is _DROP:
        del where[last]
    else:
        where[last] = value
    return out


_DROP = object()


def weights_damages(net: str) -> Iterator[Damage]:
    """Damages of ``net/model.safetensors`` the loader must catch from the layout alone."""
    w = f"{net}/model.safetensors"
    for n in (0, 1, 7, 8, 9, 100):
        yield Damage(f"{net}-weights-truncated-{n}", w, _truncate(w, n))
    yield Damage(f"{net}-weights-truncated-in-header", w, _truncate(w, lambda d: _header_end(d) - 3))
    yield Damage(f"{net}-weights-header-only", w, _truncate(w, _header_end))
    yield Damage(f"{net}-weights-truncated-half", w, _truncate(w, lambda d: len(d) // 2))
    yield Damage(f"{net}-weights-truncated-last-byte", w, _truncate(w, lambda d: len(d) - 1))
    yield Damage(f"{net}-weights-empty", w, _replace(w, lambda d: b""))
    yield Damage(f"{net}-weights-random", w, _replace(w, _random_bytes(len(net))))
    yield Damage(f"{net}-weights-header-2^60", w, _replace(w, lambda d: struct.pack("<Q", 2**60) + d[8:]))
    yield Damage(f"{net}-weights-header-length-0", w, _replace(w, lambda d: struct.pack("<Q", 0) + d[8:]))
    yield Damage(f"{net}-weights-appended", w, _replace(w, lambda d: d + b"\0\0\0\0"))
    yield Damage(f"{net}-weights-nan", w, _replace(w, _nan_in_body))
    yield Damage(f"{net}-weights-not-safetensors", w, _replace(w, lambda d: b"\x89PNG\r\n\x1a\n" + d[8:]))
    for seed in range(6):
        count = 1 + seed % 3
        yield Damage(f"{net}-weights-header-{count}-bytes-seed{seed}", w, _replace(w, _corrupt_header(seed, count)))


def config_damages(net: str) -> Iterator[Damage]:
    c = f"{net}/config.json"
    for n in (0, 1, 20):
        yield Damage(f"{net}-config-truncated-{n}", c, _truncate(c, n))
    yield Damage(f"{net}-config-truncated-last-byte", c, _truncate(c, lambda d: len(d) - 1))
    yield Damage(f"{net}-config-not-utf8", c, _replace(c, lambda d: b"\xff\xfe" + d))
    yield Damage(f"{net}-config-binary", c, _replace(c, _random_bytes(7)))
    yield Damage(f"{net}-config-nested", c, _replace(c, lambda d: b"[" * 100_000))
    for i, text in enumerate((b"[1, 2]", b"null", b'"net"', b"3.5")):
        yield Damage(f"{net}-config-not-an-object-{i}", c, _replace(c, _constant(text)))
    edits: dict[str, Callable[[dict], object]] = {
        "no-net": lambda x: _set(x, "net", _DROP),
        "net-a-list": lambda x: _set(x, "net", []),
        "net-no-kind": lambda x: _set(x, "net.kind", _DROP),
        "net-kind-unknown": lambda x: _set(x, "net.kind", "xqn"),
        "net-width-string": lambda x: _set(x, "net.width", "32"),
        "net-width-zero": lambda x: _set(x, "net.width", 0),
        "net-width-huge": lambda x: _set(x, "net.width", 10**12),
        "net-width-other": lambda x: _set(x, "net.width", 16),
        "net-hidden-other": lambda x: _set(x, "net.hidden", 64),
        "net-vector-other": lambda x: _set(x, "net.vector", 3),
        "net-outputs-other": lambda x: _set(x, "net.outputs", 2),
        "net-context-flipped": lambda x: _set(x, "net.context", not x["net"]["context"]),
        "net-uncertainty-string": lambda x: _set(x, "net.uncertainty", "yes"),
        "net-unknown-key": lambda x: _set(x, "net.depth", 3),
        "net-family-unknown": lambda x: _set(x, "net.family", "sprocket"),
        "net-thresholds-string": lambda x: _set(x, "net.thresholds", "1,2"),
        "format": lambda x: _set(x, "format", "pytorch"),
        "version": lambda x: _set(x, "version", 2),
        "weights-digest": lambda x: _set(x, WEIGHTS_DIGEST, "0" * 64),
    }
    for name, edit in edits.items():
        yield Damage(f"{net}-config-{name}", c, _edit_json(c, edit))
    yield Damage(f"{net}-config-deleted", c, _delete(c))


def models_damages() -> Iterator[Damage]:
    for net in NETWORKS:
        every = net in ("gqn", "gdn", "iqn_gear")  # the other two IQNs: a sample (the same code reads them)
        for damage in weights_damages(net):
            if every or any(k in damage.id for k in ("truncated-half", "2^60", "header-1-bytes-seed0", "random")):
                yield damage
        yield Damage(f"{net}-weights-deleted", f"{net}/model.safetensors", _delete(f"{net}/model.safetensors"))
    for net in ("gqn", "gdn", "iqn_gear"):
        yield from config_damages(net)
    # weights of one network under another's config: they do not fit it
    for a, b in (("gqn", "gdn"), ("gdn", "gqn"), ("iqn_gear", "iqn_shape"), ("iqn_bracket", "iqn_gear"), ("gqn", "iqn_gear")):
        weights = f"{b}/model.safetensors"
        yield Damage(f"{a}-weights-in-{b}", weights, _copy(f"{a}/model.safetensors", weights), also=f"{b}/config.json")
    yield Damage(
        "gqn-gdn-weights-swapped",
        "gqn/model.safetensors",  # the first of the two the planner loads
        _swap("gqn/model.safetensors", "gdn/model.safetensors"),
        also="gqn/config.json",
    )
    yield Damage(
        "gdn-config-in-gqn",
        "gqn/config.json",
        _copy("gdn/config.json", "gqn/config.json"),  # named: it holds a GDN
    )


MODELS_DAMAGES = list(models_damages())


def onnx_damages() -> Iterator[Damage]:
    for name in ("gqn", "gdn", "iqn_gear"):
        o, j = f"{name}.onnx", f"{name}.json"
        for n in (0, 1, 10, 200):
            yield Damage(f"{name}-onnx-truncated-{n}", o, _truncate(o, n))
        yield Damage(f"{name}-onnx-truncated-half", o, _truncate(o, lambda d: len(d) // 2))
        yield Damage(f"{name}-onnx-truncated-last-byte", o, _truncate(o, lambda d: len(d) - 1))
        yield Damage(f"{name}-onnx-random", o, _replace(o, _random_bytes(3)))
        yield Damage(f"{name}-onnx-text", o, _replace(o, lambda d: b"not an onnx model\n"))
        for seed in range(3):
            yield Damage(f"{name}-onnx-bytes-seed{seed}", o, _replace(o, _corrupt_anywhere(seed, 3)))
        yield Damage(f"{name}-onnx-deleted", o, _delete(o))
        yield Damage(f"{name}-json-deleted", j, _delete(j))
        yield Damage(f"{name}-json-broken", j, _truncate(j, lambda d: len(d) // 2))
        yield Damage(f"{name}-json-a-list", j, _replace(j, lambda d: b"[]"))
        yield Damage(f"{name}-json-no-net", j, _edit_json(j, lambda x: _set(x, "net", _DROP)))
        yield Damage(f"{name}-json-net-kind", j, _edit_json(j, lambda x: _set(x, "net.kind", 7)))
    # valid ONNX files of other networks: the digest catches them, and without it their signature
    yield Damage("gqn-gdn-onnx-swapped", "gqn.onnx", _swap("gqn.onnx", "gdn.onnx"))

    def swapped_no_digest(root: Path) -> None:
        _swap("gqn.onnx", "gdn.onnx")(root)
        for name in ("gqn", "gdn"):
            _edit_json(f"{name}.json", lambda x: _set(x, "onnx_sha256", _DROP))(root)

    yield Damage("gqn-gdn-onnx-swapped-no-digest", "gqn.onnx", swapped_no_digest)
    yield Damage("iqn-gear-shape-onnx-swapped", "iqn_shape.onnx", _copy("iqn_gear.onnx", "iqn_shape.onnx"))


ONNX_DAMAGES = list(onnx_damages())


# --- fixtures and the check ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def part_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("parts")
    return write_part(generate_part(get_family("gear"), 0, 0), out)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of the shipped models (never damaged itself)."""
    out = tmp_path_factory.mktemp("pristine") / "models"
    shutil.copytree(shipped_models_dir(), out)
    return out


@pytest.fixture(scope="module")
def onnx_export(tmp_path_factory: pytest.TempPathFactory, pristine: Path) -> Path:
    pytest.importorskip("onnxruntime")
    out = tmp_path_factory.mktemp("pristine_onnx") / "onnx"
    assert main(["export", "--models", str(pristine), "--onnx", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A grasp dataset of two trials (``train --init`` opens its dataset before the model)."""
    out = tmp_path_factory.mktemp("data") / "grasps"
    argv = ["collect", "grasps", "--generate", "gear:1", "--trials-per-part", "2", "--seed", "0", "--out", str(out)]
    assert main([*argv, "--workers", "1", "--no-progress"]) == 0
    return out


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def _damaged_copy(pristine: Path, tmp_path: Path, damage: Damage) -> Path:
    root = tmp_path / "damaged"
    shutil.copytree(pristine, root)
    damage.apply(root)
    return root


def _fails_cleanly(
    capsys: pytest.CaptureFixture[str], argv: list[str], root: Path, damage: Damage, status: tuple[int, ...] = (2,)
) -> str:
    """Run ``argv``: the exit status in ``status``; on 2 one line on stderr naming the damaged
    file; no traceback; the directory's files byte for byte as they were. Returns the message."""
    before = _snapshot(root)
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert code in status, f"{damage.id}: exit {code}, stderr {err!r}"
    assert _snapshot(root) == before, f"{damage.id}: the files changed"
    if code != 2:
        return ""
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("asmgrasp: error: "), f"{damage.id}: {err!r}"
    assert str(root / damage.file) in lines[0], f"{damage.id}: {lines[0]!r} does not name {damage.file}"
    if damage.also is not None:
        assert str(root / damage.also) in lines[0] and "do not fit" in lines[0], f"{damage.id}: {lines[0]!r}"
    return lines[0]


def _plan(part: Path, **flags: Path) -> list[str]:
    argv = ["plan", "--part", str(part), "--family", "gear", "--candidates", "60"]
    for key, value in flags.items():
        argv += [f"--{key}", str(value)]
    return argv


# --- the tests ---------------------------------------------------------------------------------------------


def test_the_pristine_copies_plan(capsys: pytest.CaptureFixture[str], part_file: Path, pristine: Path, onnx_export: Path) -> None:
    for flags in ({"models": pristine}, {"onnx": onnx_export}):
        assert main(_plan(part_file, **flags)) == 0
        assert capsys.readouterr().err == ""
    for name in NETWORKS:  # the export records each file's SHA-256 beside its config
        assert len(json.loads((onnx_export / f"{name}.json").read_text())["onnx_sha256"]) == 64


def test_the_matrix_covers_every_case() -> None:
    ids = [d.id for d in MODELS_DAMAGES + ONNX_DAMAGES]
    assert len(ids) == len(set(ids)) and len(MODELS_DAMAGES) > 180 and len(ONNX_DAMAGES) > 50
    for want in ("header-2^60", "truncated-half", "random", "empty", "deleted", "no-net", "weights-in-gqn", "header-1-bytes"):
        assert any(want in i for i in ids), want


@pytest.mark.parametrize("damage", MODELS_DAMAGES, ids=lambda d: d.id)
def test_plan_models_damaged(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, part_file: Path, pristine: Path, damage: Damage
) -> None:
    root = _damaged_copy(pristine, tmp_path, damage)
    _fails_cleanly(capsys, _plan(part_file, models=root), root, damage)


_EXPORT_CONFIGS = ("truncated-20", "not-utf8", "not-an-object-0", "no-net", "net-width-other", "net-context-flipped", "version")
_EXPORTED = [d for d in MODELS_DAMAGES if "truncated-half" in d.id or "2^60" in d.id or "header-1-bytes-seed0" in d.id]
_EXPORTED += [d for d in MODELS_DAMAGES if "-weights-in-" in d.id or "deleted" in d.id]
_EXPORTED += [d for d in MODELS_DAMAGES if d.id in {f"iqn_gear-config-{k}" for k in _EXPORT_CONFIGS}]


@pytest.mark.parametrize("damage", _EXPORTED, ids=lambda d: d.id)
def test_export_models_damaged(capsys: pytest.CaptureFixture[str], tmp_path: Path, pristine: Path, damage: Damage) -> None:
    pytest.importorskip("onnxruntime")
    root = _damaged_copy(pristine, tmp_path, damage)
    _fails_cleanly(capsys, ["export", "--models", str(root), "--onnx", str(tmp_path / "out")], root, damage)
    assert not (tmp_path / "out").exists()  # every network is checked before anything is written


@pytest.mark.parametrize("damage", ONNX_DAMAGES, ids=lambda d: d.id)
def test_plan_onnx_damaged(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, part_file: Path, onnx_export: Path, damage: Damage
) -> None:
    root = _damaged_copy(onnx_export, tmp_path, damage)
    _fails_cleanly(capsys, _plan(part_file, onnx=root), root, damage)


_ELSEWHERE_IDS = ("gdn-weights-header-2^60", "gdn-weights-truncated-half", "gdn-config-truncated-20", "gdn-config-no-net")
_ELSEWHERE = [d for d in MODELS_DAMAGES if d.id in _ELSEWHERE_IDS or d.id == "gqn-weights-in-gdn"]


@pytest.mark.parametrize("damage", _ELSEWHERE, ids=lambda d: d.id)
def test_other_commands_with_damaged_models(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, pristine: Path, dataset: Path, damage: Damage
) -> None:
    root = _damaged_copy(pristine, tmp_path, damage)
    gdn = str(root / "gdn")
    commands = [
        ["evaluate", "--models", str(root), "--family", "gear", "--parts", "1", "--trials", "1", "--out", str(tmp_path / "ev")],
        ["train", "gdn", "--data", str(dataset), "--out", str(tmp_path / "tr"), "--init", gdn, "--no-progress"],
        [
            *("collect", "insertions", "--generate", "gear:1", "--trials-per-part", "1", "--seed", "0", "--workers", "1"),
            *("--out", str(tmp_path / "ds"), "--estimate", gdn, "--no-progress"),
        ],
    ]
    for argv in commands:
        _fails_cleanly(capsys, argv, root, damage)
    assert not (tmp_path / "ds").exists() and not (tmp_path / "tr").exists()


def test_a_changed_byte_in_the_body(capsys: pytest.CaptureFixture[str], tmp_path: Path, part_file: Path, pristine: Path) -> None:
    """The shipped weights record no digest: a changed byte of a weight is another weight (only a
    NaN or infinity is caught), and planning either works or fails cleanly. A model saved since
    records the SHA-256 of its weights in config.json, and any changed byte is caught."""
    for seed in range(4):
        damage = Damage(f"body-seed{seed}", "gqn/model.safetensors", _nothing)
        root = tmp_path / f"shipped{seed}"
        shutil.copytree(pristine, root)
        _replace(damage.file, _corrupt_body(seed, 1 + seed))(root)
        _fails_cleanly(capsys, _plan(part_file, models=root), root, damage, status=(0, 2))
        capsys.readouterr()

    saved = tmp_path / "saved"
    shutil.copytree(pristine, saved)
    for name in NETWORKS:
        config = json.loads((pristine / name / "config.json").read_text())
        save_model(
            load_model(pristine / name), saved / name, {k: config[k] for k in config if k not in ("format", "version", "net")}
        )
        assert len(json.loads((saved / name / "config.json").read_text())[WEIGHTS_DIGEST]) == 64
    assert main(_plan(part_file, models=saved)) == 0
    for seed, name in enumerate(NETWORKS):
        damage = Damage(f"saved-body-{name}", f"{name}/model.safetensors", _nothing)
        root = tmp_path / f"saved-{name}"
        shutil.copytree(saved, root)
        _replace(damage.file, _corrupt_body(seed, 1))(root)
        assert "SHA-256" in _fails_cleanly(capsys, _plan(part_file, models=root), root, damage)


def _whole_gdn_in_gqn(root: Path) -> None:
    shutil.rmtree(root / "gqn")
    shutil.copytree(root / "gdn", root / "gqn")


def test_export_refuses_a_whole_network_in_another_ones_directory(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, pristine: Path
) -> None:
    """gdn/ copied over gqn/ (its config with it): sound files, the wrong network; the export
    names the network each directory must hold."""
    pytest.importorskip("onnxruntime")
    damage = Damage("gdn-in-gqn", "gqn/config.json", _whole_gdn_in_gqn)
    root = _damaged_copy(pristine, tmp_path, damage)
    line = _fails_cleanly(capsys, ["export", "--models", str(root), "--onnx", str(tmp_path / "out")], root, damage)
    assert "holds a GDN, expected a GQN" in line


def test_a_changed_byte_in_an_onnx_file_without_its_digest(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, part_file: Path, onnx_export: Path
) -> None:
    """An export whose JSON records no SHA-256 (made by hand, or before the digest): a changed
    byte either leaves a model that runs (another weight) or fails cleanly, when loading or running."""
    base = tmp_path / "no-digest"
    shutil.copytree(onnx_export, base)
    for name in NETWORKS:
        _edit_json(f"{name}.json", lambda x: _set(x, "onnx_sha256", _DROP))(base)
    assert main(_plan(part_file, onnx=base)) == 0
    for seed in range(8):
        name = ("gqn", "gdn", "iqn_gear")[seed % 3]
        damage = Damage(f"{name}-onnx-no-digest-seed{seed}", f"{name}.onnx", _nothing)
        root = tmp_path / f"onnx{seed}"
        shutil.copytree(base, root)
        _replace(damage.file, _corrupt_anywhere(seed, 1 + seed % 4))(root)
        _fails_cleanly(capsys, _plan(part_file, onnx=root), root, damage, status=(0, 2))
        capsys.readouterr()


def test_plan_refuses_a_whole_network_in_another_ones_directory(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, part_file: Path, pristine: Path
) -> None:
    damage = Damage("gdn-in-gqn", "gqn/config.json", _whole_gdn_in_gqn)
    root = _damaged_copy(pristine, tmp_path, damage)
    _fails_cleanly(capsys, _plan(part_file, models=root), root, damage)
