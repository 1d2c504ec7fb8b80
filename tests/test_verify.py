"""The verified variant: the cascade's best grasps checked in simulation before one is executed."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from asmgrasp.errors import InputError
from asmgrasp.models.io import load_models
from asmgrasp.parts import FAMILIES, generate_part, write_part
from asmgrasp.pipeline.evaluate import EVAL_SEED_BASE, EvalConfig, evaluate_part, trial_seed
from asmgrasp.planner.cascade import PlanConfig, Planner
from asmgrasp.planner.verify import VERIFY_REDRAW, verified_plan, verify
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.types import Displacement, Grasp, Pose


class _Scripted:
    """A stand-in simulator: grasp i's insertion under redraw r is ``outcomes[i][r - first]``;
    it records every call's redraw."""

    def __init__(self, outcomes: dict[float, list[tuple[bool, int | None, float]]], first: int = VERIFY_REDRAW) -> None:
        self.part = SimpleNamespace(family="gear", task=None)
        self.outcomes, self.first, self.redraws = outcomes, first, []  # type: ignore[var-annotated]

    def insert(self, grasp: Grasp, estimate: Any, seed: int, noise: Any = "default", redraw: Any = None, at: Any = None) -> Any:
        self.redraws.append(redraw)
        lifted, best, dx = self.outcomes[grasp.gx][redraw - self.first]
        return SimpleNamespace(
            lifted=lifted,
            inserted=best is not None,
            best=best,
            error=None,
            hole=0.0063,
            attempts=(SimpleNamespace(success=bool(best)),),
            displacement=Displacement(dx, 0.0, 0.0, 0.0),
        )

    def run(self, grasp: Grasp, seed: int, noise: Any = "default", redraw: Any = None, at: Any = None) -> Any:
        """The grasp trial its insertion under ``redraw`` begins with (recorded as ``-redraw``)."""
        self.redraws.append(-redraw)
        lifted, _, dx = self.outcomes[grasp.gx][redraw - self.first]
        return SimpleNamespace(lifted=lifted, displacement=Displacement(dx, 0.0, 0.0, 0.0))


def test_verify_takes_the_best_expected_outcome_and_corrects_by_its_draws_mean() -> None:
    """Three grasps, three draws each. A: best peg 6 once, then nothing lifted twice (graded 1/3);
    B and C: best peg 3 every time (0.5), so B wins the tie by the cascade's order. B's estimate
    is the mean of its draws' displacements. C with a 6 in its first draw beats B."""
    a, b, c = Grasp(0.001, 0, 0, 0), Grasp(0.002, 0, 0, 0), Grasp(0.003, 0, 0, 0)
    sim = _Scripted(
        {
            0.001: [(True, 6, 0.0), (False, None, 0.0), (False, None, 0.0)],
            0.002: [(True, 3, 0.001), (True, 3, 0.002), (True, 3, 0.006)],
            0.003: [(True, 3, 0.0), (True, 3, 0.0), (True, 3, 0.0)],
        }
    )
    v = verify(sim, [a, b, c], seed=5, draws=3)
    assert v.choice == 1 and v.grasp == b
    assert [o.graded for o in v.outcomes] == pytest.approx([1 / 3, 0.5, 0.5])
    assert v.estimate.dx == pytest.approx(0.003)
    assert all(r >= VERIFY_REDRAW for r in sim.redraws)  # never the executed draw (redraw None)
    v = verify(sim, [a, c, b], seed=5, draws=3)
    assert v.grasp == c  # ties go to the cascade's order
    sim.outcomes[0.003][0] = (True, 6, 0.0)
    assert verify(sim, [a, b, c], seed=5, draws=3).grasp == c  # 6, 3, 3 beats 3, 3, 3


def test_verify_drops_a_grasp_once_it_cannot_win_and_chooses_as_without() -> None:
    """A lifts to peg 6 in all four draws (graded 1); B's first draw lifts nothing, so B can reach
    at most 3/4 < 1: dropped after one draw. C ties A at best and is simulated to the end."""
    a, b, c = Grasp(0.001, 0, 0, 0), Grasp(0.002, 0, 0, 0), Grasp(0.003, 0, 0, 0)
    full = [(True, 6, 0.001)] * 4
    sim = _Scripted({0.001: full, 0.002: [(False, None, 0.0), *full[:3]], 0.003: full})
    pruned = verify(sim, [a, b, c], seed=5, draws=4)
    assert len(sim.redraws) == 4 + 1 + 4 and pruned.simulated == 9 and pruned.requested == 12
    assert [o.draws for o in pruned.outcomes] == [4, 1, 4]
    sim.redraws.clear()
    every = verify(sim, [a, b, c], seed=5, draws=4, prune=False)
    assert len(sim.redraws) == 12 and (every.choice, every.estimate) == (pruned.choice, pruned.estimate) == (0, pruned.estimate)
    from asmgrasp.planner.verify import score_bounds

    assert score_bounds([0.0], 4, "mean") == (0.0, 0.75) and score_bounds([1.0, 1.0, 1.0, 0.5], 4, "mean") == (0.875, 0.875)
    low, high = score_bounds([0.0, 1.0], 4, "quantile")
    assert low == pytest.approx(0.0) and high == pytest.approx(0.75)


