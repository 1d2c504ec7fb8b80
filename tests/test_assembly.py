"""Users' own assemblies: a fixture mesh and a part made into a task, its mating frame found, its
success judged in simulation (seated, and not when the part goes down in the wrong place), its
task directory checked when damaged, and the verbs that take ``--task``."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh
from tests.task_meshes import ASSEMBLIES, VARIANT_ASSEMBLIES, Assembly

from asmgrasp.cad.fixture import FixtureSettings, import_task, write_task
from asmgrasp.cad.mesh import load_mesh_part
from asmgrasp.cli import main
from asmgrasp.errors import InputError
from asmgrasp.models.io import load_models
from asmgrasp.parts import generate_part
from asmgrasp.parts.files import write_part
from asmgrasp.parts.registry import FAMILIES
from asmgrasp.planner.cascade import Planner
from asmgrasp.planner.run import Planning
from asmgrasp.planner.spec import PlanOptions
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.tasks.assembly import load_task, seat_target, task_part

#: The issue's tolerance on the automatic mating frame.
FRAME_MM, FRAME_DEG = 0.2, 1.0


@pytest.fixture(autouse=True)
def _own_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ASMGRASP_CACHE", str(tmp_path / "cache"))


def _imported(a: Assembly, out: Path, **settings: object) -> tuple[object, dict, object, Path]:
    """The part and its task as ``parts import`` and ``tasks import`` make them (sliced: CoACD's minutes
    are another test's), the task directory written."""
    part, _ = load_mesh_part(a.part, a.family, units="mm", name=a.name.replace(".", "_"), decompose="slice")
    settings = {"units": "mm", "decompose": "slice", **settings}
    task, spec, _ = import_task(a.fixture, part, FixtureSettings(**settings))  # type: ignore[arg-type]
    write_part(part, out)
    task_dir = out / "task"
    write_task(task, spec, part, task_dir)
    return part, spec, task, task_dir


def _truth(a: Assembly, part: object) -> tuple[np.ndarray, float]:
    x, y, z, yaw = a.seated
    f = part.insertion_frame  # type: ignore[attr-defined]
    p = np.asarray(f.position) * 1e3
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([x + c * p[0] - s * p[1], y + s * p[0] + c * p[1], z + p[2]]), yaw + f.yaw


_IMPORTED: dict[str, tuple[Assembly, object, dict, object, Path]] = {}


def _assembly(name: str, tmp_path_factory: pytest.TempPathFactory) -> tuple[Assembly, object, dict, object, Path]:
    """Each assembly imported once for the tests of this module."""
    if name not in _IMPORTED:
        out = tmp_path_factory.mktemp(name.replace(".", "_"))
        a = {**ASSEMBLIES, **VARIANT_ASSEMBLIES}[name](out)
        _IMPORTED[name] = (a, *_imported(a, out))
    return _IMPORTED[name]


@pytest.mark.parametrize("name", sorted({**ASSEMBLIES, **VARIANT_ASSEMBLIES}))
def test_the_automatic_mating_frame_is_the_true_seat(tmp_path_factory: pytest.TempPathFactory, name: str) -> None:
    a, part, spec, _, task_dir = _assembly(name, tmp_path_factory)
    truth, yaw = _truth(a, part)
    got = spec["seat"]["frame_in_file"]
    assert np.linalg.norm(np.asarray(got[:3]) - truth) <= FRAME_MM
    if not a.symmetric:  # a round fit leaves the yaw free; a key or a pin pair turned half round is the same fit
        period = math.pi if name in ("dowel_pins", "key_slot") else 2 * math.pi
        assert abs(math.degrees(math.remainder(got[3] - yaw, period))) <= FRAME_DEG
    assert spec["seat"]["clearance"] * 1e3 == pytest.approx(a.clearance, abs=0.01)  # the designed gap, per side
    assert spec["seat"]["capture"] >= spec["seat"]["clearance"]
    assert (task_dir / "frames.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    loaded = load_task(task_dir)  # what was written reads back as the same task
    assert loaded.name == spec["name"] and loaded.family == a.family and loaded.thresholds == tuple(spec["thresholds"])
    own = task_part(task_dir)
    assert own.params["sha256"] == part.params["sha256"]  # type: ignore[attr-defined]
    assert loaded.made_for(own) and loaded.fixture(own) is loaded._fixture  # its part as written: the seat as imported, no refit


def _plan_and_insert(part: object, task: object, estimate: str = "true", search: object = None, grasp: object = None) -> object:
    """The cascade's best grasp on the part where seed 5 places it, of those whose fingers clear the
    fixture with the part seated (the pool the task's planner ranks where the hand pushes the part
    home), inserted with ``estimate`` (``search``: the search where the part stops above the seat;
    default the task's own; ``grasp``: this grasp instead of planning one)."""
    sim = InsertionSimulator(part, task=task, search=search)  # type: ignore[arg-type]
    if grasp is None:
        seen = sim.table_view(5)
        run = Planning(Planner(load_models(), part), PlanOptions(), seed=5, seen=seen, task=task, simulator=sim)  # type: ignore[arg-type]
        grasp = run.plan("full", observed=True).best.grasp
    return sim.insert(grasp, estimate, 5)  # type: ignore[arg-type]


def _moved(task: object, dx: float) -> object:
    """The task with its mating frame moved ``dx`` m along x: the part sent down beside its seat."""
    fixture = task._fixture  # type: ignore[attr-defined]
    t = fixture.targets[0]
    p = np.asarray(t.pose.position) + np.array([dx, 0.0, 0.0])
    seat = {"frame": [*p.tolist(), t.pose.yaw], "depth": t.info["depth"], "clearance": t.info["clearance"]}
    moved = type(task).__new__(type(task))
    moved.__dict__.update(task.__dict__)  # type: ignore[attr-defined]
    moved._fixture = replace(fixture, targets=(seat_target(seat),))
    return moved


@pytest.mark.parametrize("name", sorted(ASSEMBLIES))
def test_a_part_seats_where_it_belongs_and_not_beside_it(tmp_path_factory: pytest.TempPathFactory, name: str) -> None:
    """With its true displacement corrected, the planned grasp seats the part; the same insertion
    aimed 4 mm beside the seat (beyond every assembly's capture) leaves it on the fixture, not seated
    (the lateral error is measured from where it was aimed, so it is small there too)."""
    _, part, spec, task, _ = _assembly(name, tmp_path_factory)
    right = _plan_and_insert(part, task)
    assert right.lifted and right.inserted  # type: ignore[attr-defined]
    data = right.to_json()  # type: ignore[attr-defined]
    assert data["seated"] is True and data["lateral_error_mm"] < spec["seat"]["capture"] * 1e3
    grasp = _planned_with_truth(part, task)[0]  # the same insertion: the grasp planned for the seat
    wrong = _plan_and_insert(part, _moved(task, 0.004), grasp=grasp).to_json()  # type: ignore[attr-defined]
    assert wrong["inserted"] and wrong["seated"] is False
    # a spiral search (issue 38) looks around where it was aimed: it never turns the miss into a seat
    from asmgrasp.tasks import Search

    searched = _plan_and_insert(part, _moved(task, 0.004), search=Search("spiral", radius=0.005), grasp=grasp).to_json()  # type: ignore[attr-defined]
    assert searched["inserted"] and searched["seated"] is False


def test_in_the_jig_the_search_ends_where_the_fingers_land_on_its_walls(tmp_path_factory: pytest.TempPathFactory) -> None:
    """The pads (20 mm) cannot follow the bracket (4 mm) into its jig: they land on the walls' tops
    with the bracket only half a millimetre into the pocket. Aimed 0.8 mm across a side wall (the
    gap is 0.5 mm) the bracket lands on the wall's top; the spiral's fall to where the fingers land,
    less than its 0.5 mm drop, is the pocket found, well within its budget, and the bracket seats.
    Where the fingers stand on the walls the hand is where :func:`finger_floor` says it lands."""
    from asmgrasp.sim.engine import GEOM_FIXTURE, GEOM_GRIPPER
    from asmgrasp.sim.finger_floor import finger_floor, top_under
    from asmgrasp.tasks import Search
    from asmgrasp.types import Displacement

    _, part, spec, task, _ = _assembly("bracket_jig", tmp_path_factory)
    fixture = task.fixture(part)  # type: ignore[attr-defined]
    shift = (
        np.asarray(fixture.targets[0].pose.position[:2]) - np.asarray(spec["seat"]["frame_in_file"][:2]) * 1e-3
    )  # file -> fixture frame
    c, s = math.cos(math.radians(10.0)), math.sin(math.radians(10.0))  # the pocket centred at (4, -3) mm, turned 10 degrees
    wall, pocket = (
        np.array([4.0 - 18.0 * s, -3.0 + 18.0 * c]) * 1e-3,
        np.array([4.0, -3.0]) * 1e-3,
    )  # a side wall's middle, the pocket's
    points = np.array([wall, pocket, [0.1, 0.1]]) + shift  # ... and a point off the base
    assert top_under(fixture.pieces, points) == pytest.approx([0.015, 0.005, -math.inf], abs=1e-4)
    sim, plain = InsertionSimulator(part, task=task, search=Search("spiral")), InsertionSimulator(part, task=task)  # type: ignore[arg-type]
    seen = sim.table_view(5)
    run = Planning(Planner(load_models(), part), PlanOptions(), seed=5, seen=seen, task=task, simulator=plain)  # type: ignore[arg-type]
    grasp = run.plan("full", observed=True).best.grasp
    d = plain.insert(grasp, "true", 5, "exact").displacement.as_array()
    across = 0.0008 * np.array([-s, c])
    landed: list[tuple[bool, float, float]] = []
    lower = sim.motions.lower

    def watched(stop_z: float, search_above: float | None = None, entrance: float | None = None) -> None:
        lower(stop_z, search_above, entrance)
        scene = sim.motions.scene
        landed.append((scene.touching(GEOM_GRIPPER, GEOM_FIXTURE), float(scene.hand_pose()[2]), finger_floor(scene)))

    sim.motions.lower = watched  # type: ignore[method-assign]
    r = sim.insert(grasp, Displacement(d[0] + across[0], d[1] + across[1], d[2], d[3]), 5, "exact")
    assert r.to_json()["seated"] and any(a.search_found for a in r.attempts)
    assert 0.0 < r.search_s < Search().time / 2  # the old rule (a 0.5 mm fall) spiralled its whole budget here
    assert landed and all(abs(z - floor) < 1e-4 for _, z, floor in landed)  # down to where the fingers meet the walls


def test_a_fixture_without_a_feature_and_a_part_that_cannot_fit_are_refused_with_numbers(tmp_path: Path) -> None:
    a = ASSEMBLIES["peg_0.5"](tmp_path)
    part, _ = load_mesh_part(a.part, a.family, units="mm")
    plain = trimesh.creation.box([40.0, 40.0, 20.0])
    plain.apply_translation([0, 0, 10])
    plain.export(tmp_path / "plain.stl")
    with pytest.raises(InputError, match=r"found no mating feature in .*plain\.stl.*give --frame"):
        import_task(tmp_path / "plain.stl", part, FixtureSettings(units="mm"))
    block = trimesh.creation.box([40.0, 40.0, 20.0])
    block.apply_translation([0, 0, 10])
    hole = trimesh.creation.cylinder(radius=4.75, height=30.0, sections=96)  # 9.5 mm for a 10 mm peg
    hole.apply_translation([0, 0, 20])
    block.difference(hole).export(tmp_path / "narrow.stl")
    with pytest.raises(InputError, match=r"cannot fit .* overlaps the fixture by 0\.2[45] mm .*clearance -0\.2[45] mm"):
        import_task(tmp_path / "narrow.stl", part, FixtureSettings(units="mm"))


def test_a_given_frame_seats_the_part_there_and_a_wrong_one_is_refused(tmp_path: Path) -> None:
    a = ASSEMBLIES["key_slot"](tmp_path)
    part, _ = load_mesh_part(a.part, a.family, units="mm")
    truth, yaw = _truth(a, part)
    _, spec, _ = import_task(a.fixture, part, FixtureSettings(frame=(*truth.tolist(), yaw), units="mm"))
    assert spec["seat"]["how"] == "given"
    assert np.allclose(spec["seat"]["frame_in_file"][:3], truth, atol=1e-6)
    assert spec["seat"]["clearance"] * 1e3 == pytest.approx(0.2, abs=0.01)
    with pytest.raises(InputError, match="overlaps the fixture there by"):
        import_task(a.fixture, part, FixtureSettings(frame=(truth[0] + 2.0, truth[1], truth[2], yaw), units="mm"))


def _task_dir(tmp_path: Path) -> Path:
    a = ASSEMBLIES["peg_0.5"](tmp_path)
    assert main(["parts", "import", str(a.part), "--family", "shape", "--units", "mm", "--out", str(tmp_path / "parts")]) == 0
    part_file = str(next((tmp_path / "parts").glob("*.json")))
    assert main(["tasks", "import", str(a.fixture), "--units", "mm", "--part", part_file, "--out", str(tmp_path / "t")]) == 0
    return tmp_path / "t"


DAMAGES = {
    "task.json deleted": lambda d: (d / "task.json").unlink(),
    "task.json garbled": lambda d: (d / "task.json").write_bytes(b"{\x00 not json"),
    "task.json a list": lambda d: (d / "task.json").write_text("[1, 2]"),
    "seat frame NaN": lambda d: (d / "task.json").write_text(
        json.dumps({**json.loads((d / "task.json").read_text()), "seat": {"frame": [float("nan")] * 4, "depth": 0.01}})
    ),
    "other format": lambda d: (d / "task.json").write_text(
        json.dumps({**json.loads((d / "task.json").read_text()), "format": 9})
    ),
    "fixture.json garbled": lambda d: (d / "fixture.json").write_text('{"pieces": [[1, 2]], "name": "f", "kind": "a"}'),
    "fixture.stl truncated": lambda d: (d / "fixture.stl").write_bytes((d / "fixture.stl").read_bytes()[:200]),
    "part file deleted": lambda d: next(d.glob("peg*.json")).unlink(),
    # issue 39: a task directory is verified as a dataset is (every file's digest, task.json's own)
    "seat moved 0.5 m": lambda d: _edit(
        d, lambda t: t["seat"].update(frame=[t["seat"]["frame"][0] + 0.5, *t["seat"]["frame"][1:]])
    ),
    "negative clearance": lambda d: _edit(d, lambda t: t["seat"].update(clearance=-0.0001), digest=True),
    "thresholds negative": lambda d: _edit(d, lambda t: t.update(thresholds=[-1, -2, -3, -4]), digest=True),
    "feature a banana": lambda d: _edit(d, lambda t: t["feature"].update(kind="banana"), digest=True),
    "seat below the table": lambda d: _edit(
        d, lambda t: t["seat"].update(frame=[*t["seat"]["frame"][:2], -0.05, 0.0]), digest=True
    ),
    "seat far away": lambda d: _edit(d, lambda t: t["seat"].update(frame=[0.5, 0.0, 0.01, 0.0]), digest=True),
    "wrong part digest": lambda d: _edit(d, lambda t: t["part"].update(sha256="0" * 64)),
    "fixture.stl swapped": lambda d: (d / "fixture.stl").write_bytes(next(d.glob("peg*.stl")).read_bytes()),
    "part stl swapped": lambda d: next(d.glob("peg*.stl")).write_bytes((d / "fixture.stl").read_bytes()),
    "a listed file escapes": lambda d: _edit(d, lambda t: t["files"].update({"../x.json": "0" * 64}), digest=True),
}


def _edit(d: Path, change: object, digest: bool = False) -> None:
    """``task.json`` changed by ``change`` (a function of its dict); ``digest``: its digest made
    anew, as a script writing a bad task on purpose would (the content checks must refuse it)."""
    from asmgrasp.tasks.directory import task_digest

    spec = json.loads((d / "task.json").read_text())
    change(spec)  # type: ignore[operator]
    if digest:
        spec["digest"] = task_digest(spec)
    (d / "task.json").write_text(json.dumps(spec))


def test_the_verbs_take_a_task_and_a_damaged_task_directory_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = _task_dir(tmp_path)
    capsys.readouterr()
    assert main(["sim", "insert", "--task", str(d), "--grasp", "0,0,0.005,0", "--seed", "1", "--estimate", "true", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["task"] == "peg_0_5_fixture" and isinstance(result["seated"], bool) and result["lateral_error_mm"] >= 0
    assert main(["plan", "--task", str(d), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["task"] == "peg_0_5_fixture"
    # a part of another family is refused against the task, naming both
    (tmp_path / "gears").mkdir()
    gear = write_part(generate_part(FAMILIES["gear"], 0, 0), tmp_path / "gears")
    code = main(
        ["sim", "insert", "--task", str(d), "--part", str(gear), "--grasp", "0,0,0,0", "--seed", "1", "--estimate", "zero"]
    )
    assert code == 2 and "assembles shapes" in capsys.readouterr().err
    for damage, apply in DAMAGES.items():
        broken = tmp_path / damage.replace(" ", "_")
        broken.mkdir()
        for f in d.iterdir():
            (broken / f.name).write_bytes(f.read_bytes())
        apply(broken)
        for verb in (
            ["plan", "--task", str(broken)],
            ["sim", "insert", "--task", str(broken), "--grasp", "0,0,0.005,0", "--seed", "1", "--estimate", "true"],
            ["evaluate", "--task", str(broken), "--trials", "1", "--no-progress", "--out", str(tmp_path / "ev")],
            ["adapt", "--task", str(broken), "--trials", "10", "--quiet"],
        ):
            capsys.readouterr()
            code = main(verb)
            err = capsys.readouterr().err
            assert code == 2, (damage, verb)
            assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, (damage, verb, err)
            assert not (tmp_path / "ev").exists()
    assert main(["plan", "--task", str(tmp_path / "nothing_here")]) == 2


def test_a_task_directory_is_not_written_over_a_users_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = ASSEMBLIES["key_slot"](tmp_path)
    assert main(["parts", "import", str(a.part), "--family", "shape", "--units", "mm", "--out", str(tmp_path / "parts")]) == 0
    # the parts directory is not a task directory: refused before any work, nothing written into it
    before = sorted(p.name for p in (tmp_path / "parts").iterdir())
    code = main(["tasks", "import", str(a.fixture), "--units", "mm", "--part", str(next((tmp_path / "parts").glob("*.json"))),
                 "--out", str(tmp_path / "parts")])  # fmt: skip
    assert code == 2 and "task" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "parts").iterdir()) == before


def test_the_task_evaluation_pairs_its_variants(tmp_path: Path) -> None:
    """Two trials: every variant runs on the same trials; the true displacement seats the part."""
    from asmgrasp.pipeline.task_eval import TaskEvalConfig, evaluate_task

    d = _task_dir(tmp_path)
    cfg = TaskEvalConfig(trials=2, verify=2, verify_draws=2, observe=True)
    m = evaluate_task(d, None, None, cfg, tmp_path, workers=1, progress=False)
    v = m["variants"]
    assert set(v) == {"random", "random_gdn", "random_true", "full", "verified", "full_observed", "observed"}
    assert sum(m["observed_views"]["observed"].values()) == 2 and m["search"]["kind"] == "none"
    assert all(r["trials"] == 2 for r in v.values())
    assert v["random_true"]["lateral_mm_mean"] < v["random"]["lateral_mm_mean"]
    rows = [json.loads(x) for x in (tmp_path / "trials.jsonl").read_text().splitlines()]
    # the plan sequence exists once: the task evaluation's full and verified plans are plan's for the trial's seed
    from asmgrasp import api
    from asmgrasp.pipeline.task_eval import trial_seed
    from asmgrasp.tasks.assembly import load_task, task_part

    cfg, task = TaskEvalConfig(trials=2, verify=2, verify_draws=2), load_task(d)
    for variant, options in (("full", {}), ("verified", {"verify": 2, "verify_draws": 2, "verify_workers": 1})):
        row = next(r for r in rows if r["variant"] == variant and r["trial"] == 1)
        planned = api.plan(task_part(str(d)), seed=trial_seed(cfg, 0, 1), task=task, **options)  # type: ignore[arg-type]
        assert row["grasp"] == planned.plan.best.grasp.as_array().tolist(), variant
    assert len(rows) == 14 and {r["seed"] for r in rows if r["trial"] == 0} == {rows[0]["seed"]}
    # observed executes verified's grasp, full_observed full's, each planned as plan --observe plans them (from the
    # grasps whose fingers clear the fixture: planner/reach.py) and corrected by the in-hand view
    for variant, options in (("full_observed", {}), ("observed", {"verify": 2, "verify_draws": 2, "verify_workers": 1})):
        row = next(r for r in rows if r["variant"] == variant and r["trial"] == 1)
        planned = api.plan(task_part(str(d)), seed=trial_seed(cfg, 0, 1), task=task, observe=True, **options)  # type: ignore[arg-type]
        assert row["grasp"] == planned.plan.best.grasp.as_array().tolist(), variant
        assert row["observed"] and row["view_s"] > 0


def test_another_part_is_fitted_to_the_tasks_fixture(tmp_path: Path) -> None:
    """evaluate --parts-dir: a variant of the part (a peg 0.2 mm thinner) gets its own seat and clearance."""
    a = ASSEMBLIES["peg_0.5"](tmp_path)
    _, spec, _, task_dir = _imported(a, tmp_path)
    thin = trimesh.creation.cylinder(radius=4.9, height=30.0, sections=128)
    thin.apply_translation([0, 0, 15])
    thin.export(tmp_path / "thin.stl")
    other, _ = load_mesh_part(tmp_path / "thin.stl", "shape", units="mm")
    task = load_task(task_dir)
    seat = task.fixture(other).targets[0]
    assert seat.info["clearance"] * 1e3 == pytest.approx(0.35, abs=0.01)
    assert np.allclose(np.asarray(seat.pose.position)[:2], np.asarray(spec["seat"]["frame"][:2]), atol=2e-5)


def test_a_corner_of_two_walls_is_refused_a_jig_is_not(tmp_path: Path) -> None:
    """Two walls meeting in a corner hold a part on two adjacent sides only: a part is pushed into a
    corner (the built-in corner task), not lowered in, so there is no seat to find."""
    import shapely

    a = ASSEMBLIES["bracket_jig"](tmp_path)
    part, _ = load_mesh_part(a.part, "bracket", units="mm", decompose="slice")
    walls = trimesh.creation.extrude_polygon(shapely.box(-25, -25, 25, -20).union(shapely.box(-25, -25, -20, 25)), 15.0)
    base = trimesh.creation.box([70.0, 70.0, 5.0])
    base.apply_translation([0, 0, 2.5])
    base.union(walls).export(tmp_path / "corner.stl")
    with pytest.raises(InputError, match=r"holds the part on 2 side\(s\), none opposite another: a corner"):
        import_task(tmp_path / "corner.stl", part, FixtureSettings(units="mm", decompose="slice"))


def test_a_task_is_replaced_only_with_force_and_whole(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """tasks import over a task of another part, of other settings or with an adapted/ a rerun would
    lose: refused without --force, the old task untouched; the very same import again is written;
    with --force, the directory holds the new task and none of the old part's files (nor its adapted/)."""
    key, peg = ASSEMBLIES["key_slot"](tmp_path), ASSEMBLIES["peg_0.5"](tmp_path)
    parts = {}
    for name, a in (("key", key), ("peg", peg)):
        assert main(["parts", "import", str(a.part), "--family", "shape", "--units", "mm", "--out", str(tmp_path / name)]) == 0
        parts[name] = str(next((tmp_path / name).glob("*.json")))
    out = tmp_path / "task"
    base = ["tasks", "import", "--units", "mm", "--decompose", "slice", "--out", str(out)]
    assert main([*base, str(key.fixture), "--part", parts["key"]]) == 0
    (out / "adapted").mkdir()
    before = sorted(p.name for p in out.iterdir())
    capsys.readouterr()
    assert main([*base, str(peg.fixture), "--part", parts["peg"]]) == 2
    assert "--force" in capsys.readouterr().err and sorted(p.name for p in out.iterdir()) == before
    assert main([*base, str(key.fixture), "--part", parts["key"]]) == 2  # again, but it would lose adapted/
    assert "adapted" in capsys.readouterr().err and sorted(p.name for p in out.iterdir()) == before
    (out / "adapted").rmdir()
    assert main([*base, str(key.fixture), "--part", parts["key"]]) == 0  # the same import again: written again
    assert main([*base, str(key.fixture), "--part", parts["key"], "--depth", "4"]) == 2  # the same inputs, another seat
    assert "other settings" in capsys.readouterr().err
    (out / "adapted").mkdir()
    assert main([*base, str(peg.fixture), "--part", parts["peg"], "--force"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert not any(n.startswith("key") for n in names) and "adapted" not in names, names
    assert load_task(out).made_for(task_part(out))  # every file's digest checked on load
    assert not list(tmp_path.glob(".task.*"))  # no half-written directory left beside it


def _planned_with_truth(part: object, task: object) -> tuple[object, np.ndarray]:
    """The grasp :func:`_plan_and_insert` plans (seed 5) and its true displacement there (dx, dy, dz, dtheta)."""
    sim = InsertionSimulator(part, task=task)  # type: ignore[arg-type]
    run = Planning(Planner(load_models(), part), PlanOptions(), seed=5, seen=sim.table_view(5), task=task, simulator=sim)  # type: ignore[arg-type]
    grasp = run.plan("full", observed=True).best.grasp
    return grasp, sim.insert(grasp, "true", 5).displacement.as_array()


def test_a_wrist_compliant_about_the_plate_turns_it_onto_both_pins(tmp_path_factory: pytest.TempPathFactory) -> None:
    """The search's ``turn`` (sim/wrist.py): a plate carried 0.8 deg off in yaw (beyond the pins' fit,
    0.1 mm a side 20 mm out: 0.3 deg) is turned onto both pins by their chamfers and seats without a
    search; with the wrist stiff in yaw it stops on them and spirals its whole budget."""
    from asmgrasp.tasks import Search
    from asmgrasp.types import Displacement

    _, part, _, task, _ = _assembly("dowel_pins", tmp_path_factory)
    grasp, d = _planned_with_truth(part, task)
    turned = Displacement(d[0], d[1], d[2], d[3] + math.radians(0.8))
    results = {}
    for turn in (0.0, Search().turn):
        searching = InsertionSimulator(part, task=task, search=Search("spiral", turn=turn))  # type: ignore[arg-type]
        results[turn] = searching.insert(grasp, turned, 5).to_json()
    stiff, compliant = results[0.0], results[Search().turn]
    assert compliant["seated"] is True and compliant["search_s"] == 0.0
    assert stiff["search_s"] >= Search().time


def test_a_chamfer_guides_a_peg_aimed_beside_its_hole(tmp_path_factory: pytest.TempPathFactory) -> None:
    """The part slides on the fixture with the fixture's friction (sim/scene.py, FIXTURE_FRICTION): the
    0.1 mm peg aimed 0.3 mm beside its hole is guided in by the entrance's 1 mm chamfer (with the
    pads' rubber, 0.6-1.0, against the block it stalled on the chamfer at 0.2 mm), and one aimed
    1 mm beside it, past what the chamfer's slope and the stiff arm allow, is not seated (the limit
    lies between 0.6 and 0.8 mm, and moves within that with the grasp's chaos: 0.6 mm stalled
    before the fingers' free travel was skipped and seats since). With a search the descent is
    compliant sideways from the first touch (the search's ``compliance``): that one, and one 1.2 mm
    beside the hole, are centred by the chamfer with no spiral at all."""
    from asmgrasp.tasks import Search
    from asmgrasp.types import Displacement

    _, part, _, task, _ = _assembly("peg_0.1", tmp_path_factory)
    grasp, d = _planned_with_truth(part, task)
    sim = InsertionSimulator(part, task=task)  # type: ignore[arg-type]
    for off, seated in ((0.0003, True), (0.001, False)):
        r = sim.insert(grasp, Displacement(d[0] + off, d[1], d[2], d[3]), 5).to_json()
        assert r["seated"] is seated, (off, r["lateral_error_mm"])
    searching = InsertionSimulator(part, task=task, search=Search("spiral"))  # type: ignore[arg-type]
    for off in (0.001, 0.0012):
        r = searching.insert(grasp, Displacement(d[0] + off, d[1], d[2], d[3]), 5).to_json()
        assert r["seated"] is True and r["search_s"] == 0.0, (off, r["lateral_error_mm"], r["search_s"])
