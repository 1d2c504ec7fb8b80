"""The simulator's layout (issue 36): its parts are composed, not inherited.

No class in ``asmgrasp.sim`` inherits more than one level of the project's own classes: it
subclasses at most one asmgrasp class, and that one subclasses none (the standard library's and
third parties' classes, Protocols and dataclasses among them, do not count). No module of it
reaches into another object's underscored attribute (what parts share has a public name), and none
imports a particular task: the simulator knows tasks through :class:`asmgrasp.tasks.Task` only.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import sys
from pathlib import Path
from types import ModuleType

import pytest

SIM = Path(__file__).resolve().parents[1] / "src" / "asmgrasp" / "sim"
#: What the simulator may import of the tasks: the package and the interface.
TASK_INTERFACE = ("asmgrasp.tasks", "asmgrasp.tasks.base")


def _own(cls: type) -> bool:
    return cls.__module__ == "asmgrasp" or cls.__module__.startswith("asmgrasp.")


def deep_classes(namespace: dict[str, object], module: str) -> list[str]:
    """The classes defined in ``module`` (their names in ``namespace``) with more than one asmgrasp
    class among their ancestors: two bases of the project's, or one that has one itself."""
    out = []
    for name, obj in namespace.items():
        if inspect.isclass(obj) and obj.__module__ == module:
            ancestors = [b.__qualname__ for b in obj.__mro__[1:] if _own(b)]
            if len(ancestors) > 1:
                out.append(f"{module}.{name} inherits {' -> '.join(ancestors)}")
    return out


def reached_into(source: str) -> list[str]:
    """``x._name`` in ``source`` where ``x`` is not ``self`` or ``cls``: another object's private state."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            owner = node.value
            if not (isinstance(owner, ast.Name) and owner.id in ("self", "cls")):
                out.append(f"line {node.lineno}: {ast.unparse(node)}")
    return out


def task_imports(source: str) -> list[str]:
    """The modules of ``asmgrasp.tasks`` that ``source`` imports beyond its interface."""
    out = []
    for node in ast.walk(ast.parse(source)):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else []
        if isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module]
        out += [n for n in names if n.startswith("asmgrasp.tasks") and n not in TASK_INTERFACE]
    return out


def _sim_modules() -> list[ModuleType]:
    return [importlib.import_module(f"asmgrasp.sim.{f.stem}") for f in sorted(SIM.glob("*.py")) if f.stem != "__init__"]


def _synthetic(source: str, name: str = "asmgrasp.sim.synthetic") -> dict[str, object]:
    """The namespace of ``source`` run as the module ``name`` (a module of the simulator)."""
    module = ModuleType(name)
    sys.modules[name] = module  # a dataclass looks its module up
    try:
        exec(compile(source, f"<{name}>", "exec", dont_inherit=True), vars(module))
    finally:
        del sys.modules[name]
    return vars(module)


def test_no_sim_class_inherits_more_than_one_level() -> None:
    modules = _sim_modules()
    assert len(modules) >= 10  # every module of the simulator was looked at
    deep = [d for m in modules for d in deep_classes(vars(m), m.__name__)]
    assert not deep, "compose instead of inheriting (a scene, a hand, the task's motions):\n" + "\n".join(deep)


def test_the_inheritance_check_can_fail() -> None:
    chain = _synthetic(
        "class Scene: pass\n"
        "class Hand(Scene): pass\n"  # one level: allowed
        "class Trial(Hand): pass\n"  # two: refused
    )
    assert deep_classes(chain, "asmgrasp.sim.synthetic") == ["asmgrasp.sim.synthetic.Trial inherits Hand -> Scene"]
    errors = _synthetic("from asmgrasp.errors import InputError\nclass Refused(InputError): pass\n")
    assert deep_classes(errors, "asmgrasp.sim.synthetic") == [
        "asmgrasp.sim.synthetic.Refused inherits InputError -> AsmgraspError"
    ]
    allowed = _synthetic(
        "from collections.abc import Sized\nfrom dataclasses import dataclass\nfrom typing import Protocol\n"
        "class Scene: pass\n"
        "class Shape(Protocol):\n    def area(self) -> float: ...\n"
        "@dataclass\nclass Box(Scene, Sized):\n    width: float = 1.0\n    def __len__(self) -> int: return 1\n"
        "class Failure(ValueError): pass\n"
    )
    assert deep_classes(allowed, "asmgrasp.sim.synthetic") == []


@pytest.mark.parametrize("path", sorted(SIM.glob("*.py")), ids=lambda p: p.name)
def test_no_sim_module_reaches_into_private_state(path: Path) -> None:
    found = reached_into(path.read_text())
    assert not found, f"{path.name} uses another object's private attribute (give it a public name):\n" + "\n".join(found)


def test_the_private_state_check_can_fail() -> None:
    source = "class A:\n    def f(self, other):\n        self._own = 1\n        return other.scene._steps + self.__dict__['x']\n"
    assert reached_into(source) == ["line 4: other.scene._steps"]


@pytest.mark.parametrize("path", sorted(SIM.glob("*.py")), ids=lambda p: p.name)
def test_the_simulator_knows_no_particular_task(path: Path) -> None:
    found = task_imports(path.read_text())
    assert not found, f"{path.name} imports {found}: reach a task through asmgrasp.tasks.Task instead"


def test_the_task_import_check_can_fail() -> None:
    source = (
        "from asmgrasp.tasks import Task\nimport asmgrasp.tasks.base\n"
        "def f():\n    from asmgrasp.tasks.pegs import hole_diameter\n"
    )
    assert task_imports(source) == ["asmgrasp.tasks.pegs"]
