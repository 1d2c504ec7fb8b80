"""What a collection collects (light to import: the command line builds its options from it)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from asmgrasp.cell import Cell, default_cell
from asmgrasp.config import is_integer_in, setting
from asmgrasp.data import schema
from asmgrasp.errors import InputError, SettingError


@dataclass(frozen=True)
class CollectSpec:
    """What to collect. ``parts_dir`` or ``generate`` (family, count) pairs names the parts."""

    kind: str  # grasps or insertions
    seed: int = setting(help="the dataset's seed")
    trials_per_part: int = setting(help="records per part")
    generate: tuple[tuple[str, int], ...] = ()
    parts_dir: str | None = None
    noise: str = setting("default", "noise model")
    estimate: str = setting("true", "zero, true, or a GDN MODEL_DIR: what corrects the insertions")
    split: tuple[float, float, float] = (0.8, 0.1, 0.1)
    cell: Cell = field(default_factory=default_cell)  # the gripper, robot, camera and material the trials run in

    def __post_init__(self) -> None:
        from asmgrasp.parts.registry import FAMILIES

        if self.kind not in schema.KINDS:
            raise InputError(f"unknown dataset kind {self.kind!r}; expected one of {', '.join(schema.KINDS)}")

        def bad(key: str, text: str) -> SettingError:
            return SettingError("CollectSpec", key, text)

        if not is_integer_in(self.seed, 0):
            raise bad("seed", f"must be a non-negative integer, got {self.seed!r}")
        if (
            isinstance(self.trials_per_part, bool)
            or not isinstance(self.trials_per_part, int)
            or not 1 <= self.trials_per_part <= 10000
        ):
            raise bad("trials_per_part", f"must be an integer in [1, 10000], got {self.trials_per_part!r}")
        if (self.parts_dir is None) == (not self.generate):
            raise InputError("give exactly one of --parts DIR and --generate FAMILY:N,...")
        for family, count in self.generate:
            if family not in FAMILIES:
                raise InputError(f"unknown family {family!r} in --generate; expected one of {', '.join(FAMILIES)}")
            if not is_integer_in(count, 1):
                raise SettingError("CollectSpec", "generate", f"needs a positive count for {family!r}, got {count!r}")
        if self.kind == "insertions" and self.estimate not in ("zero", "true"):
            path = Path(self.estimate)
            if not (path / "config.json").is_file() or not (path / "model.safetensors").is_file():
                raise bad(
                    "estimate",
                    f"{self.estimate!r}: expected zero, true or a GDN model directory (config.json, model.safetensors)",
                )
        if len(self.split) != 3 or any(not 0 <= f <= 1 for f in self.split) or abs(sum(self.split) - 1) > 1e-9:
            raise InputError(f"split fractions must be 3 numbers in [0, 1] summing to 1, got {self.split!r}")


def parse_generate(text: str) -> tuple[tuple[str, int], ...]:
    """``bracket:100,gear:50`` -> (("bracket", 100), ("gear", 50))."""
    out = []
    for item in text.split(","):
        family, sep, count = item.strip().partition(":")
        if not sep or not count.strip().isdigit():
            raise InputError(f"--generate must look like FAMILY:N,FAMILY:N (e.g. bracket:100,gear:100), got {text!r}")
        from asmgrasp import bounds

        bounds.PARTS.check(int(count), f"--generate {family.strip()}'s count")
        out.append((family.strip(), int(count)))
    names = [f for f, _ in out]
    twice = sorted({f for f in names if names.count(f) > 1})
    if twice:
        raise InputError(
            f"--generate names {', '.join(twice)} more than once ({text!r}); expected each family once, e.g. bracket:2 for two"
        )
    return tuple(out)
