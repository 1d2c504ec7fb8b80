"""Generation speed: parts of each family per second on one core, files included.

Issue 2 asks for 1000 parts of each family in well under a minute on one core. This generates
``--count`` parts per family into a temporary directory (validation and all three files per part)
and prints, last, one JSON line: per family the seconds, parts per second, resampled drafts and
pieces per part, and ``budget_ratio`` = seconds / 60 per 1000 parts (below 1 meets the target).
Run: ``.venv/bin/python benchmarks/parts_throughput.py [--count 1000]``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from asmgrasp.parts import FAMILIES, generate_part, write_part

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common


def main() -> None:
    parser = common.parser(__doc__)
    parser.add_argument("--count", type=int, default=1000)
    common.add(parser, seed=0)
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    result: dict[str, object] = {"count": args.count, "seed": args.seed}
    with tempfile.TemporaryDirectory() as tmp:
        for name, family in FAMILIES.items():
            out = Path(tmp) / name
            out.mkdir()
            t0 = time.perf_counter()
            resamples = pieces = 0
            for i in range(args.count):
                part = generate_part(family, args.seed, i)
                write_part(part, out)
                resamples += part.resamples
                pieces += len(part.pieces)
            seconds = time.perf_counter() - t0
            result[name] = {
                "seconds": round(seconds, 3),
                "parts_per_s": round(args.count / seconds, 1),
                "ms_per_part": round(1e3 * seconds / args.count, 3),
                "resamples_per_part": round(resamples / args.count, 3),
                "pieces_per_part": round(pieces / args.count, 2),
                "budget_ratio": round(seconds / 60.0 * 1000 / args.count, 4),
            }
            print(f"{name}: {seconds:.2f} s for {args.count} parts", flush=True)
    common.emit(result)


if __name__ == "__main__":
    main()
