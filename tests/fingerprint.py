"""The project's behaviour fingerprint: digests of what its commands produce at fixed seeds.

A refactor that changes none of these is behaviour-preserving: the grasp and insertion datasets
(every array, byte for byte; one corrected by a trained GDN's estimate), trained networks' metrics
and weights (GQN, GDN, an IQN reading the GDN's spread), a plan's JSON (timings aside) and a tiny
evaluation's metrics. Everything runs through the ``asmgrasp`` CLI,
so the fingerprint outlives any reorganisation of the library.

    .venv/bin/python tests/fingerprint.py            # print the fingerprint
    .venv/bin/python tests/fingerprint.py --write    # record it in tests/fingerprint.json

Record it anew only when a change of behaviour is intended, and say so in the commit.

The digests are exact, so they hold for one floating-point platform: the same code gives other
last bits on a CPU whose vector units differ (PyTorch's kernels and glibc's maths functions are
chosen at run time by the CPU's capability: AVX-512 or AVX2), which training and contact dynamics
carry into every digest. The record keeps one fingerprint per platform (:func:`platform_key`);
``--write`` records this platform's, from a commit whose behaviour is known good.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

RECORD = Path(__file__).with_name("fingerprint.json")
#: Keys whose values are wall-clock measurements or paths, not behaviour.
VOLATILE = {"timings_ms", "seconds", "elapsed_s", "time_s", "models", "source", "out", "path", "data"}
#: What the outputs record since the robot cell exists (issue 23): the cell's record, and the
#: evaluation's settings naming the cells and the verification's optional robust score (all at
#: defaults that change nothing). Left out so that the digests stay those of the behaviour before:
#: that the default cell's outputs name it is checked in tests/test_cell.py.
CELL_KEYS = {
    "cell",
    "world",
    "allow_other_gripper",
    "verify_robust",
    "observe",
    "search",
    "verify_schedule",
    "schedule",
}  # observe: issue 28's, off; search: 38's, off; the verification's schedule: issue 40's, "all" as before


def platform_key() -> str:
    """The floating-point platform a fingerprint holds on: the machine and PyTorch's CPU capability
    (the vector instructions its kernels, and on the same CPU glibc's, use)."""
    import platform

    import torch

    return f"{platform.machine()} {torch.backends.cpu.get_cpu_capability()}"


def recorded(key: str | None = None) -> dict[str, Any] | None:
    """The fingerprint recorded for platform ``key`` (default: this one's), or None."""
    return json.loads(RECORD.read_text())["platforms"].get(key or platform_key())  # type: ignore[no-any-return]


def _run(*args: str, cwd: Path) -> str:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "ASMGRASP_CACHE": str(cwd / "cache")}
    r = subprocess.run([sys.executable, "-m", "asmgrasp", *args], capture_output=True, text=True, cwd=cwd, env=env)
    if r.returncode != 0:
        raise RuntimeError(f"asmgrasp {' '.join(args)} exited {r.returncode}: {r.stderr[-2000:]}")
    return r.stdout


def _digest(value: Any) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _stable(value: Any) -> Any:
    """``value`` without its volatile keys (timings, paths)."""
    if isinstance(value, dict):
        return {k: _stable(v) for k, v in value.items() if k not in VOLATILE | CELL_KEYS}
    if isinstance(value, list):
        return [_stable(v) for v in value]
    return value


