"""The Python API's arguments checked at the door (:mod:`asmgrasp.api` calls these first).

A wrong kind of value (``plan(None)``, ``plan("part.json")``, ``seed="0"``, ``pose="0,0,0"``) is an
:class:`ArgumentTypeError`: a ``TypeError`` for a Python caller, and an
:class:`asmgrasp.errors.InputError` like every other refusal, so the command line and the service
show it in one line. A value of the right kind out of its range (``seed=-5``, a pose of two numbers)
is an ``InputError`` (a ``ValueError``). Each message names the argument, what was expected and what
was given.

Paths are refused where a loaded object is expected (a part, the networks, a task): each is loaded
once by its own function (:func:`asmgrasp.api.load_part`, ``load_models``, ``load_task``) and reused
by many plans; loading it again inside every plan would hide seconds of work in a loop.
"""

from __future__ import annotations

import numbers
from pathlib import Path
from typing import Any

from asmgrasp import bounds
from asmgrasp.errors import InputError
from asmgrasp.types import Pose


class ArgumentTypeError(InputError, TypeError):
    """An argument of the Python API of the wrong type (a ``TypeError`` and an ``InputError``)."""


def given_text(value: object) -> str:
    """How a message shows what was given: the type, and the value where it is short."""
    if value is None:
        return "None"
    text = repr(value)
    kind = type(value).__name__
    return f"the {kind} {text}" if len(text) <= 60 else f"a {kind}"


def refuse(name: str, expected: str, value: object, hint: str = "") -> ArgumentTypeError:
    """The refusal of ``value`` for the argument ``name`` (``expected``: what it must be)."""
    return ArgumentTypeError(f"{name} must be {expected}, got {given_text(value)}{hint}")


def _path_hint(value: object, loader: str) -> str:
    return f" (load it first: api.{loader}({str(value)!r}))" if isinstance(value, str | Path) else ""


def check_part(value: object, name: str = "part") -> None:
    """``value`` is a :class:`asmgrasp.parts.part.Part` (a path is pointed to ``load_part``)."""
    from asmgrasp.parts.part import Part

    if not isinstance(value, Part):
        raise refuse(name, "a Part (api.load_part or api.generate_part)", value, _path_hint(value, "load_part"))


def check_models(value: object, name: str = "models") -> None:
    """``value`` is None or the networks (:class:`asmgrasp.models.io.Models`)."""
    from asmgrasp.models.io import Models

    if value is not None and not isinstance(value, Models):
        raise refuse(name, "None or the networks (api.load_models)", value, _path_hint(value, "load_models"))


def check_task(value: object, name: str = "task") -> None:
    """``value`` is None or a task (:class:`asmgrasp.tasks.Task`: a user's from ``load_task``, or a registered one)."""
    if value is None:
        return
    from asmgrasp.tasks import Task

    if not isinstance(value, Task):
        raise refuse(name, "None or a task (api.load_task)", value, _path_hint(value, "load_task"))


def check_planned(value: object, name: str = "planned") -> None:
    """``value`` is a plan as :func:`asmgrasp.api.plan` returns it."""
    from asmgrasp.planner.run import Planned

    if not isinstance(value, Planned):
        raise refuse(name, "a Planned (what api.plan returns)", value)


def _limit(v: float) -> str:
    return "2^63 - 1" if v == 2**63 - 1 else f"{v:g}"


