"""A directory of parts: generating many into it (argument checks first, then atomic writes) and
loading them back."""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from asmgrasp.config import from_overrides, load_toml
from asmgrasp.errors import ConfigError, InputError
from asmgrasp.parts.family import generate_part
from asmgrasp.parts.files import load_part, write_part
from asmgrasp.parts.part import Part, part_name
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
    """The family's config: defaults, overridden by a TOML file.

    The file holds either the family's options at top level, or tables named after families
    (``[gear]``, ...), not both; a file of tables must have one for ``family``.
    """
    fam = get_family(family)
    if config_path is None:
        return fam.config_type()
    name = str(config_path)
    data = load_toml(config_path)
    tables = sorted(k for k in data if k in FAMILIES)
    loose = sorted(k for k in data if k not in FAMILIES)
    if tables and loose:
        raise ConfigError(
            f"config file {name!r} mixes top-level options ({', '.join(loose)}) with family tables; put them under [{family}]"
        )
    if tables and family not in tables:
        raise ConfigError(f"config file {name!r} has no [{family}] table (it has [{'], ['.join(tables)}])")
    section = data[family] if tables else data
    if not isinstance(section, dict):
        raise ConfigError(f"config file {name!r}: [{family}] must be a table")
    return from_overrides(fam.config_type, section)


def ensure_writable_dir(out: str | Path, kind: str = "parts") -> Path:
    """Create ``out`` if needed as a directory of ``kind`` (:func:`asmgrasp.io.claim_output_dir`:
    new, empty, or one of that kind already) before anything is generated; the caller marks it
    (:func:`asmgrasp.io.mark_output_dir`) once it has written it."""
    from asmgrasp.io import claim_output_dir

    path = claim_output_dir(out, kind)
    try:
        path.mkdir(parents=True, exist_ok=True)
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
    family: str,
    count: int,
    seed: int,
    out: str | Path,
    start: int = 0,
    config: Any = None,
    progress: bool = True,
    force: bool = False,
) -> BatchSummary:
    """Generate parts ``start .. start + count - 1`` and write them to ``out``.

    All or nothing: parts are written to a hidden staging directory inside ``out`` and moved in
    only when every part of the batch has been generated; on any error (or interruption) the
    staging directory is removed, ``out`` is left as it was (and removed again if this call
    created it), and the error propagates.
    """
    fam = get_family(family)
    check_counts(count, seed, start)
    cfg = config if config is not None else fam.config_type()
    existed = Path(out).exists()
    path = ensure_writable_dir(out)
    staging = Path(tempfile.mkdtemp(prefix=".asmgrasp-staging-", dir=path))
    t0 = time.perf_counter()
    resamples = 0
    indices = range(start, start + count)
    try:
        for index in tqdm(indices, desc=f"{family} parts", unit="part", disable=not progress or None, leave=False):
            part = generate_part(fam, seed, index, cfg)
            write_part(part, staging)
            resamples += part.resamples
        _refuse_replacing(path, staging, family, indices, force)
        for index in indices:  # the JSON last: it marks a complete part
            name = part_name(family, index)
            for ext in ("stl", "xml", "json"):
                os.replace(staging / f"{name}.{ext}", path / f"{name}.{ext}")
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        if not existed:
            shutil.rmtree(path, ignore_errors=True)
        raise
    staging.rmdir()
    from asmgrasp.io import mark_output_dir

    mark_output_dir(path, "parts")
    return BatchSummary(family, path, start, count, resamples, time.perf_counter() - t0)


def _refuse_replacing(path: Path, staging: Path, family: str, indices: range, force: bool) -> None:
    """Refuse (unless ``force``) to replace parts in ``path`` that differ from the batch's of the
    same names (another seed or config): a rerun of the same batch replaces nothing new."""
    if force:
        return
    other = [
        part_name(family, i)
        for i in indices
        if (path / f"{part_name(family, i)}.json").exists()
        and (path / f"{part_name(family, i)}.json").read_bytes() != (staging / f"{part_name(family, i)}.json").read_bytes()
    ]
    if other:
        shown = ", ".join(other[:3]) + (f" and {len(other) - 3} more" if len(other) > 3 else "")
        raise InputError(
            f"{str(path)!r} already holds other parts of the same names ({shown}: another seed or config); "
            "give another --out, another --start, or --force to replace them"
        )


def load_dir(directory: str | Path) -> list[Part]:
    """All parts (``*.json`` with a ``pieces`` key and a family) in a directory, sorted by name."""
    path = Path(directory)
    if not path.is_dir():
        raise InputError(f"parts directory {str(path)!r} does not exist")
    files = sorted(p for p in path.glob("*.json") if p.stem.split("_")[0] in FAMILIES)
    if not files:
        raise InputError(f"no part files (<family>_<index>.json) in {str(path)!r}")
    return [load_part(p) for p in files]
