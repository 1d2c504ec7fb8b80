"""A long sweep of the file readers' fuzz tests (tests/test_fuzz_files.py).

The fuzz tests check one contract of the mesh, part-file and cell-file readers: any bytes load, or
are refused by an ``AsmgraspError`` naming the file; never another exception, a warning, a logged
traceback or a hang. CI runs a few hundred derandomized examples; this runs ``--sweep`` times as
many (``ASMGRASP_SWEEP``) in a pytest subprocess, and prints, last, one JSON line: the sweep, the
examples tried per reader (shrinking and replays included) with how many loaded, were refused and
broke the contract, the failing tests (each may hold several distinct bugs: ``distinct_failures``)
and the seconds.
Run: ``.venv/bin/python benchmarks/fuzz_files.py [--sweep 20]``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks import common

ROOT = Path(__file__).resolve().parents[1]
TESTS = "tests/test_fuzz_files.py"
READERS = ("mesh", "part", "cell")


def _failures(junit: Path) -> tuple[list[str], int]:
    """The failed (or erroring) tests' names and the distinct failures hypothesis reported in them."""
    if not junit.is_file():
        return [], 0
    failed: list[str] = []
    distinct = 0
    for case in ET.parse(junit).getroot().iter("testcase"):
        for bad in [*case.findall("failure"), *case.findall("error")]:
            failed.append(case.get("name", "?"))
            text = f"{bad.get('message', '')}\n{bad.text or ''}"
            found = re.search(r"Hypothesis found (\d+) distinct failures", text)
            distinct += int(found.group(1)) if found else 1
    return failed, distinct


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sweep", type=int, default=20, help="multiplies every fuzz test's example count (ASMGRASP_SWEEP)")
    parser.add_argument("--timeout", type=float, default=3 * 3600.0, help="seconds before the pytest run is stopped")
    parser.add_argument("-k", dest="select", default=None, help="only the tests pytest -k selects")
    args = parser.parse_args()
    if args.sweep < 1:
        parser.error(f"--sweep must be at least 1, got {args.sweep}")
    with tempfile.TemporaryDirectory(prefix="fuzz_files_") as tmp:
        stats_path, junit = Path(tmp) / "stats.json", Path(tmp) / "junit.xml"
        env = {**os.environ, "ASMGRASP_SWEEP": str(args.sweep), "ASMGRASP_FUZZ_STATS": str(stats_path)}
        env.setdefault("OMP_NUM_THREADS", "1")
        cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", TESTS, f"--junitxml={junit}"]
        cmd += ["-k", args.select] if args.select else []
        t0 = time.perf_counter()
        try:
            run = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=args.timeout, check=False)
            code, output = run.returncode, run.stdout + run.stderr
        except subprocess.TimeoutExpired as exc:
            partial = exc.stdout.decode(errors="replace") if isinstance(exc.stdout, bytes) else (exc.stdout or "")
            code, output = -1, f"{partial}\npytest ran past --timeout {args.timeout:g} s"
        seconds = time.perf_counter() - t0
        stats: dict[str, Any] = json.loads(stats_path.read_text()) if stats_path.is_file() else {}
        failed, distinct = _failures(junit)
    lines = output.rstrip().splitlines()
    print("\n".join(lines[-40:]), flush=True)  # pytest's summary (the failing examples, when some fail)
    result = {
        "sweep": args.sweep,
        "examples": {r: int(stats.get(r, {}).get("tried", 0)) for r in READERS},
        "outcomes": {r: {k: int(v) for k, v in sorted(stats.get(r, {}).items()) if k != "tried"} for r in READERS},
        "failures": len(failed),
        "distinct_failures": distinct,
        "failed_tests": failed,
        "pytest_exit": code,
        "seconds": round(seconds, 1),
    }
    common.emit(result)
    return 0 if code == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
