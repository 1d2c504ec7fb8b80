"""One trial of the evaluation and its rows: a spec's grasp executed on the trial's own draw
(the part where it truly lies), corrected as the spec says (GDN's prediction, the verification's
draws, the in-hand view), each row the same keys; the floor of a row's grasp; the oracles' rows
come from their specs (:mod:`asmgrasp.pipeline.oracles`)."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from asmgrasp.pipeline.config import EvalConfig
from asmgrasp.planner.spec import PlanSpec
from asmgrasp.tasks import task_for

if TYPE_CHECKING:
    from asmgrasp.planner.run import Planning


def outcome(family: str, r: Any) -> float:
    """The task's measure, lower is better (mm; inf: not inserted): :meth:`asmgrasp.tasks.Task.measure`."""
    return task_for(family).measure(r)


def trial_row(family: str, variant: str, part: int, trial: int, seed: int, grasp: Any, estimate: Any, r: Any) -> dict[str, Any]:
    pred, true = estimate.as_array(), r.displacement.as_array()
    return {
        "variant": variant,
        "part": part,
        "trial": trial,
        "seed": seed,
        "grasp": grasp.as_array().tolist(),
        "lifted": bool(r.lifted),
        "inserted": bool(r.inserted),
        "err_mm": float(np.linalg.norm(pred[:3] - true[:3]) * 1e3) if r.lifted else None,
        "err_deg": float(abs(math.degrees(math.remainder(pred[3] - true[3], 2 * math.pi)))) if r.lifted else None,
        "error_mm": None if r.error is None else float(r.error) * 1e3,
        "best": r.best,
        "measure": outcome(family, r),
        "near_frame": None,
        "estimate": pred.tolist(),
        "displacement": true.tolist(),
        "search_s": float(getattr(r, "search_s", 0.0)),  # the search's simulated time (--search; 0: none ran)
    }


class Trial:
    """One trial of the evaluation: the part, where it truly lies and where the robot believes it
    does (``poses``: the belief, None where it is the truth, and the true pose), the simulator it
    executes in, and what was simulated already (specs that chose the same grasp and correction
    share one insertion)."""

    def __init__(self, cfg: EvalConfig, part: Any, sim: Any, index: int, t: int, seed: int, poses: tuple[Any, Any]) -> None:
        self.cfg, self.part, self.sim, self.index, self.t, self.seed, self.poses = cfg, part, sim, index, t, seed, poses
        self.inserted: dict[bytes, Any] = {}
        self.oracle_pool: list[tuple[int, Any]] | None = None

    def rows(self, spec: PlanSpec, run: Planning) -> list[dict[str, Any]]:
        """``spec``'s rows of this trial (one; an oracle's from :mod:`asmgrasp.pipeline.oracles`)."""
        cfg, part, seed = self.cfg, self.part, self.seed
        if spec.needs == "truth":  # an oracle: it makes its own row (asmgrasp.pipeline.oracles)
            return [spec.row(self, run)]  # type: ignore[attr-defined]
        plan = run.plan(spec)
        if plan.correction == "observed":
            return [observed_row(cfg, part, self.sim, plan, (self.index, self.t, seed), self.poses, spec.name)]
        belief, pose = self.poses
        seen_pose = belief or pose
        g = executed_grasp(part, plan.best.grasp, seen_pose, pose)
        key = np.concatenate([g.as_array(), plan.estimate.as_array()]).tobytes()
        if key not in self.inserted:
            self.inserted[key] = self.sim.insert(g, plan.estimate, seed, cfg.noise, belief=belief)
        row = trial_row(cfg.family, spec.name, self.index, self.t, seed, g, plan.estimate, self.inserted[key])
        frame = pose.apply(np.asarray(part.insertion_frame.position))[:2]
        where = pose.apply(np.asarray(part.geometric_center) + g.as_array()[:3])[:2]
        row["near_frame"] = bool(np.hypot(*(where - frame)) < 0.02)
        if cfg.floor_draws:
            row["floor_var_mm2"] = floor_variance(self.sim, row, seed, cfg)
        return [row]


def observed_row(
    cfg: EvalConfig,
    part: Any,
    sim: Any,
    plan: Any,
    trial: tuple[int, int, int],
    poses: tuple[Any, Any],
    variant: str = "observed",
) -> dict[str, Any]:
    """Trial ``trial`` (part, trial, seed)'s row of ``observed``: ``plan``'s grasp, the insertion
    corrected by the in-hand view (:class:`asmgrasp.planner.observe.Observer`; ``plan``'s estimate
    where the view is refused); ``poses``: the believed pose before the grasp (None: the truth)
    and the true one."""
    from asmgrasp.planner.observe import Observer, estimate_json

    index, t, seed = trial
    belief, pose = poses
    g = executed_grasp(part, plan.best.grasp, belief or pose, pose)
    observer = Observer(sim, part, plan.estimate, seed, belief)
    r = sim.insert(g, observer, seed, cfg.noise, belief=belief)
    row = trial_row(cfg.family, variant, index, t, seed, g, r.estimate, r)
    said = estimate_json(observer.last)
    row.update(
        {
            "observed": said["view"],
            "view_inliers": said["inliers"],
            "view_spread_mm": said["spread_mm"],
            "view_s": observer.seconds,
        }
    )
    return row


#: The first redraw index of the floor's draws (apart from the oracle's).
FLOOR_REDRAW = 1000


def floor_variance(sim: Any, row: dict[str, Any], seed: int, cfg: EvalConfig) -> float | None:
    """The sample variance (mm^2, summed over x, y, z) of the displacement of the row's grasp over
    the executed draw and ``floor_draws`` independent ones (lifted draws only; None under two)."""
    from asmgrasp.types import Grasp

    if not row["lifted"]:
        return None
    g = Grasp(*row["grasp"])
    d = [np.asarray(row["displacement"])]
    for j in range(cfg.floor_draws):
        r = sim.run(g, seed, cfg.noise, redraw=FLOOR_REDRAW + j)
        if r.lifted:
            d.append(r.displacement.as_array())
    if len(d) < 2:
        return None
    x = np.array(d)[:, :3] * 1e3
    return float(x.var(axis=0, ddof=1).sum())


def executed_grasp(part: Any, grasp: Any, seen: Any, true: Any) -> Any:
    """The grasp the robot executes on the true part when it planned ``grasp`` on the part at ``seen``."""
    from asmgrasp.types import Grasp

    if seen is true:
        return grasp
    centre = np.asarray(part.geometric_center)
    world = seen.apply(centre + grasp.as_array()[:3])
    local = true.rotation_matrix().T @ (world - np.asarray(true.position)) - centre
    return Grasp.wrapped(float(local[0]), float(local[1]), float(local[2]), seen.yaw + grasp.gtheta - true.yaw)