def check_integer(value: object, name: str, bound: bounds.Bound = bounds.SEED) -> int:
    """``value`` as an int in ``bound``: an int (or numpy integer), never a bool, a float or a string."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise refuse(name, f"an integer in [{_limit(bound.lo)}, {_limit(bound.hi)}]", value)
    bound.check(int(value), name)
    return int(value)


def check_flag(value: object, name: str) -> bool:
    """``value`` as a bool: True or False (numpy's too), never a string or a number."""
    import numpy as np

    if not isinstance(value, bool | np.bool_):
        raise refuse(name, "True or False", value)
    return bool(value)


def check_path(value: object, name: str, optional: bool = False) -> None:
    """``value`` is a path (a str or a ``pathlib.Path``; None where ``optional``)."""
    if optional and value is None:
        return
    if not isinstance(value, str | Path) or not str(value).strip():
        raise refuse(name, "a path (str or pathlib.Path)" + (" or None" if optional else ""), value)


def check_name(value: object, name: str, optional: bool = False) -> None:
    """``value`` is a str (None where ``optional``)."""
    if not (optional and value is None) and not isinstance(value, str):
        raise refuse(name, "a str" + (" or None" if optional else ""), value)


def planar_pose(value: object, name: str = "pose") -> Pose | None:
    """``value`` as a world pose on the table: None, a :class:`Pose`, or x, y, yaw (m, m, rad) as
    three real numbers in a sequence or an array, each in its range (:data:`asmgrasp.bounds.TABLE`,
    :data:`asmgrasp.bounds.ANGLE`: a yaw beyond two turns is a typo, not a pose)."""
    if value is None or isinstance(value, Pose):
        return value
    expected = "a Pose or x, y, yaw (m, m, rad)"
    if isinstance(value, str | bytes | dict) or not hasattr(value, "__iter__"):
        raise refuse(name, expected, value)
    values = list(value)
    if any(isinstance(v, bool) or not isinstance(v, numbers.Real) for v in values):
        raise refuse(name, f"{expected}: three numbers", value)
    if len(values) != 3:
        raise InputError(f"{name} must be {expected}: three numbers, got {len(values)}: {value!r}")
    x, y, yaw = (float(v) for v in values)
    bounds.check_vector((x, y, yaw), (bounds.TABLE, bounds.TABLE, bounds.ANGLE), name, ("X", "Y", "YAW"))
    return Pose.planar(x, y, yaw)


def check_plan_arguments(part: object, models: object, seed: object, task: object, simulator: object) -> int:
    """:func:`asmgrasp.api.plan`'s and ``plan_located``'s objects; returns the seed as an int."""
    check_part(part)
    check_models(models)
    check_task(task)
    if simulator is not None and not hasattr(simulator, "insert"):
        raise refuse("simulator", "None or an InsertionSimulator of the part", simulator)
    return check_integer(seed, "seed")


#: A generated part's index (``generate_part``'s ``index``; as ``parts generate --start``).
INDEX = bounds.Bound(0, 100_000, integer=True)
#: ``evaluate``'s processes: 0 for all of this machine's cores, else as many as a pool takes.
WORKERS = bounds.Bound(0, bounds.WORKERS.hi, "processes", integer=True)


def check_options(value: object) -> None:
    """``value`` is None or a :class:`asmgrasp.planner.spec.PlanOptions`."""
    from asmgrasp.planner.spec import PlanOptions

    if value is not None and not isinstance(value, PlanOptions):
        raise refuse("options", "None or a PlanOptions (api.plan_options)", value)


def check_generate(family: object, seed: object, index: object) -> tuple[int, int]:
    """``generate_part``'s arguments: the family a str; the seed and index as ints."""
    check_name(family, "family")
    return check_integer(seed, "seed"), check_integer(index, "index", INDEX)


def check_load_part(path: object, family: object) -> None:
    """``load_part``'s file a path; its family a str or None."""
    check_path(path, "path")
    check_name(family, "family", optional=True)


def check_load_models(path: object, onnx: object, task: object) -> None:
    """``load_models``' directories paths or None; the task a task or None."""
    check_path(path, "path", optional=True)
    check_path(onnx, "onnx", optional=True)
    if path is not None and onnx is not None:
        raise InputError(
            "give path (a models directory) or onnx (an ONNX export of one), not both: the export holds the networks "
            "it was exported from (the command line's --models and --onnx)"
        )
    check_task(task)


def check_orphans(config: Any, given: Any) -> None:
    """A :class:`SettingError` naming the first of the ``given`` settings of ``config`` (an
    ``EvalConfig``) whose parent is off (``verify_draws`` without ``verify``): it would do nothing."""
    from asmgrasp.errors import SettingError
    from asmgrasp.planner.spec import orphans

    for child, parent in orphans(config, given):
        raise SettingError(type(config).__name__, child, f"needs {parent} K > 0: without it nothing is verified for it to shape")


def check_execution(planned: object, seed: object, task: object = None, part_pose: object = None) -> int:
    """``insert``'s, ``observe``'s and ``robot_poses``' plan, seed, task (and ``robot_poses``'
    ``part_pose``: a :class:`Pose` or None); returns the seed."""
    check_planned(planned)
    check_task(task)
    if part_pose is not None and not isinstance(part_pose, Pose):
        raise refuse("part_pose", "a Pose (asmgrasp.types.Pose: the part's world pose) or None", part_pose)
    return check_integer(seed, "seed")


def check_evaluate(
    out: object, models_dir: object, parts_dir: object, workers: object, progress: object, config: type, settings: dict[str, Any]
) -> tuple[int, bool]:
    """``evaluate``'s paths, its processes (0: all cores), its progress switch and the other
    ``settings`` by name: each a field of ``config`` (its ``EvalConfig``), a switch ``True`` or
    ``False`` and a name a str (the config checks the numbers; a truthy ``"false"`` is no switch)."""
    import dataclasses
    import typing

    check_path(out, "out")
    check_path(models_dir, "models_dir", optional=True)
    check_path(parts_dir, "parts_dir", optional=True)
    names = [f.name for f in dataclasses.fields(config) if f.init]
    hints = typing.get_type_hints(config)
    for name, value in settings.items():
        if name not in names:
            raise InputError(f"unknown evaluation setting {name!r}; expected one of {', '.join(names)}")
        if hints[name] is bool:
            check_flag(value, name)
        elif hints[name] in (str, str | None):
            check_name(value, name, optional=hints[name] is not str)
    return check_integer(workers, "workers", WORKERS), check_flag(progress, "progress")
