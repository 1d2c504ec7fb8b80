"""The registry of assembly tasks, by name, and the task of each part family.

A new task is a :class:`~asmgrasp.tasks.base.Task` subclass in its own file and a line here
(``register``); a family names its task by the task's ``family``.
"""

from __future__ import annotations

from asmgrasp.errors import InputError
from asmgrasp.registry import Registry
from asmgrasp.tasks.base import Task
from asmgrasp.tasks.corner import Corner
from asmgrasp.tasks.pegs import Pegs
from asmgrasp.tasks.slots import Slots

#: Tasks by name, in the reports' order of their families (bracket, gear, shape).
TASKS: Registry[Task] = Registry("task")


def register(task: Task) -> Task:
    """Add ``task`` (one per name and per family); returns it."""
    if task.name in TASKS or any(t.family == task.family for t in TASKS.values()):
        raise ValueError(f"a task named {task.name!r} or for {task.family!r}s is registered already")
    return TASKS.register(task.name, task)


def unregister(name: str) -> None:
    """Remove a task (a test's toy task)."""
    TASKS.unregister(name)


for _task in (Corner(), Pegs(), Slots()):
    register(_task)


def families() -> tuple[str, ...]:
    """The families with a task, in registration order."""
    return tuple(t.family for t in TASKS.values())


def task_for(family: str) -> Task:
    """The task of ``family``; InputError naming the choices otherwise."""
    for t in TASKS.values():
        if t.family == family:
            return t
    raise InputError(f"no assembly task for family {family!r}; expected one of {', '.join(families())}")


def get_task(name: str) -> Task:
    """The task called ``name``; InputError naming the choices otherwise."""
    return TASKS.lookup(name)
