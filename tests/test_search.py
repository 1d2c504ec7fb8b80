"""The compliant search where a part stops on the fixture above its target (issue 38): a spiral
under a light force finds the peg a misplaced gear stopped on, never seats a part sent to the wrong
place, is counted in the result, and its settings are checked in one line."""

from __future__ import annotations

import numpy as np
import pytest

from asmgrasp.cli import main
from asmgrasp.errors import InputError
from asmgrasp.models.io import load_models
from asmgrasp.parts import generate_part
from asmgrasp.parts.registry import FAMILIES
from asmgrasp.planner.cascade import Planner
from asmgrasp.sim.insert import InsertionSimulator
from asmgrasp.tasks import Search, task_of, with_search
from asmgrasp.types import Displacement


def test_a_search_is_read_from_its_text_and_a_bad_one_is_refused_naming_the_value() -> None:
    s = Search.parse("spiral:radius=0.004,force=2")
    assert (s.kind, s.radius, s.force, s.pitch) == ("spiral", 0.004, 2.0, Search().pitch) and s.on
    assert not Search.parse("none").on and Search.from_json(s.to_json()) == s
    assert Search.parse("spiral:wiggle=0.02").wiggle == 0.02 and Search().wiggle == 0.0
    assert Search.parse("spiral:twist=0.02").twist == 0.02 and Search().twist == 0.0
    assert Search.parse("spiral:turn=0").turn == 0.0 and Search().turn == 0.2
    assert Search.parse("spiral:touch=0").touch == 0.0 and Search().touch == 0.002
    for text, word in (
        ("spiral:force=-1", "force"),
        ("zigzag", "zigzag"),
        ("spiral:radius=x", "radius"),
        ("spiral:spin=1", "spin"),
        ("spiral:twist=-0.1", "twist"),
        ("spiral:turn=-0.2", "turn"),
        ("spiral:touch=-0.001", "touch"),
        ("spiral:touch=0.2", "touch"),
    ):
        with pytest.raises(InputError, match=word):
            Search.parse(text)
    with pytest.raises(InputError, match="pitch"):
        Search("spiral", radius=0.001, pitch=0.002)
    with pytest.raises(InputError, match="unknown key"):
        Search.from_json({"kind": "spiral", "speeed": 1})
    gear = task_of(generate_part(FAMILIES["gear"], 7, 0))
    searched = with_search(gear, "spiral")
    assert searched.search.on and not gear.search.on  # the registered task is never changed