def test_successive_halving_doubles_the_draws_as_it_halves_the_grasps() -> None:
    """Four grasps, four draws. A fails its first draw and lifts to peg 6 after (graded 0.75: what
    every draw chooses); B peg 3 throughout (0.5); C peg 6 first, then nothing (0.25); D peg 4
    throughout (0.67). Halving keeps the better half of the first draws, C and D, gives them a
    second, keeps D, which is chosen: its last two draws are grasp trials only, which make its
    correction: 6 insertions and 2 grasp trials for 16 insertions, D's correction and lift rate
    those of every draw, its graded success over its two insertions."""
    grasps = [Grasp(x, 0, 0, 0) for x in (0.001, 0.002, 0.003, 0.004)]
    none = (False, None, 0.0)
    sim = _Scripted(
        {
            0.001: [none, *[(True, 6, 0.001)] * 3],
            0.002: [(True, 3, 0.0)] * 4,
            0.003: [(True, 6, 0.0), none, none, none],
            0.004: [(True, 4, 0.002)] * 4,
        }
    )
    every = verify(sim, grasps, seed=5, draws=4, prune=False)
    sim.redraws.clear()
    halved = verify(sim, grasps, seed=5, draws=4, schedule="halving")
    assert every.choice == 0 and halved.choice == 3 and halved.grasp == grasps[3]
    assert halved.simulated == 6 and halved.grasp_only == 2 and len(sim.redraws) == 8 and halved.requested == 16
    assert sorted(sim.redraws[-2:]) == [-(VERIFY_REDRAW + 3), -(VERIFY_REDRAW + 2)]  # its last two: grasp trials
    assert [o.draws for o in halved.outcomes] == [1, 1, 2, 4] and halved.outcomes[3].insertions == 2
    d, e = halved.outcomes[3], every.outcomes[3]
    assert (d.displacement, d.lift_rate, d.graded) == (e.displacement, e.lift_rate, e.graded)
    assert halved.estimate == every.outcomes[3].displacement
    assert sorted(sim.redraws[:4]) == [VERIFY_REDRAW] * 4  # one draw of each first, the same draw
    with pytest.raises(InputError, match="schedule must be one of all, halving, got 'thirds'"):
        verify(sim, grasps, seed=5, draws=4, schedule="thirds")
    # two grasps: one draw each, then the better one's other three
    sim.redraws.clear()
    two = verify(sim, grasps[2:], seed=5, draws=4, schedule="halving")
    assert (two.simulated, two.grasp_only) == (2, 3) and [o.draws for o in two.outcomes] == [4, 1] and two.choice == 0
    # draws exhausted with two left (three grasps, two draws): both complete, the better chosen
    three = verify(sim, grasps[1:], seed=5, draws=2, schedule="halving")
    assert [o.draws for o in three.outcomes] == [1, 2, 2] and three.grasp == grasps[3]


def test_verification_in_parallel_and_pruned_chooses_what_the_serial_check_of_every_draw_does() -> None:
    models = load_models()
    for family, index in (("gear", 0), ("shape", 1)):
        part = generate_part(FAMILIES[family], EVAL_SEED_BASE + 5, index)
        sim = InsertionSimulator(part)
        planner = Planner(models, part, PlanConfig(candidates=200, runners_up=3))
        pose, depth = sim.table_view(4)
        full = planner.plan(depth, pose, "full", np.random.default_rng(4))
        serial = verified_plan(full, sim, 4, k=4, draws=3, prune=False)
        fast = verified_plan(full, sim, 4, k=4, draws=3, workers=2)
        assert fast.best.index == serial.best.index and fast.estimate == serial.estimate
        assert fast.verification is not None and serial.verification is not None
        assert fast.verification["simulated"] <= serial.verification["simulated"] == 12
        complete = [o for o in fast.verification["outcomes"] if o["draws"] == 3]
        ranks = {c["cascade_rank"] for c in complete}
        assert complete == [o for o in serial.verification["outcomes"] if o["cascade_rank"] in ranks]
        assert len(sim.replicas(2)) == 2 and sim.replicas(2)[1] is sim.replicas(2)[1]  # built once, kept


