"""asmgrasp: robust, precise, task-oriented grasps for robotic assembly.

After Zhao, Troniak and Kroemer, "Towards Robotic Assembly by Predicting Robust, Precise and
Task-oriented Grasps" (CoRL 2020). The pipeline runs one way:
parts -> sim -> data -> models -> planner -> evaluation -> service/cli.
"""

from asmgrasp.errors import AsmgraspError, ConfigError, GeometryError, InputError, ValidationError
from asmgrasp.types import Displacement, Grasp, Pose

__version__ = "0.1.0"

__all__ = [
    "AsmgraspError",
    "ConfigError",
    "Displacement",
    "GeometryError",
    "Grasp",
    "InputError",
    "Pose",
    "ValidationError",
    "__version__",
]
