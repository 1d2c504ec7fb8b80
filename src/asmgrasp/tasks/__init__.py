"""Assembly tasks: what each family is assembled into, how, and how the result is measured.

Each task registers itself in its own module (``@register_task``); importing the package imports
them, the paper's three in their families' order.
"""

from asmgrasp.tasks import corner, pegs, slots  # noqa: F401  (each registers its task)
from asmgrasp.tasks.base import NO_GO_RADIUS, SEARCHES, Approach, Metric, Motions, PartNeeds, Search, Task, masks
from asmgrasp.tasks.registry import (
    TASKS,
    families,
    get_task,
    register,
    register_task,
    task_for,
    task_of,
    tasks_for,
    unregister,
    with_search,
)

__all__ = [
    "NO_GO_RADIUS",
    "SEARCHES",
    "TASKS",
    "Approach",
    "Metric",
    "Motions",
    "PartNeeds",
    "Search",
    "Task",
    "families",
    "get_task",
    "masks",
    "register",
    "register_task",
    "task_for",
    "task_of",
    "tasks_for",
    "unregister",
    "with_search",
]
