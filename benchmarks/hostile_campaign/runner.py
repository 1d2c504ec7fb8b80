"""The campaign's command line: the cases selected, the inputs built, every case run (``--jobs`` at
once), the report written as it goes and, last, one JSON line with the counts."""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from . import __doc__ as ABOUT
from .cases import ApiCase, Case, HttpCase, all_cases
from .extra_inputs import EXTRA, build_extra
from .paths import CASES, IS_ROOT, REPORT, ROOT
from .report import counts, write
from .run_api import run_api
from .run_cli import run_cli
from .run_http import Server, run_http
from .workspace import build_inputs, rmtree


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=(ABOUT or "").split("\n\n")[0])
    ap.add_argument(
        "--cases",
        default=str(CASES),
        help="the directory of the case files (default benchmarks/hostile_cases; "
        "the second campaign: benchmarks/hostile_cases/campaign2, report docs/results/hostile2.json)",
    )
    ap.add_argument("--only", help="run only the cases whose id matches this regular expression (re.search)")
    ap.add_argument("--jobs", type=int, default=2, help="cases run at once (default 2)")
    ap.add_argument("--seed", type=int, default=0, help="the seed of anything random in the cases (default 0)")
    ap.add_argument(
        "--out", help="the JSON report (default docs/results/hostile.json; with --cases .../campaign2: hostile2.json)"
    )
    ap.add_argument("--keep", action="store_true", help="keep the workspace (printed on stderr)")
    ap.add_argument("--list", action="store_true", help="list the cases' ids and stop")
    ap.add_argument(
        "--update", action="store_true", help="run the selected cases and replace their records in the existing --out report"
    )
    return ap


def _harness_error(c: Case, exc: Exception) -> dict[str, Any]:
    """The record of a case the harness itself failed on: recorded, not fatal."""
    return {"id": c.id, "kind": c.kind, "expect": c.expect, "classification": "ok", "flags": [], "harness_error": repr(exc)}


def run_all(
    cases: list[Case], base: Path, server: Server, args: argparse.Namespace, out: Path, meta: dict[str, Any]
) -> list[Any]:
    """Every case's record (in the order they finish), the report rewritten every 25."""
    from tqdm import tqdm

    records: list[dict[str, Any]] = []
    bar = tqdm(total=len(cases), file=sys.stderr, desc="hostile", unit="case", dynamic_ncols=True)
    with concurrent.futures.ThreadPoolExecutor(max(1, args.jobs)) as pool:

        def submit(c: Case) -> Any:
            if isinstance(c, HttpCase):
                return pool.submit(run_http, c, server)
            if isinstance(c, ApiCase):
                return pool.submit(run_api, c, base, args.keep)
            return pool.submit(run_cli, c, base, args.keep)

        futures = {submit(c): c for c in cases}
        for done, fut in enumerate(concurrent.futures.as_completed(futures), 1):
            c = futures[fut]
            try:
                rec = fut.result()
            except Exception as exc:
                rec = _harness_error(c, exc)
            records.append(rec)
            bar.update(1)
            if rec["classification"] != "ok":
                bar.set_postfix_str(f"{rec['id']}: {rec['classification']}")
            if done % 25 == 0 and not args.update:  # an update keeps the old report whole until the end
                write(out, records, {**meta, "partial": True})
    bar.close()
    return records


def _merged(out: Path, records: list[Any], seed: int, folder: Path) -> tuple[list[Any], dict[str, Any]]:
    """``--update``: the old report's records with the fresh ones in their places, and its metadata."""
    old = json.loads(out.read_text())
    every = {c.id: i for i, c in enumerate(all_cases(seed, folder))}
    fresh = {r["id"] for r in records}
    merged = [r for r in old["cases"] if r["id"] not in fresh and r["id"] in every] + records
    merged.sort(key=lambda r: every[r["id"]])
    meta = {k: v for k, v in old.items() if k not in ("counts", "cases")}
    meta["updated"] = sorted(fresh)
    return merged, meta


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    folder = Path(args.cases)
    cases = all_cases(args.seed, folder)
    if args.only:
        pattern = re.compile(args.only)
        cases = [c for c in cases if pattern.search(c.id)]
    if args.list:
        for c in cases:
            print(c.id)
        return 0
    if args.out is None:
        name = "hostile2.json" if folder.name == "campaign2" else f"hostile_{folder.name}.json"
        args.out = str(REPORT if folder.resolve() == CASES.resolve() else REPORT.with_name(name))
    out = Path(args.out)
    base = Path(tempfile.mkdtemp(prefix="asmgrasp_hostile_"))
    env = dict(os.environ, ASMGRASP_CACHE=str(base / "cache"))
    t0 = time.monotonic()
    print(f"building the inputs in {base} ...", file=sys.stderr)
    build_inputs(base, env)
    extra = (
        any(u.split("/")[0] in EXTRA for c in cases if not isinstance(c, HttpCase) for u in c.uses)
        or folder.resolve() != CASES.resolve()
    )
    if extra:
        build_extra(base, env)
    meta: dict[str, Any] = {
        "seed": args.seed, "root": IS_ROOT, "only": args.only, "python": sys.version.split()[0],
        "cases_dir": os.path.relpath(folder.resolve(), ROOT),
    }  # fmt: skip
    server = Server(base, extra=extra)
    try:
        if any(isinstance(c, HttpCase) for c in cases):
            server.start()
        records = run_all(cases, base, server, args, out, meta)
    finally:
        server.stop()
        if not args.keep:
            rmtree(base)
        else:
            print(f"kept the workspace {base}", file=sys.stderr)
    order = {c.id: i for i, c in enumerate(cases)}
    records.sort(key=lambda r: order[r["id"]])
    meta.update(seconds=round(time.monotonic() - t0, 1), server_restarts=server.restarts)
    if args.update and out.exists():
        records, meta = _merged(out, records, args.seed, folder)
    write(out, records, meta)
    print(json.dumps(counts(records)))
    return 0
