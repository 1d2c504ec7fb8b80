"""The registry of assembly tasks, by name; a family's tasks and a part's task.

A task registers itself where it is defined: :func:`register_task` on its class, in its own file
(:mod:`asmgrasp.tasks` imports the task modules). A task assembles one family (``Task.family``); a
family may have several tasks, and its record names its default (``Family.task``): the task of
every part that names none (:func:`task_for`). A part names another with ``Part.task``
(:func:`task_of`).
"""

from __future__ import annotations

from typing import Any, TypeVar

from asmgrasp.errors import InputError
from asmgrasp.parts.part import Part
from asmgrasp.parts.registry import FAMILIES, family_names_text
from asmgrasp.registry import Registry
from asmgrasp.tasks.base import Task

#: Tasks by name, in registration order.
TASKS: Registry[Task] = Registry("task")

T = TypeVar("T", bound=type[Any])


def register(task: Task) -> Task:
    """Add ``task`` (a name once; its family a registered one, which may have several tasks); returns it.
    The default task of a family that reads another's networks must have that family's default
    task's thresholds (the IQN it reads estimates those)."""
    if task.name in TASKS:
        raise ValueError(f"a task named {task.name!r} is registered already")
    family = FAMILIES.get(task.family)
    if family is None:
        raise ValueError(f"task {task.name!r} assembles {task.family!r}s, not a registered family ({family_names_text()})")
    if family.reads is not None and family.task == task.name:
        read = FAMILIES[family.reads].task
        if read in TASKS and tuple(TASKS[read].thresholds) != tuple(task.thresholds):
            raise ValueError(
                f"task {task.name!r}: family {family.name!r} reads the {family.reads} networks, whose IQN estimates "
                f"{read!r}'s thresholds {tuple(TASKS[read].thresholds)}; got {tuple(task.thresholds)}"
            )
    return TASKS.register(task.name, task)


def register_task(cls: T) -> T:
    """A class decorator: registers an instance of the :class:`Task` subclass ``cls`` (where the
    class is defined); returns the class."""
    register(cls())
    return cls


def unregister(name: str) -> None:
    """Remove a task (a test's toy task)."""
    TASKS.unregister(name)


def families() -> tuple[str, ...]:
    """The families whose default task is registered, in the family registry's order."""
    return tuple(f.name for f in FAMILIES.values() if f.task in TASKS)


def task_for(family: str) -> Task:
    """The default task of ``family`` (its record's ``task``); InputError naming the choices otherwise."""
    record = FAMILIES.get(family) if isinstance(family, str) else None
    if record is not None and record.task in TASKS:
        return TASKS[record.task]
    why = "" if record is None else f" (its task {record.task!r} is not registered)"
    raise InputError(f"no assembly task for family {family!r}{why}; expected one of {', '.join(families())}")


def tasks_for(family: str) -> tuple[Task, ...]:
    """Every registered task of ``family``, its default first."""
    default = task_for(family)
    return (default, *(t for t in TASKS.values() if t.family == family and t is not default))


def task_of(part: Part) -> Task:
    """The task ``part`` is for: the one it names (``Part.task``), else its family's default."""
    if part.task is None:
        return task_for(part.family)
    task = get_task(part.task)
    if task.family != part.family:
        raise InputError(f"part {part.name!r} names the task {task.name!r}, which assembles {task.family}s, not {part.family}s")
    return task


def get_task(name: str) -> Task:
    """The task called ``name``; InputError naming the choices otherwise."""
    return TASKS.lookup(name)


def with_search(task: Task, search: Any) -> Task:
    """``task`` with ``search`` (a :class:`asmgrasp.tasks.base.Search`, or its command-line text:
    ``none``, ``spiral``, ``spiral:radius=0.004``; None: the task's own), a copy where it differs:
    the registered task is never changed."""
    import copy

    from asmgrasp.tasks.base import Search

    if search is None:
        return task
    chosen = search if isinstance(search, Search) else Search.parse(str(search))
    if chosen == task.search:
        return task
    out = copy.copy(task)
    out.search = chosen
    return out
