"""The dataset on disk: creation, lock-free unit writes, completion markers, lazy reading, digest.

See :mod:`asmgrasp.data.schema` for the layout. Many workers write one dataset at once, each only
the chunk files of its own units; a unit's marker is written after its records, so a unit killed
half-way is simply written again on resume.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from numpy.typing import NDArray

from asmgrasp.data import schema
from asmgrasp.errors import InputError
from asmgrasp.io import write_atomic


def _marker(path: Path, unit: int) -> Path:
    return path / "done" / f"u{unit:07d}"


def create(path: Path, spec: dict[str, Any], units: list[dict[str, Any]], per_unit: int, pixels: int) -> None:
    """Create an empty dataset at ``path`` (atomically: built beside it, then renamed into place)."""
    kind = spec["kind"]
    n = len(units) * per_unit
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        root = zarr.open_group(tmp, mode="w")
        root.attrs["format"] = schema.FORMAT
        root.attrs["schema_version"] = schema.SCHEMA_VERSION
        root.attrs["spec"] = spec
        root.attrs["per_unit"] = per_unit
        root.attrs["units"] = len(units)
        root.attrs["columns"] = {k: list(v) for k, v in schema.columns(kind).items()}
        widths = schema.table_widths(kind)
        chunk = max(1, per_unit)
        root.create_array("depth", shape=(n, pixels, pixels), chunks=(chunk, pixels, pixels), dtype="float32", fill_value=0.0)
        root.create_array("real", shape=(n, widths["real"]), chunks=(chunk, widths["real"]), dtype="float64", fill_value=0.0)
        root.create_array("int", shape=(n, widths["int"]), chunks=(chunk, widths["int"]), dtype="int64", fill_value=0)
        (tmp / "done").mkdir()
        write_atomic(tmp / "units.json", json.dumps(units, indent=1).encode())
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def extend(path: Path, spec: dict[str, Any], units: list[dict[str, Any]]) -> None:
    """Grow the dataset to ``units`` (the old ones first, unchanged) and store the wider spec. Not
    to be run while workers write: the arrays' metadata changes."""
    root: Any = zarr.open_group(Path(path), mode="r+")
    per = int(root.attrs["per_unit"])
    n = len(units) * per
    for name in ("depth", "real", "int"):
        arr = root[name]
        arr.resize((n, *arr.shape[1:]))
    write_atomic(Path(path) / "units.json", json.dumps(units, indent=1).encode())
    root.attrs["units"] = len(units)
    root.attrs["spec"] = spec


#: The arrays of a dataset; unit u's records are chunk u of each.
ARRAYS = ("depth", "real", "int")


def unit_files(root: Any, unit: int) -> dict[str, str]:
    """The chunk files (relative to the dataset) that hold unit ``unit``'s records."""
    out = {}
    for name in ARRAYS:
        arr = root[name]
        key = arr.metadata.chunk_key_encoding.encode_chunk_key((unit,) + (0,) * (arr.ndim - 1))
        out[name] = f"{name}/{key}"
    return out


def write_unit(path: Path, unit: int, depth: NDArray[np.float32], real: NDArray[np.float64], ints: NDArray[np.int64]) -> None:
    """Write one unit's records into its own chunks, then mark the unit complete with the size and
    SHA-256 of each of its chunk files (what :func:`damaged_units` checks)."""
    root: Any = zarr.open_group(Path(path), mode="r+")
    per = int(root.attrs["per_unit"])
    if len(depth) != per or len(real) != per or len(ints) != per:
        raise ValueError(f"a unit holds {per} records, got {len(depth)}, {len(real)}, {len(ints)}")
    lo, hi = unit * per, (unit + 1) * per
    root["depth"][lo:hi] = depth
    root["real"][lo:hi] = real
    root["int"][lo:hi] = ints
    files = {}
    for rel in unit_files(root, unit).values():
        f = Path(path) / rel
        data = f.read_bytes() if f.is_file() else None  # an all-zero chunk is not written: it reads as zeros
        files[rel] = None if data is None else [len(data), hashlib.sha256(data).hexdigest()]
    marker = {"format": 2, "unit": unit, "records": per, "files": files}
    write_atomic(_marker(Path(path), unit), (json.dumps(marker) + "\n").encode())


