"""The family as one record: a toy family registered with its own task (in this file) runs through
generation, a grasp and an insertion trial, and a tiny evaluation; a second task of a family is the
task of a part that names it; and no module of parts/, tasks/, cell/ or data/ imports another's
private name."""

from __future__ import annotations

import ast
import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from asmgrasp.errors import InputError
from asmgrasp.parts import FAMILIES, family_names_text, generate_part, load_part, register_family, unregister_family, write_part
from asmgrasp.parts.fixtures import Target
from asmgrasp.parts.registry import context_slot, family_codes, family_names
from asmgrasp.tasks import TASKS, Motions, families, register_task, task_for, task_of, tasks_for, unregister
from asmgrasp.tasks.pegs import Pegs
from asmgrasp.tasks.slots import Slots
from asmgrasp.types import Displacement, Pose

ROOT = Path(__file__).resolve().parents[1] / "src" / "asmgrasp"


class Blocks(Slots):
    """The toy family's task: its blocks into the slots, as the shapes go (the same thresholds and
    measure: the shapes' IQN estimates what it measures)."""

    name = "blocks"
    family = "block"
    target_word = "slot"


#: The toy family: the shape generator and config under their own name, seed stream and code. It
#: has no networks of its own and reads the shapes' (their context slot and IQN): honest, since
#: its parts are shapes to the networks and its task the slots' with their thresholds.
BLOCK = dataclasses.replace(
    FAMILIES["shape"], name="block", stream=77, code=77, task="blocks", help="toy blocks, into slots", context=None, reads="shape"
)


@pytest.fixture
def block() -> Iterator[None]:
    register_family(BLOCK)
    try:
        register_task(Blocks)
        try:
            yield
        finally:
            unregister("blocks")
    finally:
        unregister_family("block")


def test_a_toy_family_is_one_record_and_its_task_one_registered_class(block: None, tmp_path: Path) -> None:
    from asmgrasp.models.features import CONTEXT_FAMILIES
    from asmgrasp.models.io import FAMILIES as IQN_FAMILIES
    from asmgrasp.models.io import load_models
    from asmgrasp.pipeline.evaluate import EvalConfig, evaluate
    from asmgrasp.sim.insert import InsertionSimulator
    from asmgrasp.sim.sampling import sample_grasps
    from asmgrasp.sim.trial import GraspSimulator

    # every list of families reads the record
    assert family_names()[-1] == "block" and family_names_text().endswith("shape or block")
    assert families()[-1] == "block" and "block" in IQN_FAMILIES and family_codes()["block"] == 77
    assert task_for("block") is TASKS["blocks"] and tasks_for("block") == (TASKS["blocks"],)
    assert len(CONTEXT_FAMILIES) == 3 and tuple(CONTEXT_FAMILIES) == ("bracket", "gear", "shape")
    assert CONTEXT_FAMILIES.index("block") == context_slot("block") == CONTEXT_FAMILIES.index("shape") == 2
    models = load_models()
    assert models.iqn["block"] is models.iqn["shape"]
    # generate: its own seed stream, the shape generator's kind of part; its files load back
    part = load_part(write_part(generate_part(FAMILIES["block"], 5, 0), tmp_path))
    shape = generate_part(FAMILIES["shape"], 5, 0)
    assert part.family == "block" and part.name == "block_00000" and part.params != shape.params
    # a grasp trial and an insertion trial
    grasps = sample_grasps(part, 40, np.random.default_rng(3))
    lifted = next(g for k, g in enumerate(grasps) if GraspSimulator(part).run(g, 3 + k).lifted)
    sim = InsertionSimulator(part)
    assert sim.task == "blocks" and sim.fixture is not None and sim.fixture.kind == "slots"
    r = sim.insert(lifted, "true", 3)
    assert r.inserted and r.best is not None and r.outcome.startswith("best slot")
    # a tiny evaluation on the shipped networks, read as the shapes'
    cfg = EvalConfig("block", parts=1, trials=1, seed=4, candidates=40, bootstrap=10, oracles=False)
    m = evaluate(cfg, None, tmp_path / "eval", workers=1, progress=False)
    assert m["family"] == "block" and m["measure"] == Slots.metric.measure
    assert {"random", "gqn_only", "full"} <= set(m["variants"])
    rows = [json.loads(line) for line in (tmp_path / "eval" / "trials.jsonl").read_text().splitlines()]
    assert rows and all(r["part"] == 0 for r in rows)


