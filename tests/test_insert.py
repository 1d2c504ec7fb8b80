"""Insertion trials: physical checks that a wrong simulation or a wrong pose correction would fail."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from asmgrasp.errors import InputError
from asmgrasp.parts import FAMILIES, generate_part, write_part
from asmgrasp.parts.files import load_part
from asmgrasp.parts.part import Part
from asmgrasp.sim.insert import InsertionSimulator, insertion_masks
from asmgrasp.sim.insert_results import InsertionResult
from asmgrasp.sim.sampling import sample_grasps
from asmgrasp.sim.trial import GraspSimulator
from asmgrasp.tasks.pegs import precision_mm
from asmgrasp.types import Displacement, Grasp


@cache
def _sim(family: str) -> InsertionSimulator:
    return InsertionSimulator(generate_part(FAMILIES[family], 11, 0))


def _far_lifted(family: str, count: int) -> list[tuple[int, Grasp, InsertionResult]]:
    """The first ``count`` random grasps that lift with little tilt, their centre at least 2 cm from
    the insertion frame (the paper's contact area), with the true displacement as the estimate."""
    sim = _sim(family)
    out = []
    for k, g in enumerate(sample_grasps(sim.part, 300, np.random.default_rng(0))):
        r = sim.insert(g, "true", k, "exact")
        if not r.lifted or r.grasp.tilt > math.radians(2.0):
            continue
        c, f = r.grasp.grasp_world, r.grasp.part_pose.apply(np.asarray(sim.part.insertion_frame.position))
        if math.hypot(c[0] - f[0], c[1] - f[1]) >= 0.02:
            out.append((k, g, r))
        if len(out) == count:
            break
    assert len(out) == count
    return out


@pytest.mark.parametrize("family", ["gear", "shape", "bracket"])
def test_true_estimate_inserts_and_zero_estimate_does_not(family: str) -> None:
    """With the true displacement a grasp far from the insertion frame inserts: Peg #6, Slot #4, a
    bracket error well under a millimetre. With a zero estimate the same grasps, which displaced the
    part by millimetres, do clearly worse."""
    sim = _sim(family)
    trials = _far_lifted(family, 6)
    zero = [sim.insert(g, "zero", k, "exact") for k, g, _ in trials]
    assert all(np.linalg.norm(r.displacement.as_array()[:2]) > 0.002 for _, _, r in trials)
    if family == "bracket":
        true_err = [r.error for _, _, r in trials]
        zero_err = [r.error for r in zero]
        # fingers 2-4 cm from the corner can still meet its 30 mm walls (the next test); most do not
        assert sum(e < 0.001 for e in true_err) >= 4 and np.median(true_err) < 0.001, true_err
        assert np.median(zero_err) > 0.003, zero_err
    else:
        top = 6 if family == "gear" else 4
        assert sum(r.best == top for _, _, r in trials) >= 5, [r.best for _, _, r in trials]
        assert np.mean([r.best for r in zero]) < top / 2


def test_a_grasp_in_the_no_go_area_spoils_the_bracket_insertion() -> None:
    """Fingers near the bracket's corner meet the corner's walls (paper Fig. 1): a larger error than
    a grasp far from the corner, both with the true displacement as the estimate."""
    sim = _sim("bracket")
    near = sim.insert(Grasp(-0.0331, -0.0396, -0.0085, -1.5189), "true", 0, "exact")
    assert near.lifted
    c, f = near.grasp.grasp_world, near.grasp.part_pose.apply(np.asarray(sim.part.insertion_frame.position))
    assert math.hypot(c[0] - f[0], c[1] - f[1]) < 0.02  # the grasp is in the no-go area
    assert near.attempts[0].gripper_hit
    far = _far_lifted("bracket", 2)
    assert near.error is not None and near.error > 0.005
    assert all(r.error is not None and r.error < near.error / 5 for _, _, r in far)


def test_best_peg_never_improves_with_a_larger_estimate_error() -> None:
    sim = _sim("gear")
    trials = [t for t in _far_lifted("gear", 6) if t[2].best == 6][:2]
    means = []
    for err in (0.0, 0.0002, 0.0006, 0.002):
        bests = []
        for k, g, r in trials:
            for angle in (0.0, math.pi / 2, math.pi, 3 * math.pi / 2):
                d = r.displacement.as_array()
                est = Displacement(d[0] + err * math.cos(angle), d[1] + err * math.sin(angle), d[2], d[3])
                res = sim.insert(g, est, k, "exact")
                assert res.best is not None
                bests.append(res.best)
        means.append(float(np.mean(bests)))
    assert all(a >= b for a, b in itertools.pairwise(means)), means
    assert means[0] == 6 and means[-1] < means[0]


def test_the_grasp_is_the_grasp_trial_and_pegs_do_not_repeat_it() -> None:
    sim = _sim("gear")
    k, g, r = _far_lifted("gear", 1)[0]
    plain = GraspSimulator(sim.part).run(g, k, "exact")
    assert plain.to_json() == r.grasp.to_json()  # bit for bit: the fixture stands far away
    assert len(r.attempts) == 6
    assert r.steps == r.grasp.steps + sum(a.steps for a in r.attempts)
    assert all(a.steps < r.grasp.steps for a in r.attempts)


def test_same_seed_same_insertion_bit_for_bit() -> None:
    sim = _sim("shape")
    g = sample_grasps(sim.part, 3, np.random.default_rng(5))[2]
    a = sim.insert(g, "true", 7, "default").to_json()
    b = InsertionSimulator(sim.part).insert(g, "true", 7, "default").to_json()
    assert a == b
    assert a["attempts"] == [] or all(
        set(x["place"]) == {"place_dx", "place_dy", "place_dz", "place_dyaw"} for x in a["attempts"]
    )


def test_masks_split_the_part_at_two_centimetres() -> None:
    for family in ("gear", "bracket", "shape"):
        sim = _sim(family)
        r = sim.run(Grasp(0.0, 0.0, 0.0, 0.0), 0, "exact")
        contact, nogo = insertion_masks(sim.part, r, sim.config.depth.pixel_size)
        seen = r.depth > 1e-4
        assert not np.any(contact & nogo)
        assert np.array_equal(contact | nogo, seen)
        assert nogo.sum() > 0 and (contact.sum() > 0 or family != "bracket")  # a small gear or shape is all no-go
        n, s = r.depth.shape[0], sim.config.depth.pixel_size
        centre = r.part_pose.apply(np.asarray(sim.part.geometric_center))[:2]
        frame = r.part_pose.apply(np.asarray(sim.part.insertion_frame.position))[:2]
        rows, cols = np.nonzero(nogo)
        x = centre[0] + (cols - (n - 1) / 2) * s
        y = centre[1] - (rows - (n - 1) / 2) * s
        assert np.hypot(x - frame[0], y - frame[1]).max() < 0.02
        # the no-go area is at most a 2 cm disc (in pixels)
        assert nogo.sum() <= math.pi * (0.02 / s + 1) ** 2


def test_precision_follows_the_paper() -> None:
    assert precision_mm(3.71) == pytest.approx(1.445, abs=1e-9)  # the paper's example (1.44 mm)
    assert precision_mm(6) == pytest.approx(0.3)
    assert precision_mm(1) == pytest.approx(3.3)
    assert precision_mm(0) == pytest.approx(6.3)
    with pytest.raises(InputError, match="best peg"):
        precision_mm(7)


def test_precision_of_a_users_bore_keeps_the_clearances() -> None:
    """Pegs of D - 3.3 ... D - 0.3 mm: a best peg scores the same clearance for any bore; no peg
    scores the bore itself, and a fractional mean interpolates between the bore's own pegs."""
    for hole in (0.0063, 0.012, 0.025):
        assert [precision_mm(k, hole) for k in range(1, 7)] == pytest.approx([3.3, 2.3, 1.8, 1.3, 0.8, 0.3])
        assert precision_mm(0, hole) == pytest.approx(hole * 1e3)
    assert precision_mm(0.5, 0.012) == pytest.approx((12.0 + 3.3) / 2)
    with pytest.raises(InputError, match="hole diameter"):
        precision_mm(3, 0.003)  # smaller than the widest clearance: no peg would exist


def test_bad_estimates_are_refused() -> None:
    sim = _sim("gear")
    g = Grasp(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(InputError, match="estimate"):
        sim.insert(g, "perfect", 0)
    with pytest.raises(InputError, match="estimate"):
        sim.insert(g, (0.0, 0.0, 0.0, 0.0), 0)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="displacement"):
        Displacement(0.0, float("nan"), 0.0, 0.0)


def _part_file(tmp_path: Path, family: str) -> tuple[Path, Part]:
    """The test part written and read back (its file rounds coordinates to 1 nm: a chaotic
    simulation then takes another path, so compare with the part as read)."""
    path = write_part(generate_part(FAMILIES[family], 11, 0), tmp_path)
    return path, load_part(path)


@pytest.mark.parametrize(("family", "key"), [("gear", "best_peg"), ("bracket", "error"), ("shape", "best_slot")])
def test_cli_insert_prints_the_task_error(tmp_path: Path, family: str, key: str) -> None:
    path, part = _part_file(tmp_path, family)
    k, g, _ = _far_lifted(family, 1)[0]
    r = InsertionSimulator(part).insert(g, "true", k, "exact")
    grasp = ",".join(repr(float(v)) for v in g.as_array())
    cmd = [sys.executable, "-m", "asmgrasp", "sim", "insert", "--part", str(path), f"--grasp={grasp}", "--seed", str(k)]
    out = subprocess.run([*cmd, "--estimate", "true", "--noise", "exact", "--json"], capture_output=True, text=True, check=True)
    data = json.loads(out.stdout)
    assert data["lifted"] is True and len(data["displacement"]) == 4
    assert data[key] == (r.best if key != "error" else r.error)
    bad = subprocess.run([*cmd, "--estimate", "1,2"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--estimate must be" in bad.stderr and "Traceback" not in bad.stderr


def test_show_draws_an_insertion(tmp_path: Path) -> None:
    path, _ = _part_file(tmp_path, "shape")
    k, g, _ = _far_lifted("shape", 1)[0]
    grasp = ",".join(repr(float(v)) for v in g.as_array())
    out = tmp_path / "insert.png"
    subprocess.run(
        [
            *(sys.executable, "-m", "asmgrasp", "sim", "show", "--part", str(path), f"--grasp={grasp}", "--seed", str(k)),
            *("--estimate", "true", "--out", str(out)),
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stat().st_size > 20_000


def test_an_estimate_can_come_from_the_grasp_result() -> None:
    """A model predicts the displacement from the grasp's result (depth image, grasp) between the
    grasp and the insertion: a function returning the true value gives the oracle's outcome."""
    sim = _sim("gear")
    k, g, r = _far_lifted("gear", 1)[0]
    seen = []

    def predict(grasp_result: object) -> Displacement:
        seen.append(grasp_result)
        return grasp_result.displacement  # type: ignore[attr-defined,no-any-return]

    m = sim.insert(g, predict, k, "exact")
    assert m.estimate_source == "model" and m.best == r.best and len(seen) == 1
    with pytest.raises(InputError, match="must return a Displacement"):
        sim.insert(g, lambda _: (0.0, 0.0, 0.0, 0.0), k, "exact")  # type: ignore[arg-type,return-value]


@pytest.mark.parametrize(
    "family, offset",
    [
        ("gear", (0.0, 0.05)),  # beside the peg, on the board
        ("gear", (0.04, -0.04)),
        ("shape", (0.0, 0.05)),  # beside the slot, on the block
        ("shape", (0.0, -0.035)),
    ],
)
def test_a_part_placed_beside_its_target_is_not_inserted(family: str, offset: tuple[float, float]) -> None:
    """A wrong estimate that puts the part centimetres beside its peg or slot: the hand lowers the
    gear beside the peg to the slide depth (nothing stops it there), and the shape comes to rest on
    the block or the table; neither counts as on a peg or in a slot, while the same grasp with the
    true displacement does. (Before the horizontal check the gear scored Peg #6.)"""
    sim = _sim(family)
    k, g, true = _far_lifted(family, 1)[0]
    assert true.best == (6 if family == "gear" else 4)
    d = true.displacement
    wrong = Displacement(d.dx + offset[0], d.dy + offset[1], d.dz, d.dtheta)
    r = sim.insert(g, wrong, k, "exact")
    assert r.inserted and r.best == 0, (r.best, [a.to_json() for a in r.attempts])
    a = r.attempts[0]
    assert not a.success
    if family == "gear":
        # the failure is the horizontal check: the gear did get the slide depth below the peg's top
        assert a.error <= 0, a.error


def test_a_bracket_on_the_corners_wall_is_not_seated() -> None:
    """An estimate 15 mm off along the bisector towards the walls makes the bracket land on the
    corner's walls: its error is that of a bracket resting on a wall and the attempt is not seated,
    while the true estimate seats it."""
    sim = _sim("bracket")
    k, g, true = _far_lifted("bracket", 1)[0]
    assert true.attempts[0].success and true.error is not None and true.error < 0.002
    d = true.displacement
    outcomes = []
    for dx, dy in ((0.02, 0.02), (-0.02, -0.02), (0.02, -0.02), (-0.02, 0.02)):
        r = sim.insert(g, Displacement(d.dx + dx, d.dy + dy, d.dz, d.dtheta), k, "exact")
        outcomes.append((r.attempts[0].success, r.error, r.attempts[0].tilt))
    # every bracket that did not come to rest flat on the table is reported unseated, and a bracket
    # reported seated lies flat near the table (its error is horizontal only)
    for seated, error, tilt in outcomes:
        assert error is not None
        if seated:
            assert tilt <= math.radians(3.0)
    assert any(not s for s, _, _ in outcomes), outcomes


def test_a_shape_in_the_neighbouring_pocket_is_not_in_its_slot() -> None:
    """An estimate off by exactly the pockets' spacing puts the shape, flat and seated, into the
    next pocket: that is not *its* slot, so the best slot is 0 (it was 3 before the footprint check)."""
    sim = _sim("shape")
    k, g, true = _far_lifted("shape", 1)[0]
    (_, first), (_, second) = sim.targets[0], sim.targets[1]
    step = np.asarray(second.position) - np.asarray(first.position)
    # the estimate is in world axes at the end of the hold; the hand turns before it places the part
    turn = float(true.snapshots["placed"]["hand"][3]) - float(true.grasp.snapshots["held"]["hand"][3])
    c, s = math.cos(-turn), math.sin(-turn)
    off = -np.array([c * step[0] - s * step[1], s * step[0] + c * step[1]])
    d = true.displacement
    r = sim.insert(g, Displacement(d.dx + off[0], d.dy + off[1], d.dz, d.dtheta), k, "exact")
    a = r.attempts[0]
    assert r.inserted and r.best == 0 and not a.success
    assert abs(a.error) <= sim.insert_config.seat_tolerance and a.tilt <= sim.insert_config.seat_tilt  # it did sit flat


def test_a_release_ends_once_the_part_is_still_and_judges_it_where_the_fixed_one_does() -> None:
    """Shapes and brackets are released and left to settle. With ``until_still`` (the default) the
    opening ends once the fingers let go and the settling once the part is still; against the fixed
    0.15 s + 0.2 s (and the 0.1 m/s retreat) the trials end the same way, in fewer steps, and a
    bracket comes to rest within 0.05 mm of where the fixed release leaves it: all but one of eight
    per family (the paired benchmark: the same outcome in 97-100% of trials, benchmarks/insert_settings.py;
    since the part slides on the fixture with the fixture's friction, one shape of these eight stays in
    its slot with ``until_still`` and is dragged out by the fixed release's slow retreat)."""
    from asmgrasp.sim.insert_config import InsertConfig

    for family in ("shape", "bracket"):
        part = _sim(family).part
        fixed = InsertionSimulator(part, insert_config=InsertConfig(until_still=False, retreat_speed=0.1))
        still = InsertionSimulator(part)
        same = 0
        for k, g, _ in _far_lifted(family, 8):
            a, b = fixed.insert(g, "true", k, "exact"), still.insert(g, "true", k, "exact")
            if family == "bracket":
                agree = abs(a.error - b.error) < 5e-5
            else:
                agree = a.best == b.best and [x.success for x in a.attempts] == [x.success for x in b.attempts]
            same += agree
            if agree:
                assert b.steps < a.steps, (family, k, a.steps, b.steps)
        assert same >= 7, (family, same)
    with pytest.raises(Exception, match="release_min"):
        InsertConfig(release_min=0.5)  # longer than the release itself


def test_the_open_hands_rise_is_not_simulated_and_the_part_ends_where_it_did() -> None:
    """After a release whose fingers touch neither the part nor the fixture, the hand is raised at
    once (``InsertConfig.lift_off``) and the part settles on for the time the rise took: shapes
    end in the same slots and brackets within 0.05 mm of where the simulated rise leaves them,
    all but one of six per family, most in fewer steps."""
    from asmgrasp.sim.insert_config import InsertConfig

    for family in ("shape", "bracket"):
        rising = InsertionSimulator(_sim(family).part, insert_config=InsertConfig(lift_off=False))
        same, fewer = 0, 0
        for k, g, _ in _far_lifted(family, 6):
            a, b = rising.insert(g, "true", k, "exact"), _sim(family).insert(g, "true", k, "exact")
            if family == "bracket":
                agree = a.error is not None and b.error is not None and abs(a.error - b.error) < 5e-5
            else:
                agree = a.best == b.best and [x.success for x in a.attempts] == [x.success for x in b.attempts]
            same += agree
            if agree:  # the same steps where the fingers still touched the fixture: the hand rose as before
                assert b.steps <= a.steps, (family, k, a.steps, b.steps)
                fewer += b.steps < a.steps
        assert same >= 5 and fewer >= 4, (family, same, fewer)
    with pytest.raises(Exception, match="lift_off"):
        InsertConfig(lift_off="yes")  # type: ignore[arg-type]
