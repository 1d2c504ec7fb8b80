"""A planner variant is one registered spec, and every plan comes through one door.

The toy variant below is the whole of what a new variant takes: a ranking and a registered
:class:`PlanSpec`, in this one file. It then appears in ``asmgrasp plan --help``, in ``api.plan``,
in the service's OpenAPI schema and as a row of the evaluation's table, with no other file touched.
"""

from __future__ import annotations

import ast
import contextlib
import io
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch

from asmgrasp import api
from asmgrasp.errors import InputError
from asmgrasp.planner.spec import PlanOptions, PlanSpec, Pool, Ranking, register_spec, unregister_spec

ROOT = Path(__file__).resolve().parents[1]


class Centred(Ranking):
    """GQN's survivors, the one whose grasp point is nearest the part's centre first."""

    def order(self, pool: Pool) -> torch.Tensor:
        return torch.argsort(pool.rows()[:, :3].norm(dim=1), stable=True)


@pytest.fixture()
def toy() -> Iterator[PlanSpec]:
    spec = register_spec(PlanSpec("toy_centred", "the survivor nearest the centre, corrected by GDN", Centred()))
    try:
        yield spec
    finally:
        unregister_spec(spec.name)


def test_a_toy_variant_in_one_file_is_in_the_help_the_api_the_schema_and_the_evaluation(toy: PlanSpec, tmp_path: Path) -> None:
    from fastapi.testclient import TestClient

    from asmgrasp.cli import build_parser
    from asmgrasp.service.app import create_app

    shown = io.StringIO()
    with contextlib.redirect_stdout(shown), pytest.raises(SystemExit):
        build_parser().parse_args(["plan", "--help"])
    assert "toy_centred: the survivor nearest the centre" in " ".join(shown.getvalue().split())

    part = api.generate_part("gear", seed=0)
    planned = api.plan(part, seed=3, variant="toy_centred", candidates=200)
    assert planned.plan.variant == "toy_centred"
    centre = np.linalg.norm(planned.plan.best.grasp.as_array()[:3])
    assert all(centre <= np.linalg.norm(r.grasp.as_array()[:3]) + 1e-12 for r in planned.plan.runners_up)
    assert planned.plan.best.displacement is not None  # corrected by GDN: the spec's default correction

    with TestClient(create_app()) as client:
        schema = client.get("/openapi.json").json()
    assert "toy_centred" in schema["components"]["schemas"]["PlanRequest"]["properties"]["variant"]["enum"]

    metrics = api.evaluate("gear", tmp_path / "eval", parts=1, trials=1, seed=9, candidates=60, oracles=False)
    assert metrics["variants"]["toy_centred"]["n"] == 1
    assert "toy_centred" in (tmp_path / "eval" / "report.md").read_text()
    unregister_spec(toy.name)
    with pytest.raises(InputError, match="toy_centred"):
        api.plan(part, seed=3, variant="toy_centred")


def test_a_spec_and_a_request_are_checked_once_by_name() -> None:
    with pytest.raises(InputError, match=r"PlanSpec.correction must be one of none, predicted, observed"):
        PlanSpec("bad", "a bad correction", Centred(), correction="sideways")
    with pytest.raises(InputError, match=r"PlanOptions.verify must be an integer in \[0, 64\], got 65"):
        PlanOptions(verify=65)
    with pytest.raises(InputError, match=r"PlanOptions.verify checks the full cascade's plan; got variant 'gqn_only'"):
        PlanOptions(variant="gqn_only", verify=2)
    with pytest.raises(InputError, match=r"unknown plan option 'turbo'; expected one of variant, candidates"):
        api.plan(api.generate_part("gear", seed=0), turbo=True)
    with pytest.raises(ValueError, match="a planner variant named 'full' is registered already"):
        register_spec(PlanSpec("full", "a second full", Centred()))


