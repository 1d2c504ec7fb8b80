"""Datasets: identical records whatever runs the collection, kill-and-resume, splits, schema, errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from asmgrasp.data import schema
from asmgrasp.data.collect import CollectSpec, collect
from asmgrasp.data.store import Dataset
from asmgrasp.data.units import plan, trial_seed
from asmgrasp.errors import InputError
from asmgrasp.parts import FAMILIES, generate_part, write_part
from asmgrasp.sim.sampling import sample_grasps
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Grasp, Pose

SMALL = CollectSpec("grasps", seed=5, trials_per_part=3, generate=(("bracket", 2), ("gear", 1), ("shape", 2)))


def _collect(spec: CollectSpec, out: Path, **kwargs: object) -> Dataset:
    collect(spec, out, progress=False, warn=lambda m: None, **kwargs)  # type: ignore[arg-type]
    return Dataset(out)


def _tables(ds: Dataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.asarray(ds.depth[:]), np.asarray(ds.real[:]), np.asarray(ds.int[:])


def test_records_are_identical_whatever_the_backend_and_workers(tmp_path: Path) -> None:
    one = _collect(SMALL, tmp_path / "one", workers=1)
    two = _collect(SMALL, tmp_path / "two", workers=2)
    ray = _collect(SMALL, tmp_path / "ray", workers=2, backend="ray")
    assert one.complete and two.complete and ray.complete
    for other in (two, ray):
        for a, b in zip(_tables(one), _tables(other), strict=True):
            assert np.array_equal(a, b, equal_nan=True)
    assert one.digest() == two.digest() == ray.digest()
    assert len(one) == 15 and int(one.field("used").sum()) == 15


def test_a_record_reproduces_its_trial(tmp_path: Path) -> None:
    ds = _collect(SMALL, tmp_path / "ds", workers=1)
    i = 4  # unit 1 (the second bracket), trial 1
    rec = ds.record(i)
    assert rec["unit"] == 1 and rec["trial"] == 1 and rec["family"] == FAMILIES["bracket"].code
    assert rec["seed"] == trial_seed(5, 1, 1)
    part = generate_part(FAMILIES["bracket"], 5, int(rec["part_index"]))
    grasps = sample_grasps(part, 3, np.random.default_rng(np.random.SeedSequence([5, 1, 1])))
    assert np.array_equal(rec["grasp"], grasps[1].as_array())
    r = GraspSimulator(part).run(Grasp(*rec["grasp"]), int(rec["seed"]))
    assert bool(rec["lifted"]) == r.lifted
    assert np.array_equal(rec["displacement"], r.displacement.as_array())
    assert np.array_equal(rec["depth"], r.depth)
    assert np.array_equal(rec["draws"], [r.draws[k] for k in schema.DRAWS])
    assert Pose(tuple(rec["part_pose"][:3]), tuple(rec["part_pose"][3:])).yaw == pytest.approx(r.part_pose.yaw)
    # lazy random access: an index array reads only what it names
    picked = ds.field("displacement", np.array([0, 7, 14]))
    assert picked.shape == (3, 4) and np.array_equal(picked[1], ds.record(7)["displacement"])


_JOB = ["collect", "grasps", "--generate", "bracket:8,gear:5,shape:8", "--trials-per-part", "5", "--seed", "9"]


def _run_cli(out: Path, *extra: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "asmgrasp", *_JOB, "--out", str(out), "--workers", "2", "--no-progress", *extra]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _done(path: Path) -> int:
    d = path / "done"
    return len(list(d.iterdir())) if d.is_dir() else 0


def test_killed_at_random_moments_and_resumed_it_equals_an_uninterrupted_run(tmp_path: Path) -> None:
    whole = tmp_path / "whole"
    assert _run_cli(whole).wait(timeout=300) == 0
    resumed = tmp_path / "resumed"
    rng = np.random.default_rng(2024)
    midway = 0  # kills of a running job with parts still to do (the last target may be outrun by a fast job)
    # kill (SIGKILL) at random moments: while starting, and after random numbers of finished parts
    for target in (0, 3, 7, 12, 16):
        proc = _run_cli(resumed)
        deadline = time.monotonic() + 120
        while proc.poll() is None and _done(resumed) < target and time.monotonic() < deadline:
            time.sleep(0.005)
        time.sleep(float(rng.uniform(0.0, 0.15)))
        if proc.poll() is None:
            left = _done(resumed) < 21
            proc.send_signal(signal.SIGKILL)
            midway += left
        proc.wait(timeout=60)
    assert midway >= 3  # it was really killed mid-run, at least at the start and twice after some parts
    assert _run_cli(resumed).wait(timeout=300) == 0
    a, b = Dataset(whole), Dataset(resumed)
    assert a.complete and b.complete
    assert a.digest() == b.digest()
    # run again: a finished dataset is not redone
    cmd = [sys.executable, "-m", "asmgrasp", *_JOB, "--out", str(resumed), "--no-progress"]
    again = subprocess.run(cmd, capture_output=True, text=True, check=True)
    assert "nothing to do" in again.stdout


def test_splits_are_by_part_and_the_same_in_every_dataset(tmp_path: Path) -> None:
    spec = CollectSpec("grasps", seed=1, trials_per_part=1, generate=(("bracket", 300), ("gear", 300)))
    units = plan(spec)
    splits = np.array([u["split"] for u in units])
    assert set(splits) == {0, 1, 2}
    assert 0.7 < np.mean(splits == 0) < 0.9 and 0.05 < np.mean(splits == 1) < 0.15
    # the same part gets the same split in the insertion dataset and with another trial count
    other = plan(CollectSpec("insertions", seed=1, trials_per_part=7, generate=(("bracket", 300), ("gear", 300))))
    assert [u["split"] for u in other] == splits.tolist()
    ds = _collect(SMALL, tmp_path / "ds", workers=1)
    split, part = ds.field("split"), ds.field("unit")
    for u in np.unique(part):
        assert len(np.unique(split[part == u])) == 1  # never split by trial


def test_schema_version_and_spec_are_checked(tmp_path: Path) -> None:
    ds = _collect(SMALL, tmp_path / "ds", workers=1)
    meta = tmp_path / "ds" / "zarr.json"
    data = json.loads(meta.read_text())
    data["attributes"]["schema_version"] = 99
    meta.write_text(json.dumps(data))
    with pytest.raises(InputError, match="schema version 99"):
        Dataset(ds.path)
    with pytest.raises(InputError, match="not a dataset"):
        Dataset(tmp_path)
    fresh = _collect(SMALL, tmp_path / "fresh", workers=1)
    changed = CollectSpec("grasps", seed=6, trials_per_part=3, generate=SMALL.generate)
    with pytest.raises(InputError, match="different spec"):
        collect(changed, fresh.path, workers=1, progress=False)
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "x.txt").write_text("x")
    with pytest.raises(InputError, match="not a dataset"):
        collect(SMALL, tmp_path / "plain", workers=1, progress=False)


def test_a_corrupt_part_is_reported_and_skipped(tmp_path: Path) -> None:
    parts = tmp_path / "parts"
    parts.mkdir()
    for i in range(2):
        write_part(generate_part(FAMILIES["shape"], 3, i), parts)
    (parts / "shape_00009.json").write_text("{not json")
    warnings: list[str] = []
    spec = CollectSpec("grasps", seed=2, trials_per_part=2, parts_dir=str(parts))
    summary = collect(spec, tmp_path / "ds", workers=1, progress=False, warn=warnings.append)
    assert summary.units == 2 and summary.records == 4
    assert len(warnings) == 1 and "shape_00009.json" in warnings[0]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--generate", "widget:3"], "unknown family 'widget'"),
        (["--generate", "bracket"], "--generate must look like"),
        (["--generate", "bracket:2", "--workers", "0"], "--workers must be an integer in [1, 256] processes, got 0"),
        (["--generate", "bracket:2", "--trials-per-part", "0"], "--trials-per-part must be"),
        (["--parts", "/nonexistent/dir"], "is not a directory"),
    ],
)
def test_bad_collection_input_gives_one_clear_error(tmp_path: Path, args: list[str], message: str) -> None:
    base = ["--trials-per-part", "2", "--seed", "1", "--out", str(tmp_path / "ds")]
    if "--trials-per-part" in args:
        base = base[2:]
    r = subprocess.run([sys.executable, "-m", "asmgrasp", "collect", "grasps", *args, *base], capture_output=True, text=True)
    assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "ds").exists()


def test_insertion_dataset_holds_lifted_grasps_only(tmp_path: Path) -> None:
    spec = CollectSpec("insertions", seed=4, trials_per_part=2, generate=(("gear", 1), ("bracket", 1), ("shape", 1)))
    ds = _collect(spec, tmp_path / "ins", workers=2)
    used = ds.field("used").astype(bool)
    assert used.any()
    assert np.all(ds.field("lifted")[used] == 1) and np.all(ds.field("inserted")[used] == 1)
    family, best, error = ds.field("family"), ds.field("best"), ds.field("error")
    gear = used & (family == FAMILIES["gear"].code)
    bracket = used & (family == FAMILIES["bracket"].code)
    assert np.all((best[gear] >= 0) & (best[gear] <= 6)) and np.all(np.isnan(error[gear]))
    assert np.all(best[bracket] == -1) and np.all(error[bracket] >= 0)
    assert np.allclose(ds.field("estimate")[used], ds.field("displacement")[used])  # estimate "true"
    with pytest.raises(InputError, match="GDN model directory"):
        CollectSpec("insertions", seed=4, trials_per_part=2, generate=(("gear", 1),), estimate="models/gdn")


def test_stats_prints_json_and_draws_plots(tmp_path: Path) -> None:
    ds = _collect(SMALL, tmp_path / "ds", workers=1)
    stats = [sys.executable, "-m", "asmgrasp", "data", "stats"]
    r = subprocess.run(
        [sys.executable, "-m", "asmgrasp", "data", "stats", str(ds.path), "--json"], capture_output=True, text=True, check=True
    )
    s = json.loads(r.stdout)
    assert s["records"] == 15 and s["digest"] == ds.digest() and set(s["families"]) == {"bracket", "gear", "shape"}
    assert 0.0 <= s["families"]["gear"]["lift_rate"] <= 1.0 and s["bytes_per_record"] > 0
    out = tmp_path / "plots"
    r = subprocess.run(
        [sys.executable, "-m", "asmgrasp", "data", "stats", str(ds.path), "--out", str(out)],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "lift" in r.stdout and (out / "lift_rate.png").stat().st_size > 5000 and (out / "displacement.png").is_file()
    bad = subprocess.run([*stats, str(tmp_path)], capture_output=True, text=True)
    assert bad.returncode == 2 and "not a dataset" in bad.stderr


def test_masks_derive_from_the_stored_fields(tmp_path: Path) -> None:
    """One source of truth: the masks from a record's depth and frame_xy equal the simulator's."""
    from asmgrasp.sim.insert import insertion_masks
    from asmgrasp.tasks import masks

    ds = _collect(SMALL, tmp_path / "ds", workers=1)
    rec = ds.record(6)  # a gear
    part = generate_part(FAMILIES["gear"], 5, int(rec["part_index"]))
    r = GraspSimulator(part).run(Grasp(*rec["grasp"]), int(rec["seed"]))
    a = masks(rec["depth"], rec["frame_xy"], 0.0025)
    b = insertion_masks(part, r, 0.0025)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie waiting for its reaper does not)."""
    try:
        os.kill(pid, 0)
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (ProcessLookupError, FileNotFoundError):
        return False


