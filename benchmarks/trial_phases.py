"""Where a grasp trial's time goes, phase by phase, and what ``mujoco.rollout`` would save on its
open-loop stretch (issue 40: "batched rollouts where the motion is open-loop").

The trials are ``benchmarks/sim_throughput.py``'s mix (the same parts, seeded random grasps and
trial seeds; one process, to be pinned). Each trial's phases are timed on the simulator as it runs
them: the settle and the depth image (the trial's own ``timings``), the reach, the close, and the
lift and hold (the hand's public motions, wrapped). For each phase: its steps per trial, MuJoCo's own
time per step (its profiler's ``mjTIMER_STEP``, so the step without Python) and the rest (Python,
NumPy, the checks) per trial, over all trials and over lifted and not lifted ones.

The lift and hold is the trial's one open-loop stretch (its commands are a fixed speed profile; it
ends early only when the part drops). For every lifted trial its start state (``mjSTATE_INTEGRATION``)
and commands are kept; after the trial the stretch is run again from that state three ways, in turn:
as the trial runs it (``Hand.lift_and_hold``: chunks of steps from Python, the contact and depth
checks after each), as bare ``mj_step`` chunks from Python with no checks, and as one
``mujoco.rollout.rollout`` call (the steps in C, states returned). Reports each one's time per
trial, rollout's over the trial's, the largest difference of the final ``qpos`` from the trial's
(0 when rollout steps as ``mj_step`` does), and what rollout would save of the whole trial's time
(at most: the checks it leaves out would have to run again on its states).

Prints, last, one JSON line: ``trials``, ``lift_rate``, ``ms_per_trial``, ``phases`` (per phase:
``steps``, ``us_per_step_mujoco``, ``other_ms``; ``by_outcome`` the same for lifted and not),
and ``rollout`` (``trials``, ``ms_trial_loop``, ``ms_bare_loop``, ``ms_rollout``,
``rollout_over_trial_loop``, ``max_qpos_diff``, ``share_of_trial_saved``).

    taskset -c 1 .venv/bin/python benchmarks/trial_phases.py [--parts 4 --grasps 25]
"""

from __future__ import annotations

import os
import sys
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from mujoco import rollout
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common, sim_throughput

os.environ.setdefault("OMP_NUM_THREADS", "1")

PHASES = ("settle", "render", "reach", "close", "lift_and_hold")
_STEP = mujoco.mjtTimer.mjTIMER_STEP


class _Phases:
    """The simulator's settle and the hand's public motions of one simulator wrapped: each call's
    steps, wall time and MuJoCo step time go to the current trial's ``record``; the lift and hold
    also keeps its start state (``start``) and the commands of each of its chunks (``chunks``:
    ``scene.step`` wrapped)."""

    def __init__(self, sim: Any) -> None:
        self.sim = sim
        self.record: dict[str, tuple[int, float, float]] = {}
        self.start: np.ndarray | None = None
        self.chunks: list[tuple[np.ndarray, int]] = []
        self.recording = False
        self.start_steps = 0  # the trial's steps when the lift and hold began
        self.lift = sim.hand.lift_and_hold  # the motion itself, unwrapped (the replays run it again)
        self._step = sim.scene.step
        sim.settle = self._wrap("settle", sim.settle)
        for name in ("reach", "close", "lift_and_hold"):
            setattr(sim.hand, name, self._wrap(name, getattr(sim.hand, name)))
        sim.scene.step = self._recording_step

    def _recording_step(self, n: int) -> None:
        if self.recording:
            self.chunks.append((self.sim.data.ctrl.copy(), n))
        self._step(n)

    def _wrap(self, name: str, fn: Any) -> Any:
        def run(*args: Any) -> Any:
            sim = self.sim
            if name == "lift_and_hold":
                self.start, self.chunks, self.recording = state_of(sim), [], True
                self.start_steps = sim.scene.steps
            s0, t0, m0 = sim.scene.steps, time.perf_counter(), sim.data.timer[_STEP].duration
            try:
                return fn(*args)
            finally:
                self.recording = False
                self.record[name] = (sim.scene.steps - s0, time.perf_counter() - t0, sim.data.timer[_STEP].duration - m0)

        return run


def state_of(sim: Any) -> np.ndarray:
    m, d = sim.model, sim.data
    out = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_INTEGRATION))
    mujoco.mj_getState(m, d, out, mujoco.mjtState.mjSTATE_INTEGRATION)
    return out