def test_a_part_dropped_at_a_given_pose_settles_there() -> None:
    part = generate_part(FAMILIES["bracket"], 3, 1)
    sim = GraspSimulator(part)
    at = Pose.planar(0.012, -0.02, 0.7)
    pose, _ = sim.table_view(11, at=at)
    centre = pose.apply(np.asarray(part.geometric_center))
    want = at.apply(np.asarray(part.geometric_center))
    assert np.hypot(*(centre[:2] - want[:2])) < 0.002
    assert abs(math.remainder(pose.yaw - 0.7, 2 * math.pi)) < 0.02
    seeded, _ = sim.table_view(11)
    assert np.hypot(*(np.asarray(seeded.position[:2]) - np.asarray(pose.position[:2]))) > 0.005  # not the seed's place


def test_verified_plan_checks_the_cascades_best_and_reports_what_it_simulated() -> None:
    part = generate_part(FAMILIES["gear"], EVAL_SEED_BASE + 5, 0)
    sim = InsertionSimulator(part)
    planner = Planner(load_models(), part, PlanConfig(candidates=120, runners_up=3))
    pose, depth = sim.table_view(2)
    full = planner.plan(depth, pose, "full", np.random.default_rng(0))
    plan = verified_plan(full, sim, 2, k=3, draws=2)
    ranked = [full.best, *full.runners_up][:3]
    info = plan.verification
    assert plan.variant == "verified" and info is not None and info["checked"] == 3 and info["draws"] == 2
    assert plan.best == ranked[info["cascade_rank"]]
    assert {s.index for s in (plan.best, *plan.runners_up)} == {s.index for s in ranked}
    keys = [(-o["graded_success"], -o["lift_rate"], math.inf if o["measure"] is None else o["measure"]) for o in info["outcomes"]]
    assert keys == sorted(keys)  # best first
    assert plan.estimate.as_array().tolist() == pytest.approx(info["outcomes"][0]["displacement"])
    assert json.loads(json.dumps(plan.to_json()))["verification"]["cascade_rank"] == info["cascade_rank"]
    with pytest.raises(InputError, match="full cascade"):
        verified_plan(planner.plan(depth, pose, "gqn_only", np.random.default_rng(0)), sim, 2)
    with pytest.raises(InputError, match="needs a plan with 4 runners-up"):
        verified_plan(full, sim, 2, k=5)  # the plan ranks four
    with pytest.raises(InputError, match="k must be an integer in"):
        verified_plan(full, sim, 2, k=0)


def test_the_evaluation_runs_verified_on_the_same_trials_with_or_without_the_oracles() -> None:
    cfg = EvalConfig("shape", parts=1, trials=1, seed=3, candidates=60, oracle_candidates=2, verify=2, verify_draws=2)
    rows = evaluate_part((cfg, None, 0, None))
    by = {r["variant"]: r for r in rows}
    assert "verified" in by and by["verified"]["seed"] == by["full"]["seed"] == trial_seed(cfg, 0, 0)
    part = generate_part(FAMILIES["shape"], EVAL_SEED_BASE + 3, 0)
    sim = InsertionSimulator(part)
    planner = Planner(load_models(), part, PlanConfig(candidates=60, runners_up=5))
    seed = by["full"]["seed"]
    pose, depth = sim.table_view(seed)
    grasps = planner.candidates(np.random.default_rng(np.random.SeedSequence([seed, 0xCA4D])))
    want = verified_plan(planner.plan(depth, pose, "full", grasps=grasps), sim, seed, 2, 2)
    assert by["verified"]["grasp"] == want.best.grasp.as_array().tolist()
    assert by["verified"]["estimate"] == pytest.approx(want.estimate.as_array().tolist())
    bare = evaluate_part((replace(cfg, oracles=False), None, 0, None))  # the same trials without the oracles
    assert bare == [r for r in rows if not r["variant"].startswith("oracle")] and len(bare) < len(rows)
    with pytest.raises(InputError, match=r"EvalConfig\.verify must be an integer in"):
        EvalConfig("shape", verify=-1)