def dataset_digest(path: Path) -> dict[str, str]:
    """sha256 of every array of a Zarr dataset (its values and shape), by name."""
    import warnings

    import zarr

    group = zarr.open_group(str(path), mode="r")
    out = {}
    with warnings.catch_warnings():  # the dataset's own files beside the arrays (units.json, done/)
        warnings.simplefilter("ignore")
        names = sorted(group.array_keys())
    for name in names:
        a = np.asarray(group[name][...])
        h = hashlib.sha256(str((a.dtype.str, a.shape)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
        out[name] = h.hexdigest()[:16]
    return out


def fingerprint(work: Path) -> dict[str, Any]:
    """The digests; the two chains of commands that share nothing (the grasp data and the networks
    trained on it; the insertion data, the plan and the evaluation, on the shipped networks) run at
    once, one process each."""
    from concurrent.futures import ThreadPoolExecutor

    _run("parts", "generate", "--family", "gear", "--count", "1", "--seed", "3", "--out", "parts", cwd=work)
    with ThreadPoolExecutor(2) as pool:
        trained, shipped = pool.submit(_trained, work), pool.submit(_shipped, work)
        fp = {**trained.result(), **shipped.result()}
    return {k: fp[k] for k in sorted(fp)}


def _trained(work: Path) -> dict[str, Any]:
    """Grasp data, GQN and GDN trained on it, insertions corrected by that GDN, an IQN on them."""
    fp: dict[str, Any] = {}
    grasps = ["--generate", "bracket:2,gear:2,shape:2", "--seed", "5", "--workers", "1", "--no-progress"]
    _run("collect", "grasps", *grasps, "--trials-per-part", "4", "--out", "grasps", cwd=work)
    fp["grasp_dataset"] = dataset_digest(work / "grasps")
    train = ["--epochs", "2", "--batch", "8", "--seed", "0", "--device", "cpu", "--no-progress"]
    _run("train", "gqn", "--data", "grasps", "--out", "gqn", *train, cwd=work)
    fp["gqn_metrics"] = _digest(_stable(json.loads((work / "gqn" / "metrics.json").read_text())))
    fp["gqn_weights"] = hashlib.sha256((work / "gqn" / "model.safetensors").read_bytes()).hexdigest()[:16]
    _run("train", "gdn", "--data", "grasps", "--init", "gqn", "--out", "gdn", *train, cwd=work)
    fp["gdn_weights"] = hashlib.sha256((work / "gdn" / "model.safetensors").read_bytes()).hexdigest()[:16]
    corrected = ["--generate", "gear:4", "--seed", "6", "--workers", "1", "--no-progress", "--trials-per-part", "3"]
    _run("collect", "insertions", *corrected, "--estimate", "gdn", "--out", "corrected", cwd=work)
    fp["corrected_insertion_dataset"] = dataset_digest(work / "corrected")
    _run("train", "iqn", "--data", "corrected", "--family", "gear", "--out", "iqn", *train, cwd=work)
    fp["iqn_metrics"] = _digest(_stable(json.loads((work / "iqn" / "metrics.json").read_text())))
    fp["iqn_weights"] = hashlib.sha256((work / "iqn" / "model.safetensors").read_bytes()).hexdigest()[:16]
    return fp


def _shipped(work: Path) -> dict[str, Any]:
    """Insertion data with the true displacement, a plan and a tiny evaluation (the shipped networks)."""
    fp: dict[str, Any] = {}
    inserts = ["--generate", "bracket:1,gear:1,shape:1", "--seed", "6", "--workers", "1", "--no-progress"]
    _run("collect", "insertions", *inserts, "--trials-per-part", "3", "--estimate", "true", "--out", "inserts", cwd=work)
    fp["insertion_dataset"] = dataset_digest(work / "inserts")
    part = next((work / "parts").glob("*.json"))
    plan = json.loads(_run("plan", "--part", str(part), "--family", "gear", "--seed", "2", "--json", cwd=work))
    # the plan as it was pinned: the insertion target and frame plan --json gained (issue 27) are
    # the plan's own numbers rearranged, checked in tests/test_api.py against the simulator; the
    # robot's poses (issue 37) are its simulated execution, checked in tests/test_robot_frames.py; the
    # inputs (issue 37) say where the part and cell came from, for asmgrasp observe (tests/test_observe_image.py)
    added = ("insertion_target", "insertion_frame", "robot", "inputs")
    fp["plan"] = _digest(_stable({k: v for k, v in plan.items() if k not in added}))
    fp["plan_grasp"] = plan["grasp"]
    ev = ["--family", "shape", "--parts", "1", "--trials", "1", "--seed", "4", "--candidates", "60"]
    _run("evaluate", *ev, "--oracle-candidates", "4", "--workers", "1", "--no-progress", "--out", "eval", cwd=work)
    fp["evaluation_metrics"] = _digest(_stable(json.loads((work / "eval" / "metrics.json").read_text())))
    return fp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--write", action="store_true", help=f"record the fingerprint in {RECORD.name}")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        fp = fingerprint(Path(tmp))
    if args.write:
        record = json.loads(RECORD.read_text())
        record["platforms"][platform_key()] = fp
        RECORD.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(json.dumps({"platform": platform_key(), **fp}, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