def test_workers_die_with_a_killed_parent(tmp_path: Path) -> None:
    proc = _run_cli(tmp_path / "ds", "--trials-per-part", "400")  # long enough to be caught running
    children: list[int] = []
    deadline = time.monotonic() + 60
    while not children and proc.poll() is None and time.monotonic() < deadline:
        out = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True).stdout
        children = [int(p) for p in out.split()]
        time.sleep(0.05)
    assert children and proc.poll() is None, "the job's workers never appeared"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    deadline = time.monotonic() + 20
    while any(_alive(pid) for pid in children) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(pid) for pid in children), [pid for pid in children if _alive(pid)]


def test_a_dataset_is_appendable(tmp_path: Path) -> None:
    small = CollectSpec("grasps", seed=5, trials_per_part=3, generate=(("bracket", 1), ("gear", 1)))
    ds = _collect(small, tmp_path / "ds", workers=1)
    before = _tables(ds)
    wider = CollectSpec("grasps", seed=5, trials_per_part=3, generate=(("bracket", 2), ("gear", 2)))
    with pytest.raises(InputError, match="different spec"):
        collect(wider, ds.path, workers=1, progress=False)
    summary = collect(wider, ds.path, workers=2, progress=False, append=True)
    grown = Dataset(ds.path)
    assert summary.ran == 2 and grown.units == 4 and grown.complete and len(grown) == 12
    for a, b in zip(before, _tables(grown), strict=True):
        assert np.array_equal(a, b[: len(a)])  # the old records are untouched
    names = [u["name"] for u in grown.unit_table()]
    assert names == ["bracket_00000", "gear_00000", "bracket_00001", "gear_00001"]
    assert collect(wider, ds.path, workers=1, progress=False, append=True).ran == 0  # the same command: nothing to do
    with pytest.raises(InputError, match="already holds every part"):
        collect(small, ds.path, workers=1, progress=False, append=True)
    other = CollectSpec("grasps", seed=5, trials_per_part=4, generate=(("bracket", 3),))
    with pytest.raises(InputError, match="more than its parts"):
        collect(other, ds.path, workers=1, progress=False, append=True)
