"""The planner's settings (light to import: the command line builds its options from them)."""

from __future__ import annotations

from dataclasses import dataclass

from asmgrasp.config import is_integer_in, setting
from asmgrasp.errors import SettingError


@dataclass(frozen=True)
class PlanConfig:
    """Funnel sizes and thresholds (defaults that work)."""

    candidates: int = setting(1000, "grasp candidates sampled (centre in the bounding box, gtheta uniform)")
    keep: int = 100  # GQN survivors at most
    min_quality: float = 0.5  # ... with Q_G at least this (at least one survives)
    runners_up: int = 5
    tolerance: int = -1  # IQN threshold index (-1: the family's strictest)
    oracle_candidates: int = 50

    def __post_init__(self) -> None:
        for key in ("candidates", "keep", "runners_up", "oracle_candidates"):
            value = getattr(self, key)
            if not is_integer_in(value, 1):
                raise SettingError("PlanConfig", key, f"must be a positive integer, got {value!r}")
        if not 0.0 <= self.min_quality <= 1.0:
            raise SettingError("PlanConfig", "min_quality", f"must be in [0, 1], got {self.min_quality!r}")
