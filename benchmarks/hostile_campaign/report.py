"""The campaign's report: every case's record and the counts of each classification."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

KEEP = 2000  # characters of stderr/stdout/body kept per case
CLASSES = ("hang", "traceback", "5xx", "destructive", "contract", "accepted", "refused", "ok")


def counts(records: list[dict[str, Any]]) -> dict[str, int]:
    out = {"cases": len(records), "cli": 0, "service": 0, **{k: 0 for k in CLASSES}}
    for r in records:
        out[r["kind"]] = out.get(r["kind"], 0) + 1
        out[r["classification"]] += 1
    return out


def write(path: Path, records: list[dict[str, Any]], meta: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    order = {r["id"]: i for i, r in enumerate(records)}
    recs = sorted(records, key=lambda r: order[r["id"]])
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"counts": counts(recs), **meta, "cases": recs}, indent=1, allow_nan=True) + "\n")
    os.replace(tmp, path)
