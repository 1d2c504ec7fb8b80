"""The benchmarks under the house's rules: every module of ``benchmarks/`` under 400 lines; every
plan through the door (:mod:`asmgrasp.planner.run`: ``plan``, ``Planning``; or ``api.plan``), none
calling the cascade directly (the package's check, ``tests/test_plan_spec.py``, and stricter here);
no private name of another module imported or used (the package's rule,
``tests/test_private_names.py``); and the hostile campaign's cases data
(``benchmarks/hostile_cases/*.json``) that loads, whose every case names builders, steps and edits
that exist, and whose checks catch a case that does not."""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import pytest
from benchmarks.hostile_campaign import cases as hostile
from benchmarks.hostile_campaign.builders import Resolver
from tests.test_plan_spec import cascade_calls
from tests.test_private_names import crossings

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS = ROOT / "benchmarks"
MAX_LINES = 400


def _long_modules(folder: Path) -> list[str]:
    return [
        f"{p.relative_to(folder)}: {n} lines"
        for p in sorted(folder.rglob("*.py"))
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    ]


def test_every_benchmark_module_is_under_400_lines() -> None:
    assert sorted(BENCHMARKS.rglob("*.py")), "no benchmark modules found"
    assert _long_modules(BENCHMARKS) == []


def test_the_line_check_catches_a_long_module(tmp_path: Path) -> None:
    (tmp_path / "short.py").write_text("x = 1\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "long.py").write_text("x = 1\n" * (MAX_LINES + 1))
    assert _long_modules(tmp_path) == [f"sub/long.py: {MAX_LINES + 1} lines"]


#: The door's modules: ``run.plan(part, options, ...)`` and ``api.plan(part, ...)`` are the door itself.
DOORS = ("run", "api")
#: The cascade's own pieces a benchmark may call where it measures that stage itself, by file and
#: callee, each with why (the file says so where it calls it).
EXEMPT: dict[str, dict[str, str]] = {
    "verify_latency.py": {
        "verified_plan": "its reference arm times the verification as before issue 26 (prune=False, one "
        "thread), a setting the door does not offer; its other arm verifies through the door (Planning's "
        "variant verified) and the two must agree",
    },
}


def direct_cascade_calls(source: str) -> list[tuple[int, str]]:
    """(line, callee) of each call of the cascade in ``source`` that does not come through the door:
    those the package's check counts (:func:`tests.test_plan_spec.cascade_calls`: ``plan_variants``,
    ``plan_spec``, ``verified_plan``, ``planner.plan``) and, stricter, the networks' shared answers
    (``.answers(...)``) and the cascade's ``plan(depth, pose, ...)`` on any receiver (two positional
    arguments or more) but the door's modules (:data:`DOORS`); ``Planning(...).plan(spec)`` takes one."""
    counted = set(cascade_calls(source))
    found = set()
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
        receiver = ast.unparse(f.value) if isinstance(f, ast.Attribute) else ""
        package = node.lineno in counted and name in ("plan_variants", "plan_spec", "verified_plan", "plan")
        answers = bool(receiver) and name == "answers"
        cascade_plan = bool(receiver) and name == "plan" and receiver not in DOORS and len(node.args) >= 2
        if package or answers or cascade_plan:
            found.add((node.lineno, name))
    return sorted(found)


def _cascade_calls_in(folder: Path) -> list[str]:
    out = []
    for f in sorted(folder.rglob("*.py")):
        rel = f.relative_to(folder).as_posix()
        out += [f"{rel}:{line} {name}" for line, name in direct_cascade_calls(f.read_text()) if name not in EXEMPT.get(rel, {})]
    return out


def test_the_benchmarks_plan_through_the_door() -> None:
    assert _cascade_calls_in(BENCHMARKS) == []
    for rel, callees in EXEMPT.items():  # an exemption names a call that is there, and its reason
        calls = {name for _, name in direct_cascade_calls((BENCHMARKS / rel).read_text())}
        assert set(callees) <= calls, f"{rel}: stale exemption {sorted(set(callees) - calls)}"
        assert all(len(why) > 40 for why in callees.values())


def test_the_cascade_check_counts_what_the_package_check_counts_and_more() -> None:
    source = (
        "a = planner.plan(depth, pose, 'full')\n"
        "b = verified_plan(a, sim, 0)\n"
        "c = p.plan(depth, pose, 'full', grasps=grasps)\n"
        "d = self.planner.plan_spec(spec, shared)\n"
        "e = planner.answers(depth, pose, grasps)\n"
        "f = run.plan(part, options, models=m, cell=c)\n"
        "g = api.plan(part, models)\n"
        "h = Planning(planner, options).plan('full')\n"
        "i = plan(part, options, models=m, cell=c)\n"
    )
    assert set(cascade_calls(source)) <= {line for line, _ in direct_cascade_calls(source)}
    assert direct_cascade_calls(source) == [(1, "plan"), (2, "verified_plan"), (3, "plan"), (4, "plan_spec"), (5, "answers")]


def test_no_benchmark_uses_a_private_name_of_another_module() -> None:
    """The package's rule (tests/test_private_names.py) over ``benchmarks/``: nothing private
    imported from, or read off, another of the project's modules."""
    files = sorted(BENCHMARKS.rglob("*.py"))
    assert len(files) > 40
    found = [c for f in files for c in crossings(f)]
    assert not found, "private names used across modules:\n" + "\n".join(found)


def test_the_hostile_cases_load_from_their_data_files_and_name_what_exists() -> None:
    files = hostile.case_files()
    assert files and all(p.parent == BENCHMARKS / "hostile_cases" for p in files)
    raw = hostile.load_raw()
    assert len(raw) > 1000
    assert {c["file"] for c in raw} == {p.name for p in files}  # every file holds cases
    assert hostile.problems(raw) == []
    steps = [s[0] for c in raw for s in c.get("setup") or []]
    builders = [name for c in raw for table, name in hostile.names_of(c) if table == "builder"]
    assert {"put", "edit_json", "edit_text", "imported_ring"} <= set(steps)
    assert {"ring", "ring_defect", "cube_ply", "multipart"} <= set(builders)


def test_the_hostile_cases_build() -> None:
    cases = hostile.all_cases(0)
    assert len(cases) == len(hostile.load_raw())
    kinds = {type(c).__name__ for c in cases}
    assert kinds == {"CliCase", "HttpCase"}
    assert all(c.expect in ("refuse", "accept", "either", "accept-or-refuse") for c in cases)
    ids = [c.id for c in cases]
    assert len(ids) == len(set(ids))


def _write(folder: Path, name: str, cases: list[dict[str, object]]) -> None:
    (folder / name).write_text(json.dumps({"about": "a test", "cases": cases}))


def test_the_checks_catch_a_case_that_names_nothing(tmp_path: Path) -> None:
    good = {"id": "cli.x.good", "args": ["--help"], "expect": "accept", "setup": [["put", {"a": {"$build": "ring"}}]]}
    _write(tmp_path, "01_good.json", [good])
    _write(
        tmp_path,
        "02_bad.json",
        [
            {"id": "cli.x.no-builder", "args": [], "expect": "refuse", "setup": [["put", {"a": {"$build": "no_such_mesh"}}]]},
            {"id": "cli.x.no-step", "args": [], "expect": "refuse", "setup": [["no_such_step", "a"]]},
            {"id": "cli.x.no-edit", "args": [], "expect": "refuse", "setup": [["edit_json", "a.json", "no_such_edit"]]},
            {"id": "http.no-raw", "method": "GET", "path": "", "expect": "refuse", "raw": {"$on_request": "nothing"}},
            {"id": "http.bad-tag", "method": "GET", "path": "/", "expect": "refuse", "body": {"$nope": 1}},
            {"id": "cli.x.good", "args": [], "expect": "maybe", "colour": "red"},
            {"id": "tcp.kind", "expect": "refuse"},
        ],
    )
    raw = hostile.load_raw(tmp_path)
    assert [c["file"] for c in raw[:2]] == ["01_good.json", "02_bad.json"]  # in the files' order
    found = hostile.problems(raw)
    for needle in (
        "no builder named 'no_such_mesh'",
        "no step named 'no_such_step'",
        "no json edit named 'no_such_edit'",
        "no on request named 'nothing'",
        "unknown tag $nope",
        "cli.x.good: the id stands twice",
        "expect is one of",
        "unknown fields ['colour']",
        "tcp.kind: an id starts cli., http. or api.",
    ):
        assert any(needle in p for p in found), (needle, found)
    assert not any("01_good.json" in p for p in found)
    with pytest.raises(SystemExit, match="not right"):
        hostile.all_cases(0, tmp_path)


def test_the_value_language() -> None:
    r = Resolver(0)
    assert r({"$bytes": "a\u00ff"}) == b"a\xff"
    assert math.isnan(r({"$float": "nan"})) and r({"$float": "-inf"}) == -math.inf
    assert r({"$cat": ["{W}/", {"$rep": ["c", 3]}, ".toml"]}) == "{W}/ccc.toml"
    assert r({"$build": "deep", "n": 2}) == "[[]]"
    assert r({"$cat": [{"$bytes": "x"}, {"$build": "encode", "text": "\u00fc", "codec": "utf-8"}]}) == b"x\xc3\xbc"
    assert r({"k": [{"$float": "inf"}]}) == {"k": [math.inf]}
    a, b = Resolver(3)({"$random_bytes": 8}), Resolver(3)({"$random_bytes": 8})
    assert a == b and len(a) == 8 and a != Resolver(4)({"$random_bytes": 8})
    ports = Resolver(0)
    assert ports({"$port": 0}) != ports({"$port": 1}) and 20000 <= int(ports({"$port": 39})) < 60000
    send = r({"$on_request": "filled", "method": "POST", "path": "/p", "headers": {}, "body": b"{ID}"})
    assert send(lambda v: v.replace(b"{ID}", b"abc")).endswith(b"Content-Length: 3\r\n\r\nabc")
