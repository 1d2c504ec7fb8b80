"""The cascade planner, its variants, the paired evaluation, the bootstrap, reproduction."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from asmgrasp.cell import default_cell
from asmgrasp.models.io import load_models
from asmgrasp.parts import FAMILIES, generate_part, write_part
from asmgrasp.pipeline.evaluate import EVAL_SEED_BASE, EvalConfig, available_variants, evaluate_part
from asmgrasp.pipeline.summary import bootstrap_ci
from asmgrasp.planner.cascade import PlanConfig, Planner
from asmgrasp.planner.spec import planned_names
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Grasp


def _scene(family: str, index: int = 0, seed: int = 1) -> tuple[Planner, object, np.ndarray, object]:
    part = generate_part(FAMILIES[family], EVAL_SEED_BASE + 5, index)
    pose, depth = GraspSimulator(part).table_view(seed)
    return Planner(load_models(), part, PlanConfig(candidates=300, keep=40)), pose, depth, part


def test_observe_is_what_the_trial_sees() -> None:
    part = generate_part(FAMILIES["bracket"], 3, 1)
    sim = GraspSimulator(part)
    pose, depth = sim.table_view(11)
    r = sim.run(Grasp(0.0, 0.0, 0.0, 0.3), 11)
    assert pose.to_json() == r.part_pose.to_json() and np.array_equal(depth, r.depth)


def test_the_funnel_feeds_each_stage_only_the_last_ones_survivors() -> None:
    planner, pose, depth, _ = _scene("gear")
    seen: dict[str, list[int]] = {"gqn": [], "gdn": [], "iqn": []}
    models = planner.models
    for name, net in (("gqn", models.gqn), ("gdn", models.gdn), ("iqn", models.iqn["gear"])):
        run = net.inference  # the planner runs them on ONNX Runtime (asmgrasp.models.runtime)
        net.inference = lambda p, v, run=run, name=name: (seen[name].append(len(p)), run(p, v))[1]
    plan = planner.plan(depth, pose, "full", np.random.default_rng(0))
    assert seen["gqn"] == [300]
    assert seen["gdn"] == [plan.survivors] and seen["iqn"] == [plan.survivors]
    assert 1 <= plan.survivors <= 40
    scores = planner.score(depth, pose, planner.candidates(np.random.default_rng(0)), stages=1)["q_g"]
    survivors = {s.index for s in (plan.best, *plan.runners_up)}
    threshold = torch.sort(scores, descending=True).values[plan.survivors - 1]
    assert all(scores[i] >= threshold for i in survivors)  # only GQN's best reach IQN
    best = plan.best.expected_success
    assert best is not None and all(best >= r.expected_success for r in plan.runners_up)  # ranked by Q_G x Q_I


def test_variants_differ_only_where_they_should() -> None:
    planner, pose, depth, _ = _scene("bracket", 1)
    grasps = planner.candidates(np.random.default_rng(3))
    plans = {v: planner.plan(depth, pose, v, grasps=grasps) for v in ("random", "gqn_only", "gqn_gdn", "full")}
    assert plans["random"].best.grasp == grasps[0] and plans["random"].estimate.as_array().tolist() == [0.0] * 4
    assert plans["gqn_only"].best.grasp == plans["gqn_gdn"].best.grasp  # both take the best Q_G
    assert plans["gqn_only"].estimate.as_array().tolist() == [0.0] * 4
    assert plans["gqn_gdn"].estimate.as_array().tolist() != [0.0] * 4  # corrected by GDN
    assert plans["full"].best.quality >= planner.config.min_quality or plans["full"].survivors == 1
    q = planner.score(depth, pose, grasps, stages=1)["q_g"]
    assert plans["gqn_only"].best.index == int(torch.argmax(q))


def test_evaluation_is_paired_and_the_oracle_never_loses_to_random() -> None:
    cfg = EvalConfig("shape", parts=1, trials=2, seed=4, candidates=60, oracle_candidates=6, bootstrap=50)
    rows = evaluate_part((cfg, None, 0, None))
    for t in range(2):
        trial = [r for r in rows if r["trial"] == t]
        assert {r["variant"] for r in trial} == set(available_variants(cfg, load_models()))
        assert len({r["seed"] for r in trial}) == 1  # the same pose and noise draws for every variant
        rnd, orc = next(r for r in trial if r["variant"] == "random"), next(r for r in trial if r["variant"] == "oracle")
        assert (not orc["lifted"], orc["measure"]) <= (not rnd["lifted"], rnd["measure"])
    again = evaluate_part((cfg, None, 0, None))
    assert json.dumps(rows, default=str) == json.dumps(again, default=str)  # reproducible
    # the honest oracle's estimate is the displacement of its grasp under an independent draw, not
    # the executed draw's (which the other oracle uses)
    from asmgrasp.pipeline.oracles import ORACLE_MODEL_REDRAW
    from asmgrasp.sim.insert import InsertionSimulator

    sim = InsertionSimulator(generate_part(FAMILIES["shape"], EVAL_SEED_BASE + 4, 0))
    for r in (r for r in rows if r["variant"] == "oracle_model"):
        g = Grasp(*r["grasp"])
        other = sim.insert(g, "true", r["seed"], "default", redraw=ORACLE_MODEL_REDRAW)
        assert np.allclose(r["estimate"], other.displacement.as_array())
        if r["lifted"]:
            assert not np.allclose(r["estimate"], sim.insert(g, "true", r["seed"]).displacement.as_array())


def test_the_expected_outcome_oracle_averages_draws_over_gqn_survivors_and_the_floor_is_measured() -> None:
    from asmgrasp.pipeline.evaluate import graded_success
    from asmgrasp.pipeline.oracles import ORACLE_MODEL_REDRAW, oracle_pool
    from asmgrasp.sim.insert import InsertionSimulator

    cfg = EvalConfig(
        "gear", parts=1, trials=1, seed=9, candidates=80, oracle_candidates=4, oracle_draws=3, oracle_pool="survivors",
        floor_draws=2, bootstrap=20,
    )  # fmt: skip
    rows = evaluate_part((cfg, None, 0, None))
    part = generate_part(FAMILIES["gear"], EVAL_SEED_BASE + 9, 0)
    sim = InsertionSimulator(part)
    planner = Planner(load_models(), part, PlanConfig(candidates=80))
    seed = rows[0]["seed"]
    pose, depth = sim.table_view(seed)
    grasps = planner.candidates(np.random.default_rng(np.random.SeedSequence([seed, 0xCA4D])))
    pool = oracle_pool(cfg, planner, depth, pose, grasps)
    q = planner.score(depth, pose, grasps, stages=1)["q_g"].numpy()
    assert [k for k, _ in pool] == [int(i) for i in np.argsort(-q, kind="stable")[:4]]  # GQN's best four
    assert [k for k, _ in pool] == planner.survivors(torch.from_numpy(q))[:4].tolist()  # the cascade's pool
    pick = next(r for r in rows if r["variant"] == "oracle_model")
    chosen = [k for k, g in pool if g.as_array().tolist() == pick["grasp"]]
    assert len(chosen) == 1
    scores = {}
    for k, g in pool:  # the pick has the best mean graded success over its three independent draws
        outs = [sim.insert(g, "true", seed, redraw=ORACLE_MODEL_REDRAW + j) for j in range(3)]
        scores[k] = np.mean([graded_success("gear", o) for o in outs])
        if k == chosen[0]:
            lifted = np.array([o.displacement.as_array() for o in outs if o.lifted])
            assert np.allclose(pick["estimate"][:3], lifted[:, :3].mean(0))  # corrected by the draws' mean
    assert scores[chosen[0]] == max(scores.values())
    measured = [r for r in rows if r["variant"] != "oracle"]
    assert all(r["floor_var_mm2"] is None for r in measured if not r["lifted"])
    assert any(r["floor_var_mm2"] is not None for r in measured)
    assert all(r["floor_var_mm2"] >= 0.0 for r in measured if r["floor_var_mm2"] is not None)


def test_graded_success_is_the_fraction_of_thresholds_met() -> None:
    from types import SimpleNamespace

    from asmgrasp.pipeline.evaluate import graded_success

    def result(best: int | None, error: float | None, seated: bool = True, inserted: bool = True) -> Any:
        return SimpleNamespace(inserted=inserted, best=best, error=error, attempts=(SimpleNamespace(success=seated),))

    assert graded_success("gear", result(3, None)) == 0.5
    assert graded_success("gear", result(6, None, inserted=False)) == 0.0
    assert graded_success("shape", result(4, None)) == 1.0
    assert graded_success("bracket", result(None, 0.006)) == 0.5  # 6 mm: within 16.65 and 8.32 mm, not 5.55 or 4.16
    assert graded_success("bracket", result(None, 0.001, seated=False)) == 0.0  # resting on a wall meets none


def test_bootstrap_covers_a_known_mean() -> None:
    values = np.random.default_rng(0).normal(0.0, 1.0, 400)
    lo, hi = bootstrap_ci(values, np.mean, 2000, 1)
    assert lo < 0.0 < hi
    assert 0.15 < hi - lo < 0.25  # about 2 x 1.96 / sqrt(400)


def test_plan_cli(tmp_path: Path) -> None:
    path = write_part(generate_part(FAMILIES["gear"], 3, 0), tmp_path)
    cmd = [sys.executable, "-m", "asmgrasp", "plan", "--part", str(path), "--family", "gear"]
    r = subprocess.run([*cmd, "--json", "--out", str(tmp_path / "plan.png")], capture_output=True, text=True, check=True)
    plan = json.loads(r.stdout)
    assert len(plan["grasp"]) == 4 and len(plan["predicted_displacement"]) == 4
    assert 0.0 <= plan["scores"]["q_g"] <= 1.0 and 0.0 <= plan["scores"]["q_i"] <= 1.0
    assert len(plan["runners_up"]) == 5 and (tmp_path / "plan.png").stat().st_size > 10_000
    bad = subprocess.run(
        [sys.executable, "-m", "asmgrasp", "plan", "--part", str(path), "--family", "bracket"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "does not match" in bad.stderr


def test_the_pose_error_mode_plans_on_an_estimate_and_executes_on_the_truth() -> None:
    from asmgrasp.cell import get_cell
    from asmgrasp.pipeline.evaluate import estimated_view
    from asmgrasp.pipeline.trials import executed_grasp
    from asmgrasp.sim.insert import InsertionSimulator

    part = generate_part(FAMILIES["gear"], EVAL_SEED_BASE + 5, 0)
    sim = InsertionSimulator(part)
    pose, depth = sim.table_view(3)
    est, est_depth = estimated_view(sim, part, pose, 3, get_cell("franka_paper_robot").perception)
    shift = np.hypot(est.position[0] - pose.position[0], est.position[1] - pose.position[1])
    assert 0 < shift <= 0.005 + 1e-12 and abs(math.remainder(est.yaw - pose.yaw, 2 * math.pi)) <= math.radians(5) + 1e-9
    assert not np.array_equal(depth, est_depth)
    g = Grasp(0.01, -0.005, 0.002, 0.4)
    same = executed_grasp(part, g, pose, pose)
    assert same == g
    moved = executed_grasp(part, g, est, pose)  # the same grasp in the world, seen from the true part
    centre = np.asarray(part.geometric_center)
    a = est.apply(centre + g.as_array()[:3])
    b = pose.apply(centre + moved.as_array()[:3])
    assert np.allclose(a, b, atol=1e-9)
    cfg = EvalConfig("gear", parts=1, trials=1, seed=2, candidates=40, oracle_candidates=3, bootstrap=20, pose_error=True)
    rows = evaluate_part((cfg, None, 0, None))
    assert {r["variant"] for r in rows} == set(available_variants(cfg, load_models()))


def test_onnx_export_matches_pytorch_and_plans_the_same(tmp_path: Path) -> None:
    from asmgrasp.models.export import export_onnx, load_onnx_models
    from asmgrasp.models.io import shipped_models_dir

    report = export_onnx(shipped_models_dir(), tmp_path / "onnx", samples=64)
    assert set(report) == {"gqn", "gdn", "iqn_bracket", "iqn_gear", "iqn_shape"}
    assert all(r["max_abs_diff"] < 1e-4 * max(1.0, r["output_scale"]) for r in report.values())
    planner, pose, depth, part = _scene("bracket", 2)
    onnx = Planner(load_onnx_models(tmp_path / "onnx"), part, planner.config)
    grasps = planner.candidates(np.random.default_rng(8))
    a = planner.plan(depth, pose, "full", grasps=grasps)
    b = onnx.plan(depth, pose, "full", grasps=grasps)
    assert a.best.index == b.best.index and abs(a.best.quality - b.best.quality) < 1e-4
    assert np.allclose(a.estimate.as_array(), b.estimate.as_array(), atol=1e-6)


def test_variants_planned_together_are_the_variants_planned_alone() -> None:
    planner, pose, depth, _ = _scene("shape", 2)
    grasps = planner.candidates(np.random.default_rng(5))
    together = planner.plan_variants(depth, pose, list(planned_names()), grasps=grasps)
    for variant in planned_names():
        alone, shared = planner.plan(depth, pose, variant, grasps=grasps), together[variant]
        a, b = [alone.best, *alone.runners_up], [shared.best, *shared.runners_up]
        assert json.dumps([s.to_json() for s in a]) == json.dumps([s.to_json() for s in b]), variant  # NaN: random's Q_G
        assert alone.survivors == shared.survivors
    assert together["full"].best.index != together["random"].best.index  # the variants differ at all


def test_the_planner_runs_the_networks_on_onnx_runtime_and_plans_as_pytorch(tmp_path: Path) -> None:
    from asmgrasp.models.runtime import Session, compile_for_inference

    planner, pose, depth, part = _scene("gear", 1)
    assert all(isinstance(n.inference, Session) for n in (planner.models.gqn, planner.models.gdn, *planner.models.iqn.values()))
    eager = load_models()
    for net in (eager.gqn, eager.gdn, *eager.iqn.values()):
        net.inference = None
    reference = Planner(eager, part, planner.config)
    for seed in range(4):
        grasps = planner.candidates(np.random.default_rng(seed))
        a, b = planner.plan(depth, pose, "full", grasps=grasps), reference.plan(depth, pose, "full", grasps=grasps)
        assert a.best.index == b.best.index and [r.index for r in a.runners_up] == [r.index for r in b.runners_up]
        assert abs(a.best.quality - b.best.quality) < 1e-5
        assert np.allclose(a.estimate.as_array(), b.estimate.as_array(), atol=1e-7)
    # the export is cached by the weights' digest; a damaged cache entry is exported again
    net = compile_for_inference(load_models().gqn, cache=tmp_path)
    patch, vector = torch.zeros(3, 1, 32, 32), torch.zeros(3, net.config.vector)
    with torch.no_grad():
        first = net.inference(patch, vector)
        (entry,) = tmp_path.glob("*.onnx")
        entry.write_bytes(entry.read_bytes()[:1000])
        again = compile_for_inference(load_models().gqn, cache=tmp_path).inference(patch, vector)
        assert torch.equal(first, again) and torch.allclose(first, net(patch, vector), atol=1e-5)
    assert entry.stat().st_size > 100_000  # rewritten whole
    # prepare builds a session now (asmgrasp serve's start), from the cache: no first plan waits for it
    from asmgrasp.models.runtime import prepare

    ready = compile_for_inference(load_models().gdn, cache=tmp_path / "ready")
    prepare([ready, torch.nn.Linear(1, 1)])  # a network without a session is left alone
    assert ready.inference.built and len(list((tmp_path / "ready").glob("*.onnx"))) == 1


class _Table(torch.nn.Module):
    """A stand-in network whose outputs are looked up by the grasp (its vector's first number)."""

    def __init__(self, config: Any, rows: dict[float, list[float]]) -> None:
        super().__init__()
        self.config = config
        self.cell = default_cell()  # what a trained network carries: the cell it was trained for
        self.rows = rows

    def forward(self, patch: torch.Tensor, vector: torch.Tensor) -> torch.Tensor:
        keys = list(self.rows)
        out = []
        for x in vector[:, 0].tolist():
            out.append(self.rows[min(keys, key=lambda k: abs(k - x))])
        return torch.tensor(out)


def test_the_cascade_ranks_by_expected_success_on_a_hand_made_case() -> None:
    """Three grasps: A lifts surely but inserts badly (Q_G 0.99, Q_I 0.30), B the reverse (0.60,
    0.90), C both well (0.95, 0.70). Expected success Q_G x Q_I: 0.30, 0.54, 0.67, so the cascade
    takes C; the paper's ranking by Q_I alone takes B, GQN-only A. GDN is surest about B."""
    from typing import cast

    from asmgrasp.models.io import Models
    from asmgrasp.models.nets import NetConfig

    planner, pose, depth, part = _scene("gear")
    grasps = [Grasp(-0.01, 0.0, 0.0, 0.0), Grasp(0.0, 0.0, 0.0, 0.0), Grasp(0.01, 0.0, 0.0, 0.0)]
    x = planner.batch(depth, pose, grasps).geo["to_centre"][:, 0].float().tolist()

    def logit(p: float) -> float:
        return math.log(p / (1 - p))

    gqn = _Table(NetConfig.for_kind("gqn"), {x[0]: [logit(0.99)], x[1]: [logit(0.60)], x[2]: [logit(0.95)]})
    # GDN: no displacement, (sin, cos) of zero, log-variances: B surest, then C, then A
    gdn = _Table(
        NetConfig.for_kind("gdn", uncertainty=True),
        {
            x[0]: [0, 0, 0, 0, 1, 2.0, 2.0, 2.0, -4],
            x[1]: [0, 0, 0, 0, 1, -2.0, -2.0, -2.0, -4],
            x[2]: [0, 0, 0, 0, 1, 0, 0, 0, -4],
        },
    )
    iqn_config = NetConfig.for_kind("iqn", "gear", spread=True)
    iqn = _Table(iqn_config, {x[0]: [logit(0.30)] * 6, x[1]: [logit(0.90)] * 6, x[2]: [logit(0.70)] * 6})
    models = Models(cast(Any, gqn), cast(Any, gdn), {"gear": cast(Any, iqn)}, "hand-made")
    p = Planner(models, part, PlanConfig(candidates=3, keep=3, min_quality=0.5))
    picks = {v: p.plan(depth, pose, v, grasps=grasps).best for v in ("gqn_only", "full_qi", "full", "confident")}
    assert [picks[v].index for v in ("gqn_only", "full_qi", "full", "confident")] == [0, 1, 2, 1]
    assert picks["full"].expected_success == pytest.approx(0.95 * 0.70, abs=1e-4)
    assert picks["confident"].spread is not None and picks["confident"].spread[0] == pytest.approx(math.exp(-1) / 100, rel=1e-4)
