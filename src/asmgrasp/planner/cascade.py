"""The cascade planner (paper section 3.2) and its variants.

Candidates are sampled as in training (centre uniform in the part's bounding box, gtheta uniform);
GQN scores all of them and keeps the ``keep`` best (those with Q_G at least ``min_quality``, at
least one); GDN predicts each survivor's displacement; IQN scores the survivors for the task at the
chosen tolerance and the best is executed with its insertion corrected by GDN's prediction.

The cascade ranks the survivors by their *expected task success*: Q_G times the mean of Q_I over
the family's tolerances up to the chosen one (all of them by default), that is the expected
fraction of those tolerances the insertion meets, a grasp that does not lift meeting none (for
gears: the expected best peg / 6). Every threshold's answer counts, not only the strictest, whose
successes are rare in the data. IQN sees GDN's predicted spread beside its estimate (when the GDN predicts one), so a
grasp whose displacement GDN cannot tell (a part pivoting between the pads by an amount its unknown
density and friction decide) scores low however good its point estimate looks.

Variants (the paper's ablations, two of ours and two references), all from the same candidates:
``random`` (the first candidate, no correction), ``gqn_only`` (best Q_G, zero displacement),
``gqn_gdn`` (best Q_G, corrected by GDN), ``confident`` (of GQN's survivors the one whose
displacement GDN is surest of, corrected by GDN), ``full_qi`` (the paper's cascade: ranked by Q_I
alone), ``full`` (the cascade, ranked by Q_G x Q_I), ``verified`` (``full``'s best few checked in
simulation: :mod:`asmgrasp.planner.verify`), and in the evaluation ``oracle_model`` and ``oracle``
(see :mod:`asmgrasp.pipeline.evaluate`).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from asmgrasp.cell import Cell, get_cell
from asmgrasp.errors import InputError
from asmgrasp.models import features
from asmgrasp.models.batch import GraspBatch, gdn_displacement, gqn_quality, iqn_quality
from asmgrasp.models.io import FAMILIES, Models
from asmgrasp.parts.part import Part
from asmgrasp.planner.config import PlanConfig
from asmgrasp.planner.spec import PlanSpec, get_spec, planned_names
from asmgrasp.sim.sampling import grasp_of, grasp_rows, sample_grasp_array, sample_grasps
from asmgrasp.types import Displacement, Grasp, Pose


@dataclass(frozen=True)
class Scored:
    grasp: Grasp
    quality: float  # Q_G
    displacement: Displacement | None  # GDN's prediction (world-aligned)
    insertion: float | None  # Q_I at the tolerance
    index: int  # in the candidate list
    spread: tuple[float, float, float, float] | None = None  # GDN's predicted std: x, y, z (m, grasp frame), dtheta (rad)
    grade: float | None = None  # the mean of Q_I over the tolerances up to the chosen one

    @property
    def expected_success(self) -> float | None:
        """Q_G x the mean Q_I over the tolerances up to the chosen one: the expected fraction of
        them the grasp meets (none when it does not lift)."""
        return None if self.grade is None else self.quality * self.grade

    def to_json(self) -> dict[str, Any]:
        return {
            "grasp": self.grasp.as_array().tolist(),
            "q_g": self.quality,
            "displacement": None if self.displacement is None else self.displacement.as_array().tolist(),
            "displacement_std": None if self.spread is None else list(self.spread),
            "q_i": self.insertion,
            "q_i_mean": self.grade,
            "expected_success": self.expected_success,
            "candidate": self.index,
        }


@dataclass(frozen=True)
class Plan:
    variant: str
    best: Scored
    runners_up: tuple[Scored, ...]
    candidates: int
    survivors: int
    timings_ms: dict[str, float]
    corrected: Displacement | None = None  # verified: the mean displacement of the simulated draws
    verification: dict[str, Any] | None = None  # verified: what was simulated (Verified.to_json)
    cell: dict[str, Any] | None = None  # the cell planned for (Cell.summary), and the networks' where another
    correction: str = "predicted"  # the spec's: "none" inserts as if the part had not moved

    @property
    def estimate(self) -> Displacement:
        """The displacement the insertion is corrected by (zero for variants without GDN; for
        ``verified`` the simulated draws' mean)."""
        if self.corrected is not None:
            return self.corrected
        if self.correction == "none" or self.best.displacement is None:
            return Displacement.zero()
        return self.best.displacement

    def to_json(self) -> dict[str, Any]:
        return {
            "variant": self.variant,
            "grasp": self.best.grasp.as_array().tolist(),
            "predicted_displacement": self.estimate.as_array().tolist(),
            "scores": {"q_g": self.best.quality, "q_i": self.best.insertion, "expected_success": self.best.expected_success},
            "predicted_displacement_std": None if self.best.spread is None else list(self.best.spread),
            "best": self.best.to_json(),
            "runners_up": [r.to_json() for r in self.runners_up],
            "candidates": self.candidates,
            "gqn_survivors": self.survivors,
            "timings_ms": self.timings_ms,
            **({"verification": self.verification} if self.verification is not None else {}),
            **({"cell": self.cell} if self.cell is not None else {}),
            "units": "SI: metres, radians; grasp: gx, gy, gz from the geometric centre (part frame), gtheta",
        }


def cell_record(models: Models, cell: Cell, other_gripper: bool = False) -> dict[str, Any]:
    """What a plan names of ``cell`` (:meth:`asmgrasp.cell.Cell.summary`), after checking that the
    networks were trained for its gripper geometry: refused in one line naming both grippers, or,
    with ``other_gripper``, allowed and the networks' cell named beside it."""
    trained, mine = models.cell.gripper, cell.gripper
    record = cell.summary()
    if trained.digest() == mine.digest():
        return record
    if not other_gripper:
        raise InputError(
            f"the networks at {models.source!r} were trained for the {trained.name} (gripper {trained.digest()}), "
            f"not the {mine.name} of cell {cell.name!r} (gripper {mine.digest()}): use networks trained for it "
            f"(asmgrasp reproduce --cell {cell.source or 'CELL'}) or allow them (--allow-other-gripper)"
        )
    return {**record, "networks": models.cell.summary()}


class Planner:
    """Plans grasps for one part from its depth image and pose, in ``cell`` (default: the cell the
    networks were trained for). Networks trained for another gripper geometry are refused, in one
    line naming both grippers; with ``other_gripper`` set they are used anyway (for measuring what
    that costs) and the plan names the networks' cell beside the planned one. The networks read
    patches of their own gripper's span; the candidates are the part's either way."""

    def __init__(
        self,
        models: Models,
        part: Part,
        config: PlanConfig | None = None,
        cell: Cell | str | None = None,
        other_gripper: bool = False,
    ) -> None:
        self.models = models
        self.part = part
        self.config = config or PlanConfig()
        if part.family not in FAMILIES:
            raise InputError(f"no task for family {part.family!r}")
        self.cell = models.cell if cell is None else get_cell(cell)
        self._cell_record = cell_record(models, self.cell, other_gripper)

    def candidates(self, rng: np.random.Generator, count: int | None = None) -> list[Grasp]:
        return sample_grasps(self.part, count or self.config.candidates, rng)

    @torch.no_grad()
    def score(self, depth: np.ndarray, pose: Pose, grasps: list[Grasp], stages: int = 3) -> dict[str, torch.Tensor]:
        """Q_G for every grasp; with ``stages`` >= 2 GDN's prediction, with 3 Q_I (all grasps)."""
        batch = self.batch(depth, pose, grasps)
        out = {"q_g": gqn_quality(self.models.gqn, batch)}
        logvar = None
        if stages >= 2:
            out["gdn_grasp"], out["gdn_world"], logvar = gdn_displacement(self.models.gdn, batch)
            if logvar is not None:
                out["gdn_std"] = features.predicted_std(logvar.double())
        if stages >= 3:
            q_all = self.iqn(batch, pose, out["gdn_grasp"], logvar)
            out["q_i"], out["q_i_mean"] = q_all[:, self.config.tolerance], self.grade(q_all)
            out["expected_success"] = out["q_g"] * out["q_i_mean"]
        return out

    def batch(self, depth: np.ndarray, pose: Pose, grasps: list[Grasp] | np.ndarray) -> GraspBatch:
        """The candidates' inputs on the part's depth image (lying at ``pose``), built once;
        ``grasps`` as :class:`Grasp`\\ s or (N, 4) rows of gx, gy, gz, gtheta."""
        rows = grasp_rows(grasps)
        n = len(rows)
        centre = pose.apply(np.asarray(self.part.geometric_center))
        return GraspBatch.build(
            torch.from_numpy(np.asarray(depth, dtype=np.float32)[None]),
            torch.from_numpy(np.tile(np.array([*pose.position, *pose.quaternion]), (n, 1))),
            torch.from_numpy(rows),
            torch.from_numpy(np.tile(centre, (n, 1))),
            torch.full((n,), features.CONTEXT_FAMILIES.index(self.part.family)),
            span=self.models.patch_span,
        )

    def survivors(self, q_g: torch.Tensor) -> torch.Tensor:
        """The candidates the cascade ranks, best Q_G first: at most ``keep`` with Q_G at least
        ``min_quality`` (the best one if none has it)."""
        good = torch.nonzero(q_g >= self.config.min_quality)[:, 0]
        if not len(good):
            return torch.argsort(q_g, descending=True)[:1]
        return good[torch.argsort(q_g[good], descending=True)][: self.config.keep]

    def iqn(self, batch: GraspBatch, pose: Pose, gdn_grasp: torch.Tensor, logvar: torch.Tensor | None = None) -> torch.Tensor:
        iqn = self.models.iqn.get(self.part.family)
        if iqn is None:
            raise InputError(f"the models at {self.models.source!r} have no IQN for {self.part.family}s")
        wants_spread = bool(iqn.config.spread)
        if wants_spread and logvar is None:
            raise InputError(
                f"the {self.part.family} IQN at {self.models.source!r} reads GDN's predicted spread, but its GDN predicts none"
            )
        centre = pose.apply(np.asarray(self.part.geometric_center))[:2]
        frame = pose.apply(np.asarray(self.part.insertion_frame.position))[:2]
        return iqn_quality(iqn, batch, torch.from_numpy((frame - centre)[None]), gdn_grasp, logvar)

    def grade(self, q_all: torch.Tensor) -> torch.Tensor:
        """The mean Q_I over the tolerances up to the chosen one."""
        k = q_all.shape[1]
        last = self.config.tolerance % k
        return q_all[:, : last + 1].mean(1)

    @torch.no_grad()
    def plan(
        self,
        depth: np.ndarray,
        pose: Pose,
        variant: str | PlanSpec = "full",
        rng: np.random.Generator | None = None,
        grasps: list[Grasp] | np.ndarray | None = None,
    ) -> Plan:
        """Plan with ``variant`` (a spec the networks alone choose by: :func:`planned_names`). The
        candidates are ``grasps`` (:class:`Grasp`\\ s or (N, 4) rows), else drawn from ``rng``.
        Callers outside the planner go through :func:`asmgrasp.planner.run.plan`."""
        spec = variant if isinstance(variant, PlanSpec) else get_spec(variant)
        return self.plan_variants(depth, pose, [spec], rng, grasps)[spec.name]

    @torch.no_grad()
    def plan_variants(
        self,
        depth: np.ndarray,
        pose: Pose,
        variants: list[str | PlanSpec] | tuple[str | PlanSpec, ...],
        rng: np.random.Generator | None = None,
        grasps: list[Grasp] | np.ndarray | None = None,
    ) -> dict[str, Plan]:
        """Plans of several variants from the same candidates, each network run once on each set of
        rows the variants share (GQN on all; GDN and IQN on GQN's survivors): the plans each
        variant's :meth:`plan` gives, at a fraction of the cost. Timings: each plan's own work."""
        specs = [v if isinstance(v, PlanSpec) else get_spec(v) for v in variants]
        for spec in specs:
            if spec.ranking is None or not spec.planned:
                raise InputError(f"variant must be one of {', '.join(planned_names())}, got {spec.name!r}")
        t0 = time.perf_counter()
        if grasps is None:
            rows = sample_grasp_array(self.part, self.config.candidates, rng if rng is not None else np.random.default_rng(0))
        else:
            rows = grasp_rows(grasps)
        shared = SharedAnswers(self, depth, pose, rows, (time.perf_counter() - t0) * 1e3)
        return {spec.name: self.plan_spec(spec, shared) for spec in specs}

    def answers(self, depth: np.ndarray, pose: Pose, grasps: list[Grasp] | np.ndarray) -> SharedAnswers:
        """The networks' answers on ``grasps`` (the part's depth image, lying at ``pose``), each
        computed once for every spec planned from them (:meth:`plan_spec`)."""
        t0 = time.perf_counter()
        rows = grasp_rows(grasps)
        return SharedAnswers(self, depth, pose, rows, (time.perf_counter() - t0) * 1e3)

    @torch.no_grad()
    def plan_spec(self, spec: PlanSpec, shared: SharedAnswers) -> Plan:
        """``spec``'s plan: its ranking's pool and order on the networks' answers, each network run
        only where the ranking or the correction asks for it."""
        cfg, ranking = self.config, spec.ranking
        assert ranking is not None
        t0 = time.perf_counter()
        rows = shared.rows
        timings: dict[str, float] = {}
        made = {"cell": self._cell_record, "correction": spec.correction}
        if ranking.pool == "first":
            best = Scored(grasp_of(rows[0]), float("nan"), None, None, 0)
            timings["total"] = shared.sample_ms + (time.perf_counter() - t0) * 1e3
            return Plan(spec.name, best, (), len(rows), len(rows), timings, **made)  # type: ignore[arg-type]
        q_g = shared.q_g(timings)
        best_q_g = ranking.pool == "quality"
        keep = torch.argsort(q_g, descending=True)[: cfg.runners_up + 1] if best_q_g else self.survivors(q_g)
        pool = RankedPool(shared, keep, timings)
        ranking_order = ranking.order(pool)
        if spec.correction != "none":
            pool.spread()  # the correction is GDN's prediction
        scored = [pool.scored(int(r), rows) for r in ranking_order[: cfg.runners_up + 1].tolist()]
        timings["total"] = shared.sample_ms + (time.perf_counter() - t0) * 1e3
        return Plan(spec.name, scored[0], tuple(scored[1:]), len(rows), len(keep), timings, **made)  # type: ignore[arg-type]


class RankedPool:
    """The candidates a ranking orders (``keep``: indices into the plan's rows, best Q_G first) and
    the networks' answers on them, each asked of :class:`SharedAnswers` when first needed: the
    :class:`asmgrasp.planner.spec.Pool` a :class:`~asmgrasp.planner.spec.Ranking` reads."""

    def __init__(self, shared: SharedAnswers, keep: torch.Tensor, timings: dict[str, float]) -> None:
        self.shared, self.keep, self.timings = shared, keep, timings
        self.gdn_world: torch.Tensor | None = None
        self.std: torch.Tensor | None = None
        self.q_all: torch.Tensor | None = None

    @property
    def q_g(self) -> torch.Tensor:
        return self.shared.q_g(self.timings)[self.keep]

    def rows(self) -> torch.Tensor:
        return torch.from_numpy(self.shared.rows[self.keep.numpy()])

    def spread(self) -> torch.Tensor | None:
        if self.gdn_world is None:
            _, self.gdn_world, logvar = self.shared.gdn(self.keep, self.timings)
            self.std = None if logvar is None else features.predicted_std(logvar.double())
        return self.std

    def _q_all(self) -> torch.Tensor:
        if self.q_all is None:
            self.spread()
            self.q_all = self.shared.iqn(self.keep, self.timings)
        return self.q_all

    def q_i(self) -> torch.Tensor:
        return self._q_all()[:, self.shared.planner.config.tolerance]

    def grade(self) -> torch.Tensor:
        return self.shared.planner.grade(self._q_all())

    def scored(self, r: int, rows: np.ndarray) -> Scored:
        """The pool's ``r``-th candidate with what was computed of it (GDN's prediction and spread
        where GDN ran, Q_I and its mean where IQN did)."""
        i = int(self.keep[r])
        disp = spread = q = mean = None
        if self.gdn_world is not None:
            d = self.gdn_world[r]
            disp = Displacement.of_row(d.tolist())
            spread = None if self.std is None else tuple(float(x) for x in self.std[r])
        if self.q_all is not None:
            q, mean = float(self.q_i()[r]), float(self.grade()[r])
        q_g = self.shared.q_g(self.timings)
        return Scored(grasp_of(rows[i]), float(q_g[i]), disp, q, i, spread, mean)  # type: ignore[arg-type]


class SharedAnswers:
    """One plan's candidates and the networks' answers on them, each computed once for every
    variant that asks (GDN and IQN per set of rows)."""

    def __init__(self, planner: Planner, depth: np.ndarray, pose: Pose, rows: np.ndarray, sample_ms: float) -> None:
        self.planner, self.depth, self.pose, self.rows, self.sample_ms = planner, depth, pose, rows, sample_ms
        self._batch: GraspBatch | None = None
        self._q_g: torch.Tensor | None = None
        self._gdn: dict[tuple[int, ...], tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]] = {}
        self._iqn: dict[tuple[int, ...], torch.Tensor] = {}

    def q_g(self, timings: dict[str, float]) -> torch.Tensor:
        if self._q_g is None:
            t0 = time.perf_counter()
            self._batch = self.planner.batch(self.depth, self.pose, self.rows)
            self._q_g = gqn_quality(self.planner.models.gqn, self._batch)
            timings["gqn"] = (time.perf_counter() - t0) * 1e3
        return self._q_g

    def gdn(self, keep: torch.Tensor, timings: dict[str, float]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        key = tuple(keep.tolist())
        if key not in self._gdn:
            assert self._batch is not None
            t0 = time.perf_counter()
            self._gdn[key] = gdn_displacement(self.planner.models.gdn, self._batch.select(keep))
            timings["gdn"] = (time.perf_counter() - t0) * 1e3
        return self._gdn[key]

    def iqn(self, keep: torch.Tensor, timings: dict[str, float]) -> torch.Tensor:
        key = tuple(keep.tolist())
        if key not in self._iqn:
            assert self._batch is not None
            gdn_grasp, _, logvar = self.gdn(keep, timings)
            t0 = time.perf_counter()
            self._iqn[key] = self.planner.iqn(self._batch.select(keep), self.pose, gdn_grasp, logvar)
            timings["iqn"] = (time.perf_counter() - t0) * 1e3
        return self._iqn[key]


def config_json(config: PlanConfig) -> str:
    return json.dumps(asdict(config))