def done_units(path: Path) -> set[int]:
    """The units whose completion marker exists (see :func:`damaged_units` for whether their chunks are intact)."""
    d = Path(path) / "done"
    if not d.is_dir():
        return set()
    return {int(p.name[1:]) for p in d.iterdir() if p.name.startswith("u") and p.name[1:].isdigit()}


def damaged_units(path: Path, units: set[int] | None = None, deep: bool = False) -> dict[int, str]:
    """Complete units whose chunk files are not as their marker recorded them, and what is wrong:
    a file missing or of another size (always checked: a stat per file), or, with ``deep``, bytes
    whose SHA-256 differs (reads every chunk). Markers of datasets written before checksums
    (``done``) cannot be checked and pass."""
    path = Path(path)
    out: dict[int, str] = {}
    for unit in sorted(done_units(path) if units is None else units):
        try:
            raw = _marker(path, unit).read_bytes()
        except OSError:
            out[unit] = "its completion marker cannot be read"
            continue
        if raw.strip() == b"done":
            continue  # a marker of the first format ("done"): nothing recorded to check
        try:
            marker = json.loads(raw)
        except (ValueError, RecursionError):
            marker = None
        if not isinstance(marker, dict) or not isinstance(marker.get("files"), dict):
            out[unit] = "its completion marker is damaged"
            continue
        for rel, want in marker["files"].items():
            f = path / rel
            if want is None:
                if f.exists():
                    out[unit] = f"{rel} exists but the unit wrote none"
                continue
            if not f.is_file():
                out[unit] = f"{rel} is missing"
                break
            size = f.stat().st_size
            if size != want[0]:
                out[unit] = f"{rel} is {size} bytes, {want[0]} were written"
                break
            if deep and hashlib.sha256(f.read_bytes()).hexdigest() != want[1]:
                out[unit] = f"{rel} has other bytes than were written (SHA-256 differs)"
                break
    return out


def forget_units(path: Path, units: set[int] | dict[int, str]) -> None:
    """Remove the completion markers of ``units``, so that the next collection redoes them."""
    for unit in units:
        _marker(Path(path), unit).unlink(missing_ok=True)


def _check_units(path: Path, table: list[dict[str, Any]]) -> None:
    """Each unit of units.json: its number, a known family, a part index and a split (0 train, 1 val, 2 test)."""
    from asmgrasp.parts.registry import FAMILIES

    for k, u in enumerate(table):
        bad = (
            (u.get("unit", k) != k and "unit")
            or (u.get("family") not in FAMILIES and "family")
            or (not (isinstance(u.get("part_index", 0), int) and 0 <= u.get("part_index", 0) < 10**6) and "part_index")
            or (u.get("split", 0) not in (0, 1, 2) and "split")
        )
        if bad:
            raise InputError(
                f"dataset {str(path)!r}: unit {k} of its units.json has {bad} {u.get(bad)!r}; expected what collect writes "
                "(unit = its position, a known family, part_index >= 0, split 0/1/2)"
            )


def _check_spec(path: Path, spec: dict[str, Any]) -> None:
    """The collection's spec in zarr.json: a seed, trials per part and the split fractions as collect writes them."""
    import math

    seed, trials, split = spec.get("seed"), spec.get("trials_per_part"), spec.get("split")
    ok = isinstance(seed, int) and not isinstance(seed, bool) and seed >= 0
    ok = ok and isinstance(trials, int) and not isinstance(trials, bool) and trials >= 1
    ok = ok and isinstance(split, list) and len(split) == 3
    ok = ok and all(isinstance(v, int | float) and math.isfinite(v) and 0 <= v <= 1 for v in split)  # type: ignore[union-attr]
    if not ok:
        raise InputError(
            f"dataset {str(path)!r}: its zarr.json spec has seed {seed!r}, trials_per_part {trials!r}, split {split!r}; "
            "expected a seed >= 0, trials >= 1 and three fractions in [0, 1]"
        )


