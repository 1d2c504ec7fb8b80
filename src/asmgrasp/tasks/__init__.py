"""Assembly tasks: what each family is assembled into, how, and how the result is measured."""

from asmgrasp.tasks.base import NO_GO_RADIUS, Approach, Metric, Motions, PartNeeds, Task, masks
from asmgrasp.tasks.registry import TASKS, families, get_task, register, task_for, unregister

__all__ = [
    "NO_GO_RADIUS",
    "TASKS",
    "Approach",
    "Metric",
    "Motions",
    "PartNeeds",
    "Task",
    "families",
    "get_task",
    "masks",
    "register",
    "task_for",
    "unregister",
]
