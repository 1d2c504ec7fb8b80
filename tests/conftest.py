from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

# Geometry generation takes milliseconds, not microseconds: no per-example deadline.
# derandomize: every run (CI included) tries the same examples, so a failure is reproducible
settings.register_profile("default", deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
settings.load_profile("default")

#: Multiplies every property test's example count: ASMGRASP_SWEEP=25 pytest tests/test_parts.py
#: is a long sweep for rare geometry failures (CI runs 1).
SWEEP = int(os.environ.get("ASMGRASP_SWEEP", "1"))


def examples(n: int) -> int:
    return n * SWEEP