def test_a_negative_search_force_is_refused_in_one_line(capsys: pytest.CaptureFixture[str], tmp_path) -> None:  # type: ignore[no-untyped-def]
    code = main(["plan", "--family", "gear", "--search", "spiral:force=-1", "--out", str(tmp_path / "p.png")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "force" in err[0] and "-1" in err[0]
    assert not (tmp_path / "p.png").exists()


def _misplaced(sim: InsertionSimulator, planner: Planner, seed: int) -> tuple[object, Displacement]:
    """The plan's grasp and an estimate 1.3 mm off the true displacement: the gear lands on the peg's top."""
    pose, depth = sim.table_view(seed)
    plan = planner.plan(depth, pose, "full", np.random.default_rng(seed))
    d = sim.insert(plan.best.grasp, "true", seed).displacement.as_array()
    return plan.best.grasp, Displacement(d[0] + 0.0012, d[1] - 0.0006, d[2], d[3])


def test_the_spiral_finds_the_peg_a_misplaced_gear_stops_on() -> None:
    part = generate_part(FAMILIES["gear"], 7, 0)
    plain, spiral = InsertionSimulator(part), InsertionSimulator(part, search=Search("spiral"))
    grasp, est = _misplaced(plain, Planner(load_models(), part), 1)
    without, found = plain.insert(grasp, est, 1), spiral.insert(grasp, est, 1)  # type: ignore[arg-type]
    assert without.best is not None and found.best is not None
    assert without.best <= 1 and found.best >= without.best + 2  # the pegs it stopped on, found by the spiral
    assert without.search_s == 0.0 and found.search_s > 0.0
    assert any(a.search_found for a in found.attempts)
    data = found.to_json()
    assert data["search_s"] == pytest.approx(sum(a["search_s"] for a in data["attempts"]))
    assert spiral.replica().search == spiral.search  # a verification's copies search as it does


def test_a_compliant_wrist_yields_in_yaw_while_lowering_and_is_stiff_again_after() -> None:
    """``twist``: the wrist holds its yaw with at most that torque all the way down (the descent
    and the spiral), and as compiled again once the part is down (the next grasp trial's model)."""
    part = generate_part(FAMILIES["gear"], 7, 0)
    sim = InsertionSimulator(part, search=Search("spiral", twist=0.01))
    motions, ids, model = sim.motions, sim.scene.ids, sim.scene.model
    compiled = (int(model.actuator_forcelimited[ids.act_yaw]), model.actuator_forcerange[ids.act_yaw].tolist())
    seen: list[tuple[int, list[float], float]] = []
    lower = motions._lower

    def watched(stop_z: float, search_above: float | None, entrance: float | None = None) -> None:
        lower(stop_z, search_above, entrance)
        seen.append(
            (
                int(model.actuator_forcelimited[ids.act_yaw]),
                model.actuator_forcerange[ids.act_yaw].tolist(),
                float(abs(sim.scene.data.actuator_force[ids.act_yaw])),
            )
        )

    motions._lower = watched  # type: ignore[method-assign]
    grasp, est = _misplaced(InsertionSimulator(part), Planner(load_models(), part), 1)
    sim.insert(grasp, est, 1)  # type: ignore[arg-type]
    assert seen and all(limited == 1 and rng == [-0.01, 0.01] and force <= 0.01 + 1e-12 for limited, rng, force in seen)
    assert (int(model.actuator_forcelimited[ids.act_yaw]), model.actuator_forcerange[ids.act_yaw].tolist()) == compiled
    assert compiled[0] == 0 or compiled[1] != [-0.01, 0.01]


def test_a_task_carries_its_search_and_adapt_collects_with_the_view(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:  # type: ignore[no-untyped-def]
    """``tasks import --search`` writes the search into the task's success test (loaded back, used
    by every verb unless ``--search`` overrides it); a bad one is refused before anything is
    written; ``adapt --observe`` collects with the in-hand view and records its verdicts."""
    import json

    from tests.task_meshes import ASSEMBLIES

    from asmgrasp.pipeline.adapt import AdaptConfig, adapt
    from asmgrasp.tasks.assembly import load_task

    a = ASSEMBLIES["peg_0.5"](tmp_path)
    assert main(["parts", "import", str(a.part), "--family", "shape", "--units", "mm", "--out", str(tmp_path / "p")]) == 0
    part = str(next((tmp_path / "p").glob("*.json")))
    base = ["tasks", "import", str(a.fixture), "--units", "mm", "--part", part]
    assert main([*base, "--out", str(tmp_path / "bad"), "--search", "spiral:force=-1"]) == 2
    assert "force" in capsys.readouterr().err and not (tmp_path / "bad").exists()
    assert main([*base, "--out", str(tmp_path / "t"), "--search", "spiral:force=2"]) == 0
    written = json.loads((tmp_path / "t" / "task.json").read_text())["success"]["search"]
    assert written["kind"] == "spiral" and written["force"] == 2.0
    task = load_task(tmp_path / "t")
    assert task.search.on and task.search.force == 2.0
    assert not with_search(task, "none").search.on and task.search.on  # an override is a copy
    record = adapt(tmp_path / "t", AdaptConfig(trials=10, epochs=2, observe=True), progress=False)
    assert record["config"]["observe"] is True and sum(record["views"].values()) == record["trials"] == 10
    assert "ok" in record["views"]