def test_plan_cli_verify(tmp_path: Path) -> None:
    part = generate_part(FAMILIES["gear"], EVAL_SEED_BASE + 5, 1)
    path = write_part(part, tmp_path)
    base = [sys.executable, "-m", "asmgrasp", "plan", "--part", str(path), "--family", "gear", "--candidates", "80"]
    out = subprocess.run([*base, "--verify", "2", "--verify-draws", "1", "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    plan = json.loads(out.stdout)
    assert plan["variant"] == "verified" and plan["verification"]["checked"] == 2
    bad = subprocess.run([*base, "--verify", "2", "--variant", "gqn_only"], capture_output=True, text=True)
    assert bad.returncode != 0 and "--verify checks the full cascade's plan" in bad.stderr
    bad = subprocess.run([*base, "--verify", "99"], capture_output=True, text=True)
    assert bad.returncode != 0 and "--verify must be an integer in [0, 64]" in bad.stderr and "Traceback" not in bad.stderr
    out = subprocess.run(
        [*base, "--verify", "3", "--verify-draws", "2", "--verify-schedule", "halving", "--json"], capture_output=True, text=True
    )
    assert out.returncode == 0, out.stderr
    checked = json.loads(out.stdout)["verification"]
    assert checked["schedule"] == "halving" and checked["simulated"] <= 3 + 2 * 1
    for args, word in (
        (["--verify", "3", "--verify-schedule", "thirds"], "thirds"),
        (["--verify-schedule", "halving"], "--verify"),
    ):
        bad = subprocess.run([*base, *args], capture_output=True, text=True)
        assert bad.returncode == 2 and word in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_a_verification_for_the_view_corrects_each_draw_by_its_in_hand_view() -> None:
    """``robust="observed"``: each draw's insertion is corrected by that draw's in-hand view (the
    grasps chosen for the view); the evaluation then adds ``observed_robust``, verified_robust's
    grasp executed with the view, on the same trial as ``observed``."""
    part = generate_part(FAMILIES["bracket"], EVAL_SEED_BASE + 3, 0)
    sim = InsertionSimulator(part)
    planner = Planner(load_models(), part, PlanConfig(candidates=60, runners_up=2))
    pose, depth = sim.table_view(7)
    plan = planner.plan(depth, pose, "full", grasps=planner.candidates(np.random.default_rng(7)))
    seen = verified_plan(plan, sim, 7, 2, 2, robust="observed")
    assert seen.verification is not None and seen.verification["robust"] == "observed"
    outcomes = seen.verification["outcomes"]
    assert all(0.0 <= o["graded_success"] <= 1.0 for o in outcomes) and outcomes[0]["draws"] == 2
    with pytest.raises(InputError, match="needs each grasp's prediction"):
        verify(sim, [plan.best.grasp], 7, draws=1, robust="observed")
    cfg = EvalConfig("bracket", parts=1, trials=1, seed=3, candidates=60, oracles=False, observe=True, verify=2, verify_draws=2)
    rows = evaluate_part((replace(cfg, verify_robust="observed"), None, 0, None))
    by = {r["variant"]: r for r in rows}
    assert {"verified", "verified_robust", "observed", "observed_robust"} <= set(by)
    assert by["observed_robust"]["grasp"] == by["verified_robust"]["grasp"] and by["observed"]["grasp"] == by["verified"]["grasp"]
    assert by["observed_robust"]["seed"] == by["observed"]["seed"]


def test_halvings_chosen_grasp_is_corrected_by_its_grasp_trials_as_by_its_insertions() -> None:
    """Halving's last grasp gets its last draws as grasp trials only: on a real simulator they are
    the trials its insertions would begin with, so its correction is, to the bit, the mean
    displacement of the lifted draws of every insertion of it."""
    from asmgrasp.planner.verify import mean_displacement

    part = generate_part(FAMILIES["gear"], EVAL_SEED_BASE + 5, 0)
    sim = InsertionSimulator(part)
    planner = Planner(load_models(), part, PlanConfig(candidates=200, runners_up=3))
    pose, depth = sim.table_view(4)
    full = planner.plan(depth, pose, "full", np.random.default_rng(4))
    v = verify(sim, [s.grasp for s in (full.best, *full.runners_up)][:4], 4, draws=4, schedule="halving", workers=2)
    assert v.grasp_only == 2 and v.outcomes[v.choice].insertions == 2 and v.simulated == 6
    inserted = [sim.insert(v.grasp, "true", 4, redraw=VERIFY_REDRAW + j) for j in range(4)]
    lifted = [r.displacement for r in inserted if r.lifted]
    assert lifted and v.estimate == mean_displacement(lifted)
    assert v.outcomes[v.choice].lift_rate == len(lifted) / 4