def test_a_family_reading_anothers_networks_needs_that_tasks_thresholds() -> None:
    class Fewer(Slots):
        name = "fewer"
        family = "block"
        thresholds = (1, 2)

    register_family(dataclasses.replace(BLOCK, task="fewer"))
    try:
        with pytest.raises(ValueError, match=r"reads the shape networks, whose IQN estimates 'slots''s thresholds"):
            register_task(Fewer)
    finally:
        unregister_family("block")
    with pytest.raises(ValueError, match="reads the networks of 'block'"):
        register_family(dataclasses.replace(BLOCK, name="brick", stream=78, code=78, reads="block"))
    with pytest.raises(ValueError, match="code 0 is 'bracket''s already"):
        register_family(dataclasses.replace(BLOCK, code=0))


class LoosePegs(Pegs):
    """A second task for gears: the three widest pegs only."""

    name = "loose_pegs"
    thresholds = (1, 2, 3)

    def targets(self, sim: Motions, targets: list[tuple[Target, Pose]], g: Any, est: Displacement) -> list[tuple[Target, Pose]]:
        return targets[:3]


@pytest.fixture
def loose() -> Iterator[None]:
    register_task(LoosePegs)
    try:
        yield
    finally:
        unregister("loose_pegs")


def test_a_second_task_of_a_family_is_the_task_of_a_part_that_names_it(loose: None, tmp_path: Path) -> None:
    from asmgrasp.sim.insert import InsertionSimulator

    pegs, second = TASKS["pegs"], TASKS["loose_pegs"]
    assert task_for("gear") is pegs and tasks_for("gear") == (pegs, second)
    gear = generate_part(FAMILIES["gear"], 3, 0)
    assert task_of(gear) is pegs and "task" not in gear.to_json()  # naming none: the same file as before
    named = dataclasses.replace(gear, task="loose_pegs")
    assert task_of(named) is second
    loaded = load_part(write_part(named, tmp_path))
    assert json.loads((tmp_path / "gear_00000.json").read_text())["task"] == "loose_pegs"
    assert loaded.task == "loose_pegs" and task_of(loaded) is second
    sim = InsertionSimulator(loaded, task=task_of(loaded))
    assert sim.task == "loose_pegs" and len(sim.targets) == 6
    with pytest.raises(InputError, match="names the task 'slots', which assembles shapes, not gears"):
        task_of(dataclasses.replace(gear, task="slots"))
    with pytest.raises(InputError, match="unknown task 'bogus'"):
        task_of(dataclasses.replace(gear, task="bogus"))


# --- no private name imported across modules ------------------------------------------------------------


def private_imports(source: str, module: str) -> list[str]:
    """``from X import _name`` (dunders aside) of another asmgrasp module in ``source``, and
    ``import X._name``, with its line: the names a module borrows from another's insides."""
    package = module.rsplit(".", 1)[0]
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            if base.startswith("asmgrasp") and base != module:
                out += [f"{node.lineno}: from {base} import {a.name}" for a in node.names if _private(a.name)]
        elif isinstance(node, ast.Import):
            out += [f"{node.lineno}: import {a.name}" for a in node.names if any(_private(p) for p in a.name.split("."))]
    return out


def _private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def test_no_module_of_parts_tasks_cell_or_data_imports_a_private_name_of_another() -> None:
    found = []
    for stage in ("parts", "tasks", "cell", "data"):
        for f in sorted((ROOT / stage).rglob("*.py")):
            rel = f.relative_to(ROOT.parent).with_suffix("")
            module = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
            found += [f"{f.relative_to(ROOT)}:{hit}" for hit in private_imports(f.read_text(), module)]
    assert found == []


def test_the_private_import_check_catches_one() -> None:
    source = "from asmgrasp.parts.part import Part, _rounded\nfrom . import _helper\nimport asmgrasp._x\n"
    source += "from asmgrasp import __version__\nfrom asmgrasp.parts.fixtures import _own\n"  # a dunder; its own module
    assert private_imports(source, "asmgrasp.parts.fixtures") == [
        "1: from asmgrasp.parts.part import _rounded",
        "2: from asmgrasp.parts import _helper",
        "3: import asmgrasp._x",
    ]