def _set_state(sim: Any, state: np.ndarray) -> None:
    mujoco.mj_setState(sim.model, sim.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(sim.model, sim.data)


def _replays(ph: _Phases, rng_order: int) -> dict[str, Any]:
    """The lift and hold run again from its start state: as the trial runs it, as bare chunks, and
    by rollout (the order turned every other trial); their times and final ``qpos``."""
    sim, start, chunks = ph.sim, ph.start, list(ph.chunks)
    assert start is not None
    m, d = sim.model, sim.data
    full = np.empty(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    _set_state(sim, start)
    mujoco.mj_getState(m, d, full, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    warm = d.qacc_warmstart.copy()
    control = np.concatenate([np.repeat(c[None, :], n, axis=0) for c, n in chunks])[None]
    out: dict[str, Any] = {}

    def trial_loop() -> np.ndarray:
        _set_state(sim, start)
        steps, penetration = sim.scene.steps, sim.scene.penetration
        sim.scene.restore_counts(ph.start_steps, penetration)  # the clock the instability check compares
        t0 = time.perf_counter()
        ph.lift()
        out["trial_loop"] = time.perf_counter() - t0
        sim.scene.restore_counts(steps, penetration)
        return d.qpos.copy()

    def bare_loop() -> np.ndarray:
        _set_state(sim, start)
        t0 = time.perf_counter()
        for c, n in chunks:
            d.ctrl[:] = c
            mujoco.mj_step(m, d, nstep=n)
        out["bare_loop"] = time.perf_counter() - t0
        return d.qpos.copy()

    def rolled() -> np.ndarray:
        t0 = time.perf_counter()
        state, _ = rollout.rollout(m, d, full[None], control, initial_warmstart=warm[None])
        out["rollout"] = time.perf_counter() - t0
        nq = m.nq
        return state[0, -1, 1 : 1 + nq].copy()  # FULLPHYSICS: time, qpos, qvel, act, ...

    runs = [trial_loop, bare_loop, rolled]
    finals = {f.__name__: f() for f in (runs if rng_order % 2 == 0 else runs[::-1])}
    out["diff"] = float(np.max(np.abs(finals["rolled"] - finals["trial_loop"])))
    out["diff_bare"] = float(np.max(np.abs(finals["bare_loop"] - finals["trial_loop"])))
    return out


def main() -> None:
    ap = common.parser(__doc__)
    common.add(ap, parts=(4, "parts per family"))
    ap.add_argument("--grasps", type=int, default=25, help="grasps per part")
    args = ap.parse_args()
    from asmgrasp.sim.trial import GraspSimulator

    jobs = [(f, i, args.grasps) for f in ("bracket", "gear", "shape") for i in range(args.parts)]
    sums: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(lambda: [0.0, 0.0, 0.0]))
    counts: dict[str, int] = defaultdict(int)
    replays: list[dict[str, Any]] = []
    trial_time = 0.0
    bar = tqdm(total=len(jobs) * args.grasps, desc="trials", unit="trial", file=sys.stderr)
    for family, index, grasps in jobs:
        part, chosen = sim_throughput.part_and_grasps(family, index, grasps)
        sim = GraspSimulator(part)
        ph = _Phases(sim)
        for k, grasp in enumerate(chosen):
            ph.record, ph.start = {}, None
            t0 = time.perf_counter()
            r = sim.run(grasp, 1000 * index + k)
            trial_time += time.perf_counter() - t0
            rec = {**ph.record, "render": (0, r.timings["render"], 0.0)}  # the depth image takes no step
            outcome = "lifted" if r.lifted else "not_lifted"
            for group in ("all", outcome):
                counts[group] += 1
                for name, (steps, wall, mj) in rec.items():
                    acc = sums[group][name]
                    acc[0], acc[1], acc[2] = acc[0] + steps, acc[1] + wall, acc[2] + mj
            if r.lifted and ph.start is not None and rec["lift_and_hold"][0] == sum(n for _, n in ph.chunks):
                replays.append(_replays(ph, len(replays)))
            bar.update()
    bar.close()
    n = counts["all"]

    def rows(group: str) -> dict[str, dict[str, float | None]]:
        c = counts[group]
        out = {}
        for name in PHASES:
            steps, wall, mj = sums[group][name]
            out[name] = {
                "steps": round(steps / c, 1),
                "us_per_step_mujoco": round(1e6 * mj / steps, 2) if steps else None,
                "other_ms": round(1e3 * (wall - mj) / c, 3),
                "ms": round(1e3 * wall / c, 3),
            }
        return out

    phases = rows("all")
    phases_by = {g: rows(g) for g in ("lifted", "not_lifted") if counts[g]}
    loop = float(np.mean([r["trial_loop"] for r in replays])) if replays else float("nan")
    rolled = float(np.mean([r["rollout"] for r in replays])) if replays else float("nan")
    report = {
        "trials": n,
        "lift_rate": round(counts["lifted"] / n, 3),
        "ms_per_trial": round(1e3 * trial_time / n, 3),
        "phases": phases,
        "by_outcome": phases_by,
        "rollout": {
            "trials": len(replays),
            "ms_trial_loop": round(1e3 * loop, 3),
            "ms_bare_loop": round(1e3 * float(np.mean([r["bare_loop"] for r in replays])), 3) if replays else None,
            "ms_rollout": round(1e3 * rolled, 3),
            "rollout_over_trial_loop": round(rolled / loop, 3) if replays else None,
            "max_qpos_diff": max((r["diff"] for r in replays), default=None),
            "max_qpos_diff_bare": max((r["diff_bare"] for r in replays), default=None),
            "share_of_trial_saved": round(len(replays) * (loop - rolled) / trial_time, 4) if replays else None,
        },
    }
    common.emit(report)


if __name__ == "__main__":
    main()
