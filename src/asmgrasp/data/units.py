"""The units of a collection: one per part, each with its split and its seeds.

Everything a unit does follows from the dataset's spec and its number ``u`` alone (the part, the
grasps, every seed). Seeds: the grasps of unit ``u`` come from ``SeedSequence([seed, u, 1])``;
trial ``k`` runs with the seed ``SeedSequence([seed, u, 2, k])`` draws (see :func:`trial_seed`),
which the record keeps. Parts from ``--generate`` are part ``i`` of their family under the
dataset's seed; a part's split (train / val / test) follows from a hash of its identity, so a part
is in one split only, in every dataset made from it.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from asmgrasp.data.spec import CollectSpec
from asmgrasp.errors import SettingError


def trial_seed(seed: int, unit: int, k: int) -> int:
    """The seed of trial ``k`` of unit ``unit`` (63 bits, non-negative)."""
    return int(np.random.SeedSequence([seed, unit, 2, k]).generate_state(1, np.uint64)[0] >> np.uint64(1))


def _split_of(identity: str, fractions: Sequence[float]) -> int:
    u = int.from_bytes(hashlib.sha256(identity.encode()).digest()[:8], "little") / 2.0**64
    return 0 if u < fractions[0] else 1 if u < fractions[0] + fractions[1] else 2


def plan(spec: CollectSpec, warn: Callable[[str], None] = print) -> list[dict[str, Any]]:
    """The units (parts) of ``spec``; corrupt part files are reported through ``warn`` and skipped."""
    from asmgrasp.parts.files import load_part
    from asmgrasp.parts.part import part_name

    units: list[dict[str, Any]] = []
    if spec.generate:
        for family, count in spec.generate:
            for i in range(count):
                name = part_name(family, i)
                units.append({"family": family, "part_index": i, "name": name, "source": "generated", "digest": None})
    else:
        root = Path(spec.parts_dir or "")
        if not root.is_dir():
            raise SettingError("CollectSpec", "parts_dir", f"{str(root)!r} is not a directory")
        files = sorted(root.glob("*.json"))
        if not files:
            raise SettingError("CollectSpec", "parts_dir", f"{str(root)!r} holds no part files (*.json)")
        skipped: list[str] = []
        for i, f in enumerate(files):
            try:
                part = load_part(f)
            except Exception as exc:  # InputError, GeometryError, ...: report and skip
                skipped.append(f"skipping {f.name}: {exc}")
                continue
            data = f.read_bytes()
            units.append(
                {
                    "family": part.family,
                    "part_index": i,
                    "name": part.name,
                    "source": str(f.resolve()),
                    "digest": hashlib.sha256(data).hexdigest(),
                }
            )
        if not units:  # one line: what the first file was
            first = f" ({skipped[0].removeprefix('skipping ')})" if skipped else ""
            raise SettingError("CollectSpec", "parts_dir", f"{str(root)!r}: no readable part files{first}")
        for line in skipped:  # warned only when something is collected
            warn(line)
    for u, entry in enumerate(units):
        identity = f"{entry['family']}/{entry['name']}/{entry['digest'] or spec.seed}"
        entry["unit"] = u
        entry["split"] = _split_of(identity, spec.split)
    return units
