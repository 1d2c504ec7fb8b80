"""Helpers for dataclass configs: range checks on construction and overrides from a TOML file.

Configs are frozen dataclasses whose defaults run on a laptop; each checks itself in
``__post_init__`` with these helpers, so a bad value fails at once with a message naming it.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any, TypeVar

from asmgrasp.errors import ConfigError

T = TypeVar("T")


def _finite(value: float) -> bool:
    try:
        return math.isfinite(value) and abs(value) < 1e300
    except OverflowError:  # an integer too large for a float
        return False


def is_integer_in(value: object, lower: float = 1, upper: float = math.inf) -> bool:
    """Whether ``value`` is an int (not a bool, which Python counts as one) in [lower, upper]: the
    test every count, seed and index setting makes before its own message."""
    return isinstance(value, int) and not isinstance(value, bool) and lower <= value <= upper


def check_range(
    owner: str, name: str, value: object, lower: float, upper: float, *, integer: bool = False
) -> tuple[float, float]:
    """Check that ``value`` is a (min, max) pair with lower <= min <= max <= upper."""
    kind = "integers" if integer else "numbers"
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise ConfigError(f"{owner}.{name} must be a [min, max] pair of {kind}, got {value!r}")
    lo, hi = value
    for v in (lo, hi):
        ok = isinstance(v, int) if integer else isinstance(v, (int, float))
        if isinstance(v, bool) or not ok or not _finite(v):
            raise ConfigError(f"{owner}.{name} must be a [min, max] pair of {kind}, got {value!r}")
    if not lower <= lo <= hi <= upper:
        raise ConfigError(f"{owner}.{name} = [{lo}, {hi}] is out of range: expected {lower} <= min <= max <= {upper}")
    return float(lo), float(hi)


def check_value(owner: str, name: str, value: object, lower: float, upper: float) -> float:
    """Check that ``value`` is a finite number in [lower, upper]."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not _finite(value):
        raise ConfigError(f"{owner}.{name} must be a number, got {value!r}")
    if not lower <= value <= upper:
        raise ConfigError(f"{owner}.{name} = {value} is out of range: expected {lower} <= value <= {upper}")
    return float(value)


def from_overrides(cls: type[T], overrides: dict[str, Any]) -> T:
    """Build config ``cls`` from its defaults and ``overrides`` (unknown keys are an error)."""
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ConfigError(f"{cls.__name__} has no option {unknown[0]!r}; expected one of {sorted(names)}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    try:
        return cls(**values)
    except TypeError as exc:
        raise ConfigError(f"{cls.__name__}: {exc}") from None


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML config file."""
    from asmgrasp.io import check_regular_file

    p = check_regular_file(path, "config file")
    try:
        if p.is_file() and p.stat().st_size > 1 << 20:
            raise ConfigError(f"config file {str(p)!r} is over 1 MiB; a config is a few lines of TOML")
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"config file {str(p)!r} does not exist") from None
    except OSError as exc:
        raise ConfigError(f"config file {str(p)!r} cannot be read: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"config file {str(p)!r} is not valid TOML: {exc}") from None


def setting(default: Any = dataclasses.MISSING, help: str = "", choices: Any = None) -> Any:
    """A config dataclass field with its help text: what the command line shows for the option
    made from it (:func:`asmgrasp.cli.base.setting_arguments`), so the default and the help are
    written once, beside the setting. ``choices``: a function naming the values it takes now (a
    registry's entries, read when the option is made, so an entry registered later is listed)."""
    metadata = {"help": help} if choices is None else {"help": help, "choices": choices}
    return dataclasses.field(default=default, metadata=metadata)
