"""Where the campaign runs from, what it runs, and what a permission case expects of this user."""

from __future__ import annotations

import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
VENV_BIN = ROOT / ".venv" / "bin"
ASMGRASP = str(VENV_BIN / "asmgrasp")
PYTHON = str(VENV_BIN / "python")
CASES = ROOT / "benchmarks" / "hostile_cases"
REPORT = ROOT / "docs" / "results" / "hostile.json"
IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
#: What a permission case (``"expect": "refuse-unless-root"``) expects: as root, chmod does not stop a read or a write.
PERM = "accept-or-refuse" if IS_ROOT else "refuse"
NO_PROGRESS = "--no-progress"