def test_the_evaluation_plans_what_plan_plans_for_the_same_seed() -> None:
    """The plan sequence exists once: a trial's full and verified plans are plan's for its seed."""
    from asmgrasp.pipeline.evaluate import EVAL_SEED_BASE, EvalConfig, evaluate_part, trial_seed

    cfg = EvalConfig("shape", parts=1, trials=1, seed=6, candidates=80, verify=2, verify_draws=2, oracles=False)
    rows = {r["variant"]: r for r in evaluate_part((cfg, None, 0, None))}
    part = api.generate_part("shape", seed=EVAL_SEED_BASE + 6)
    seed = trial_seed(cfg, 0, 0)
    full = api.plan(part, seed=seed, candidates=80)
    verified = api.plan(part, seed=seed, candidates=80, verify=2, verify_draws=2, verify_workers=1)
    assert rows["full"]["grasp"] == full.plan.best.grasp.as_array().tolist()
    assert rows["full"]["estimate"] == full.plan.estimate.as_array().tolist()
    assert rows["verified"]["grasp"] == verified.plan.best.grasp.as_array().tolist()
    assert rows["verified"]["estimate"] == verified.plan.estimate.as_array().tolist()
    # the task evaluation's: tests/test_assembly.py::test_the_task_evaluation_pairs_its_variants


def _calls_outside_the_planner() -> list[str]:
    """Calls of the cascade's own plan, plan_variants, plan_spec or verified_plan in the package
    outside ``src/asmgrasp/planner`` (the benchmarks that time the cascade alone still call it)."""
    found = []
    files = sorted((ROOT / "src" / "asmgrasp").rglob("*.py"))
    for f in files:
        if "planner" in f.relative_to(ROOT).parts:
            continue
        found += [f"{f.relative_to(ROOT)}:{line}" for line in cascade_calls(f.read_text())]
    return found


def cascade_calls(source: str) -> list[int]:
    """The lines of ``source`` that call the cascade directly."""
    lines = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
        receiver = f.value.id if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) else ""
        if name in ("plan_variants", "plan_spec", "verified_plan") or (name == "plan" and receiver == "planner"):
            lines.append(node.lineno)
    return lines


def test_nothing_outside_the_planner_calls_the_cascade_directly() -> None:
    assert cascade_calls("x = planner.plan(depth, pose, 'full')\ny = verified_plan(p, sim, 0)\n") == [1, 2]
    assert cascade_calls("x = api.plan(part)\n") == []
    assert _calls_outside_the_planner() == []


def namespace_leaks(source: str, verb: str) -> list[str]:
    """Where the function ``verb`` of ``source`` hands its ``args`` (the parsed Namespace) to a
    helper, and the helpers of ``source`` that take a Namespace."""
    out = []
    tree = ast.parse(source)
    for fn in [n for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)]:
        takes = [a for a in fn.args.args if a.annotation is not None and "Namespace" in ast.unparse(a.annotation)]
        if takes and fn.name != verb:
            out.append(f"{fn.name} takes a Namespace")
        if fn.name != verb:
            continue
        for node in ast.walk(fn):
            allowed = isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("getattr", "vars")
            hands = isinstance(node, ast.Call) and any(isinstance(a, ast.Name) and a.id == "args" for a in node.args)
            if hands and not allowed:
                out.append(f"{ast.unparse(node.func)}(args) at line {node.lineno}")  # type: ignore[attr-defined]
    return out


def test_the_namespace_stops_at_the_plan_verb() -> None:
    bad = "import argparse\ndef plan(args: argparse.Namespace):\n    helper(args)\ndef helper(args: argparse.Namespace): ...\n"
    assert sorted(namespace_leaks(bad, "plan")) == ["helper takes a Namespace", "helper(args) at line 3"]
    source = (ROOT / "src" / "asmgrasp" / "cli" / "plan.py").read_text()
    assert namespace_leaks(source, "plan") == []
    assert "_plan_arguments takes a Namespace" not in namespace_leaks(source, "plan")