class Dataset:
    """A dataset opened for reading (lazily: nothing is loaded until asked for)."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        if not (self.path / "zarr.json").is_file():
            raise InputError(f"{str(self.path)!r} is not a dataset (no zarr.json); expected a directory made by asmgrasp collect")
        try:
            self.root: Any = zarr.open_group(self.path, mode="r")
            attrs: dict[str, Any] = dict(self.root.attrs)
        except Exception as exc:  # a damaged group
            raise InputError(f"cannot open dataset {str(self.path)!r}: {exc}") from None
        if attrs.get("format") != schema.FORMAT:
            raise InputError(f"{str(self.path)!r} is not an asmgrasp dataset (format {attrs.get('format')!r})")
        version = attrs.get("schema_version")
        if version != schema.SCHEMA_VERSION:
            raise InputError(
                f"dataset {str(self.path)!r} has schema version {version!r}; this asmgrasp reads version {schema.SCHEMA_VERSION}"
            )
        try:
            self.spec: dict[str, Any] = dict(attrs["spec"])
            self.kind: str = str(self.spec["kind"])
            self.per_unit = int(attrs["per_unit"])
            self.units = int(attrs["units"])
            self.columns = {str(k): tuple(v) for k, v in dict(attrs["columns"]).items()}
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise InputError(
                f"dataset {str(self.path)!r}: its zarr.json lacks or garbles {exc}; expected a dataset of asmgrasp collect"
            ) from None
        if self.kind not in ("grasps", "insertions") or self.per_unit < 1 or self.units < 0:
            raise InputError(f"dataset {str(self.path)!r}: its zarr.json describes no dataset (kind {self.kind!r})")
        if self.columns != {k: v for k, v in schema.columns(self.kind).items()}:
            raise InputError(f"dataset {str(self.path)!r} has columns this asmgrasp does not know (schema mismatch)")
        try:
            table = json.loads((self.path / "units.json").read_bytes())
            ok = isinstance(table, list) and len(table) == self.units
            ok = ok and all(isinstance(u, dict) and isinstance(u.get("name"), str) for u in table)
        except (OSError, ValueError, RecursionError):
            ok = False
        if not ok:
            raise InputError(f"dataset {str(self.path)!r}: its units.json is missing or damaged; expected its {self.units} units")
        _check_units(self.path, table)
        _check_spec(self.path, self.spec)
        arrays: dict[str, Any] = {}
        for name in ("depth", "real", "int"):
            try:
                arrays[name] = self.root[name]
            except Exception:  # zarr raises KeyError for a deleted array, others for a damaged one
                raise InputError(
                    f"dataset {str(self.path)!r}: its array {name!r} is missing or damaged; collect it again into a new directory"
                ) from None
        rows = self.units * self.per_unit
        for name, arr in arrays.items():
            try:
                pixels = self.spec["sim"]["depth"]["pixels"]
            except (KeyError, TypeError):
                pixels = None
            square = len(arr.shape) == 3 and arr.shape[1] == arr.shape[2] and (pixels is None or arr.shape[1] == pixels)
            if len(arr.shape) < 2 or arr.shape[0] != rows or (name == "depth" and not square):
                raise InputError(
                    f"dataset {str(self.path)!r}: its array {name!r} has shape {tuple(arr.shape)}; expected {rows} records "
                    f"({self.units} units of {self.per_unit})" + (", each a square image" if name == "depth" else "")
                )
        self.depth: Any = arrays["depth"]
        self.real: Any = arrays["real"]
        self.int: Any = arrays["int"]

    def __len__(self) -> int:
        return self.units * self.per_unit

    @property
    def complete(self) -> bool:
        """Every unit marked done and none of their chunk files missing or resized."""
        return len(done_units(self.path)) == self.units and not damaged_units(self.path)

    def damaged(self, deep: bool = False) -> dict[int, str]:
        """:func:`damaged_units` of this dataset, and completion markers of units it does not have."""
        out = damaged_units(self.path, {u for u in done_units(self.path) if u < self.units}, deep=deep)
        for unit in sorted(u for u in done_units(self.path) if u >= self.units):
            out[unit] = f"a completion marker of unit {unit}, which the dataset (of {self.units} units) does not have"
        return out

    def describe_damage(self, damage: dict[int, str], limit: int = 3) -> str:
        """One line naming the damaged units, their parts, and how to mend them."""
        table = self.unit_table()
        items = []
        for unit, why in list(sorted(damage.items()))[:limit]:
            name = table[unit]["name"] if 0 <= unit < len(table) else "?"
            items.append(f"unit {unit} (part {name}): {why}")
        more = f" and {len(damage) - limit} more" if len(damage) > limit else ""
        return (
            f"dataset {str(self.path)!r} has {len(damage)} damaged unit(s): {'; '.join(items)}{more}; "
            "run the same asmgrasp collect command again to redo them"
        )

    def _read(self, arr: Any, index: Any) -> NDArray[Any]:
        """``arr[index]``; a chunk that cannot be decoded names its unit and part."""
        try:
            return np.asarray(arr[index])
        except Exception as exc:  # a truncated or corrupted chunk: the codec's error, whatever kind
            rows = np.arange(len(self))[index[0] if isinstance(index, tuple) else index]
            units = sorted({int(r) // self.per_unit for r in np.atleast_1d(rows)})
            bad = {}
            for u in units:
                try:
                    np.asarray(arr[u * self.per_unit : (u + 1) * self.per_unit])
                except Exception as err:
                    bad[u] = f"its chunk of {arr.basename!r} cannot be read ({type(err).__name__}: {str(err)[:80]})"
                    break
            if not bad:
                raise InputError(f"dataset {str(self.path)!r}: cannot read {arr.basename!r}: {exc}") from None
            raise InputError(self.describe_damage(bad)) from None

    def unit_table(self) -> list[dict[str, Any]]:
        return list(json.loads((self.path / "units.json").read_text()))

    def field(self, name: str, index: Any = slice(None)) -> NDArray[Any]:
        """One field for the records ``index`` (a slice or an index array)."""
        if name == "depth":
            return self._read(self.depth, index)
        try:
            table, start, width = self.columns[name]
        except KeyError:
            raise InputError(f"unknown field {name!r}; expected depth or one of {', '.join(self.columns)}") from None
        arr = self.real if table == "real" else self.int
        values = self._read(arr, (index, slice(start, start + width)))
        return values[..., 0] if width == 1 else values

    def record(self, i: int) -> dict[str, Any]:
        """Record ``i`` as a dict of its fields."""
        if not 0 <= i < len(self):
            raise InputError(f"record {i} is out of range: the dataset has {len(self)}")
        out = {name: self.field(name, slice(i, i + 1))[0] for name in self.columns}
        out["depth"] = self._read(self.depth, i)
        return out

    def blocks(
        self, units_per_block: int = 64
    ) -> Iterator[tuple[int, NDArray[np.float32], NDArray[np.float64], NDArray[np.int64]]]:
        """The raw tables in canonical order, a few units at a time: (first record, depth, real, int)."""
        step = units_per_block * self.per_unit
        for lo in range(0, len(self), step):
            hi = min(len(self), lo + step)
            rows = slice(lo, hi)
            yield lo, self._read(self.depth, rows), self._read(self.real, rows), self._read(self.int, rows)

    def digest(self) -> str:
        """SHA-256 over every record's content in canonical order (depth, real, int; little-endian),
        independent of chunking, backend and worker count."""
        h = hashlib.sha256()
        for _, depth, real, ints in self.blocks():
            n = len(depth)
            rows = np.concatenate(
                [
                    depth.astype("<f4").reshape(n, -1).view(np.uint8),
                    real.astype("<f8").view(np.uint8).reshape(n, -1),
                    ints.astype("<i8").view(np.uint8).reshape(n, -1),
                ],
                axis=1,
            )
            h.update(np.ascontiguousarray(rows).tobytes())
        return h.hexdigest()

    def disk_bytes(self) -> int:
        return sum(p.stat().st_size for p in self.path.rglob("*") if p.is_file())


def open_dataset(path: Path | str) -> Dataset:
    return Dataset(path)
