"""Generating many parts into a directory: argument checks first, then atomic writes."""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from asmgrasp.config import from_overrides, load_toml
from asmgrasp.errors import ConfigError, InputError
from asmgrasp.parts.family import generate_part
from asmgrasp.parts.part import Part, load_part, write_part
from asmgrasp.parts.registry import FAMILIES, get_family


@dataclass(frozen=True)
class BatchSummary:
    family: str
    out: Path
    start: int
    count: int
    resamples: int
    seconds: float

    def line(self) -> str:
        first, last = f"{self.family}_{self.start:05d}", f"{self.family}_{self.start + self.count - 1:05d}"
        return (
            f"wrote {self.count} {self.family} part(s) {first}..{last} to {self.out} in {self.seconds:.1f} s "
            f"({self.resamples} invalid draft(s) resampled)"
        )


def family_config(family: str, config_path: str | Path | None) -> Any:
    """The family's config: defaults, overridden by a TOML file (a ``[family]`` table or top-level keys)."""
    fam = get_family(family)
    if config_path is None:
        return fam.config_type()
    data = load_toml(config_path)
    section = data.get(family, {k: v for k, v in data.items() if k not in FAMILIES})
    if not isinstance(section, dict):
        raise ConfigError(f"config file {str(config_path)!r}: [{family}] must be a table")
    return from_overrides(fam.config_type, section)


def ensure_writable_dir(out: str | Path) -> Path:
    """Create ``out`` if needed and prove it writable, before anything is generated."""
    path = Path(out)
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".asmgrasp-probe-", dir=path)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"output directory {str(path)!r} is not writable: {exc.strerror or exc}") from None
    return path


def check_counts(count: int, seed: int, start: int) -> None:
    if count < 1:
        raise InputError(f"--count must be at least 1, got {count}")
    if seed < 0:
        raise InputError(f"--seed must be a non-negative integer, got {seed}")
    if start < 0:
        raise InputError(f"--start must be a non-negative integer, got {start}")
    if start + count > 100_000:
        raise InputError(f"part indices must stay below 100000 (5-digit names), got {start}..{start + count - 1}")


def generate_to_dir(
    family: str, count: int, seed: int, out: str | Path, start: int = 0, config: Any = None, progress: bool = True
) -> BatchSummary:
    """Generate parts ``start .. start + count - 1`` and write them to ``out``."""
    fam = get_family(family)
    check_counts(count, seed, start)
    cfg = config if config is not None else fam.config_type()
    path = ensure_writable_dir(out)
    t0 = time.perf_counter()
    resamples = 0
    for index in tqdm(
        range(start, start + count), desc=f"{family} parts", unit="part", disable=not progress or None, leave=False
    ):
        part = generate_part(fam, seed, index, cfg)
        write_part(part, path)
        resamples += part.resamples
    return BatchSummary(family, path, start, count, resamples, time.perf_counter() - t0)


def load_dir(directory: str | Path) -> list[Part]:
    """All parts (``*.json`` with a ``pieces`` key and a family) in a directory, sorted by name."""
    path = Path(directory)
    if not path.is_dir():
        raise InputError(f"parts directory {str(path)!r} does not exist")
    files = sorted(p for p in path.glob("*.json") if p.stem.split("_")[0] in FAMILIES)
    if not files:
        raise InputError(f"no part files (<family>_<index>.json) in {str(path)!r}")
    return [load_part(p) for p in files]
