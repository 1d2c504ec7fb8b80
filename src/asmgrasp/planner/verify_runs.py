"""The verification's draws in threads (:mod:`asmgrasp.planner.verify`): insertions of several
grasps under one draw, of one grasp under several draws, and grasp trials alone, on a list of
simulators (one and its replicas, which give every trial the same result), MuJoCo stepping without
the GIL; and the CPU time they took on whichever threads ran them (:func:`metered`)."""

from __future__ import annotations

import contextvars
import os
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from typing import Any

import numpy as np

from asmgrasp.types import Displacement, Grasp, Pose


def insert_each(
    sims: list[Any], pairs: list[tuple[Grasp, Displacement | None]], seed: int, noise: Any, redraw: int, at: Pose | None
) -> list[Any]:
    """The insertion of each grasp of ``pairs`` (with its view's fallback, as :func:`insert_all`)
    under the one draw ``redraw``, on ``len(sims)`` simulators in threads, each taking the next
    grasp as soon as it is free (an insertion that seats takes ten times one that drops the part:
    waiting for a batch's slowest left the other simulators idle). The simulators are replicas, so
    which one runs a grasp does not change its outcome."""
    out: list[Any] = [None] * len(pairs)
    pending = iter(range(len(pairs)))
    lock = threading.Lock()

    def work(s: Any) -> None:
        while True:
            with lock:
                k = next(pending, None)
            if k is None:
                return
            g, fb = pairs[k]
            out[k] = insert_all([s], g, seed, noise, [redraw], at, fb)[0]

    for job in [_submit(work, s) for s in sims[: len(pairs)]]:
        job.result()
    return out


def insert_all(
    sims: list[Any], grasp: Grasp, seed: int, noise: Any, redraws: list[int], at: Pose | None, seen: Displacement | None = None
) -> list[Any]:
    """The insertions of ``grasp`` under each of ``redraws``, the k-th on ``sims[k]`` (in threads),
    each corrected by its true displacement, or with ``seen`` (the grasp's prediction) by its
    in-hand view (``seen`` where the view is refused)."""

    def one(s: Any, r: int) -> Any:
        if seen is None:
            return _timed(s.insert, grasp, "true", seed, noise, redraw=r, at=at)
        from asmgrasp.planner.observe import Observer

        view_seed = int(np.random.SeedSequence([seed, r, 0x0B5E]).generate_state(1)[0])
        return _timed(s.insert, grasp, Observer(s, s.part, seen, view_seed), seed, noise, redraw=r, at=at)

    if len(redraws) == 1:
        return [one(sims[0], redraws[0])]
    jobs = [_submit(one, s, r) for s, r in zip(sims, redraws, strict=False)]
    return [job.result() for job in jobs]


def grasp_all(sims: list[Any], grasp: Grasp, seed: int, noise: Any, redraws: list[int], at: Pose | None) -> list[Any]:
    """The grasp trials of ``grasp`` under each of ``redraws``, ``len(sims)`` at a time in threads:
    each the one its insertion would begin with (the insertion simulator's own trial)."""
    out: list[Any] = []
    for start in range(0, len(redraws), len(sims)):
        batch = redraws[start : start + len(sims)]
        jobs = [_submit(_timed, s.run, grasp, seed, noise, r, at) for s, r in zip(sims, batch, strict=False)]
        out += [job.result() for job in jobs]
    return out


class Meter:
    """The CPU seconds of a verification's trials (``cpu_s``), summed over the threads that ran them."""

    def __init__(self) -> None:
        self.cpu_s = 0.0
        self._lock = threading.Lock()

    def add(self, seconds: float) -> None:
        with self._lock:
            self.cpu_s += seconds


_METER: contextvars.ContextVar[Meter | None] = contextvars.ContextVar("asmgrasp_verify_meter", default=None)


@contextmanager
def metered() -> Iterator[Meter]:
    """A :class:`Meter` of the trials this thread's runners start until the block ends (its own
    per block: concurrent verifications on other threads keep theirs)."""
    meter = Meter()
    token = _METER.set(meter)
    try:
        yield meter
    finally:
        _METER.reset(token)


def _timed(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``fn``'s result; its CPU time (this thread's) added to the meter of the block it runs under."""
    t0 = time.thread_time()
    try:
        return fn(*args, **kwargs)
    finally:
        meter = _METER.get()
        if meter is not None:
            meter.add(time.thread_time() - t0)


def _submit(fn: Callable[..., Any], *args: Any) -> Future[Any]:
    """``fn(*args)`` on the verification's threads, under the caller's meter."""
    return threads().submit(contextvars.copy_context().run, fn, *args)


_POOL: ThreadPoolExecutor | None = None


def threads(initializer: Callable[[], None] | None = None) -> ThreadPoolExecutor:
    """The verification's worker threads (persistent; as many as the machine's cores, at least 2).
    ``initializer``: what each thread runs first (a service's niceness), where they are made now."""
    global _POOL
    if _POOL is None:
        _POOL = ThreadPoolExecutor(max(2, os.cpu_count() or 1), thread_name_prefix="asmgrasp-verify", initializer=initializer)
    return _POOL
