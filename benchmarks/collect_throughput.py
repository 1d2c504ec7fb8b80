"""Grasp-dataset collection throughput with 1 and with 2 worker processes.

Collects the same fixed dataset (``--parts`` parts per family generated under seed 77, ``--trials``
grasp trials each, default noise) into a fresh directory with 1 worker and with 2, timing the whole
command's work (part generation, compile, trials, writes; not interpreter start-up), checks that
both datasets are identical (their digests), and prints, last, one JSON line with
``records_per_s_1``, ``records_per_s_2``, ``scaling`` (target >= 1.8 on 2 cores),
``bytes_per_record`` (on disk, all files) and ``paper_scale_hours_2`` (520,000 trials at the
2-worker rate).
Run: ``.venv/bin/python benchmarks/collect_throughput.py [--parts 8 --trials 35]``.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def main() -> None:
    from asmgrasp.data.collect import CollectSpec, collect
    from asmgrasp.data.store import Dataset

    parser = common.parser(__doc__)
    common.add(parser, parts=(8, "parts per family"), trials=(35, "trials per part (the paper: 520,000 / 15,000 parts = 35)"))
    args = parser.parse_args()
    families = (("bracket", args.parts), ("gear", args.parts), ("shape", args.parts))
    spec = CollectSpec("grasps", seed=77, trials_per_part=args.trials, generate=families)
    root = Path(tempfile.mkdtemp(prefix="collect_bench_"))
    try:
        rates, digests, sizes = {}, {}, {}
        for workers in (1, 2):
            out = root / f"w{workers}"
            t0 = time.perf_counter()
            summary = collect(spec, out, workers=workers, progress=False)
            dt = time.perf_counter() - t0
            ds = Dataset(out)
            rates[workers] = summary.records / dt
            digests[workers] = ds.digest()
            sizes[workers] = ds.disk_bytes() / len(ds)
            print(f"{workers} worker(s): {summary.records} records in {dt:.1f} s = {rates[workers]:.1f} records/s", flush=True)
        if digests[1] != digests[2]:
            raise SystemExit("the 1- and 2-worker datasets differ")
        result = {
            "records": summary.records,
            "records_per_s_1": round(rates[1], 1),
            "records_per_s_2": round(rates[2], 1),
            "scaling": round(rates[2] / rates[1], 3),
            "bytes_per_record": round(sizes[2], 1),
            "paper_scale_hours_2": round(520_000 / rates[2] / 3600, 2),
            "identical": True,
        }
        common.emit(result)
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
