"""Process pools for the stages that fan out over parts (collection, evaluation).

Workers ignore Ctrl-C (the parent handles it), die with their parent (no orphan goes on writing),
run one thread each, and are forked unless PyTorch is loaded in the parent (then spawned).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from typing import Any


def init_worker() -> None:
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the command line's handler: the pool stops workers so
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def pool_context() -> Any:
    """Fork (fast) unless PyTorch is loaded here: a forked child of a process that has run torch's
    thread pool can hang in its first parallel operation, so then workers are spawned."""
    import multiprocessing as mp

    return mp.get_context("spawn" if "torch" in sys.modules else "fork")


def die_with_parent() -> None:
    """On Linux, have the kernel kill this worker when the parent dies (even by SIGKILL), so that no
    orphan goes on writing a unit that the resumed collection writes too."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    # a parent killed while this worker was still starting (a spawned one imports for seconds)
    # sent no signal: the kernel only signals deaths after the request; then leave at once
    import multiprocessing as mp

    parent = mp.parent_process()
    if parent is not None and os.getppid() != parent.pid:
        os._exit(1)
