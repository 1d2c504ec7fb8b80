"""A campaign of hostile but realistic bad inputs against the command line and the planning service.

Its cases are the data files of ``benchmarks/hostile_cases/``; the runner is the package
:mod:`benchmarks.hostile_campaign` (what each case is, how it is judged, the report). Writes every
record and the counts to ``--out`` (default docs/results/hostile.json) and prints, last, one JSON
line with the counts.

    .venv/bin/python benchmarks/hostile.py [--only REGEX] [--jobs 2] [--list]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # as a script: benchmarks.*

from benchmarks.hostile_campaign.runner import main

if __name__ == "__main__":
    sys.exit(main())
