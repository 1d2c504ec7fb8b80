"""The service's bounded work queue: a few requests computing at once, a few waiting, the rest
refused at once with 503 and an honest ``Retry-After``.

Every request that computes (reading a mesh, a plan, a verification, a simulated trial, a
generated part, a user's assembly) takes a slot for its computing with its estimated cost
(seconds of one core: :mod:`asmgrasp.service.budget`). At most ``max_in_flight`` hold a slot
(about the number of cores: each computes on one thread of the service's pool); at most
``max_waiting`` more wait for one, first come first served. A request is refused (:class:`Busy`,
503) without waiting when

* every place is taken: ``max_in_flight`` computing and ``max_waiting`` waiting; or
* it is heavy (predicted to take more than :data:`HEAVY_SHARE` of the budget) and all slots but
  one (where there are two or more) are held or awaited by heavy requests already: short requests
  always have a slot of their own, and never wait behind a queue of long ones; or
* it would not be answered within the budget (``budget_s``, wall clock, from its admission):
  its predicted start (the work ahead of it laid on the slots as they free, first come first
  served) plus its own cost passes the budget. An idle queue admits any request (its own cost
  alone is :mod:`asmgrasp.service.budget`'s to refuse, with a 4xx).

A request that waits past the point where it could still finish within its budget (the work ahead
took longer than predicted) leaves with a 503 too, so that a waiting request is answered within its
budget either way. ``Retry-After`` (whole seconds, at least 1) is the predicted time until what
refused it has passed: a waiting place frees (the first waiting request starts), the first heavy
request ends, or enough of the work ahead is done for the request to fit in its budget.

Predictions scale each estimate by ``slowdown``: how much longer than estimated the recent
requests took (their wall time over their estimate, a moving average, within [0.25, 8]): a machine
busier or slower than the calibration's makes the wait longer, honestly. Cheap routes (``/health``,
``/cells``, ``/models``, the page and its files) take no slot and never wait here.
"""

from __future__ import annotations

import heapq
import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from typing import Any

from asmgrasp import bounds

#: A job predicted to take more than this share of the budget is heavy: heavy jobs hold at most all
#: slots but one (where there are two or more), so that a flood of long verifications never makes
#: a short plan wait for one of them.
HEAVY_SHARE = 0.125
#: How much of a job's own ratio of wall time to estimate moves ``slowdown``.
SLOWDOWN_WEIGHT = 0.2
#: Jobs estimated shorter than this (s) leave ``slowdown`` alone: their wall time is mostly overhead.
MEASURED_COST_S = 0.05
#: ``slowdown``'s range: an estimate is not trusted to be more than 4x too high or 8x too low.
SLOWDOWN = (0.25, 8.0)


#: The niceness the computing threads run at (Linux: per thread), above the event loop's 0.
COMPUTING_NICE = 10


def computing_thread() -> None:
    """Start of a thread that computes (the service's pool's initializer): on Linux it runs at
    niceness :data:`COMPUTING_NICE`, so that on a busy CPU the event loop (``/health``, the
    refusals) runs first; elsewhere, or where it may not, as it is."""
    import os

    with suppress(AttributeError, OSError):
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), COMPUTING_NICE)


class Busy(Exception):
    """The queue cannot take a request now: 503, with ``retry_after_s`` as the ``Retry-After`` header."""

    def __init__(self, message: str, retry_after_s: float) -> None:
        super().__init__(message)
        self.message = message
        self.retry_after_s = whole_seconds(retry_after_s)


def whole_seconds(seconds: float) -> int:
    """``Retry-After``'s value for a wait of ``seconds``: whole seconds, rounded up, at least 1."""
    return max(1, math.ceil(seconds))


class _Job:
    """A request's place in the queue (what :meth:`WorkQueue.slot` yields, for :meth:`WorkQueue.spare`)."""

    __slots__ = ("admitted", "borrowed", "cost_s", "heavy", "started")

    def __init__(self, cost_s: float, admitted: float, heavy: bool) -> None:
        self.cost_s, self.admitted, self.heavy = cost_s, admitted, heavy
        self.started: float | None = None
        self.borrowed = False  # it computed on lent slots too: its wall time says nothing of one core's


class WorkQueue:
    """At most ``max_in_flight`` computing, ``max_waiting`` waiting, each answered within ``budget_s``
    (see the module docstring). Thread-safe; ``clock``: seconds, monotonic (a test's own)."""

    def __init__(
        self, max_in_flight: int, max_waiting: int, budget_s: float, clock: Callable[[], float] = time.monotonic
    ) -> None:
        bounds.SERVICE_IN_FLIGHT.check(max_in_flight, "max_in_flight")
        bounds.SERVICE_WAITING.check(max_waiting, "max_waiting")
        bounds.SERVICE_BUDGET.check(budget_s, "budget_s")
        self.max_in_flight, self.max_waiting, self.budget_s = max_in_flight, max_waiting, float(budget_s)
        self.heavy_slots = max(1, max_in_flight - 1)
        self.clock = clock
        self.slowdown = 1.0
        self.refused = 0
        self.served = 0
        self.lent = 0  # slots lent to requests that held one (:meth:`spare`)
        self._running: list[_Job] = []
        self._waiting: deque[_Job] = deque()
        self._cond = threading.Condition()

    def status(self) -> dict[str, Any]:
        """What ``/health`` says of the queue."""
        with self._cond:
            return {
                "in_flight": len(self._running),
                "waiting": len(self._waiting),
                "heavy": sum(j.heavy for j in (*self._running, *self._waiting)),
                "max_in_flight": self.max_in_flight,
                "max_waiting": self.max_waiting,
                "budget_s": self.budget_s,
                "slowdown": round(self.slowdown, 3),
                "served": self.served,
                "refused": self.refused,
                "lent": self.lent,
            }

    @contextmanager
    def spare(self, job: _Job, most: int) -> Iterator[int]:
        """Up to ``most`` more slots for ``job``, a request computing in its slot (a verification's
        simulators in threads): those no request holds or waits for now, held until the block ends;
        how many. None are lent while anything waits (the waiting come first). Each lent slot is
        predicted busy as long as ``job`` (what a newcomer's wait is laid on), and ``job``'s wall
        time no longer moves ``slowdown``."""
        with self._cond:
            now = self.clock()
            free = 0 if self._waiting or job.started is None else self.max_in_flight - len(self._running)
            lent = [_Job(job.cost_s, now, False) for _ in range(max(0, min(most, free)))]
            for extra in lent:
                extra.started = now
                self._running.append(extra)
            self.lent += len(lent)
            job.borrowed = job.borrowed or bool(lent)
        try:
            yield len(lent)
        finally:
            with self._cond:
                for extra in lent:
                    self._running.remove(extra)
                self._cond.notify_all()

    @contextmanager
    def slot(self, cost_s: float, what: str) -> Iterator[_Job]:
        """Compute within a slot (``cost_s``: the estimate, seconds of one core; ``what``: the work, as
        a message names it), waiting for it if need be; :class:`Busy` where it cannot be had in time.
        Yields the request's place (:meth:`spare` lends more slots to it)."""
        job = self._admit(max(0.0, cost_s), what)
        try:
            self._wait_turn(job, what)
            yield job
        finally:
            self._leave(job)

    def _schedule(self, now: float) -> tuple[list[float], list[float]]:
        """When each slot frees (s from now; a heap) once the waiting jobs have had theirs, and when
        each waiting job starts: the running jobs' remaining predicted time (at least a tenth of
        their prediction: one overdue is about to end), the waiting ones laid on first come first served."""
        ran = [now - j.started if j.started is not None else 0.0 for j in self._running]
        free = [max(0.1 * j.cost_s, j.cost_s - r) * self.slowdown for j, r in zip(self._running, ran, strict=True)]
        free += [0.0] * (self.max_in_flight - len(self._running))
        heapq.heapify(free)
        starts = []
        for job in self._waiting:
            start = heapq.heappop(free)
            starts.append(start)
            heapq.heappush(free, start + job.cost_s * self.slowdown)
        return free, starts

    def _ends(self, now: float, starts: list[float]) -> dict[_Job, float]:
        """When each job in the queue is predicted to end (s from now), given the waiting ones' starts."""
        ends = {j: max(0.1 * j.cost_s, j.cost_s - (now - (j.started or 0.0))) * self.slowdown for j in self._running}
        ends.update({j: start + j.cost_s * self.slowdown for j, start in zip(self._waiting, starts, strict=True)})
        return ends

    def _refuse(self, message: str, retry_after_s: float) -> Busy:
        self.refused += 1
        return Busy(message, retry_after_s)

    def full(self) -> Busy | None:
        """Where every place is taken, the refusal to answer at once (what a request is checked for
        first, before its body is read: :class:`ShedWhenFull`); else None."""
        with self._cond:
            return self._full(*self._schedule(self.clock()))

    def _full(self, free: list[float], starts: list[float]) -> Busy | None:
        if len(self._running) < self.max_in_flight or len(self._waiting) < self.max_waiting:
            return None
        wait = starts[0] if starts else free[0]  # until a waiting place frees (or, with none, a slot)
        return self._refuse(
            f"the server is busy ({len(self._running)} computing and {len(self._waiting)} waiting: all it holds,"
            f" asmgrasp serve --max-in-flight and --max-waiting); retry after {whole_seconds(wait)} s",
            wait,
        )

    def _admit(self, cost_s: float, what: str) -> _Job:
        with self._cond:
            now = self.clock()
            free, starts = self._schedule(now)
            busy = f"{len(self._running)} computing and {len(self._waiting)} waiting"
            full = self._full(free, starts)
            if full is not None:
                raise full
            heavy = cost_s * self.slowdown > HEAVY_SHARE * self.budget_s
            held = [j for j in (*self._running, *self._waiting) if j.heavy]
            if heavy and self.max_in_flight > 1 and len(held) >= self.heavy_slots:
                ends = self._ends(now, starts)
                first = min(ends[j] for j in held)
                raise self._refuse(
                    f"the server is busy ({busy}): {len(held)} requests of more than"
                    f" {HEAVY_SHARE * self.budget_s:g} s are computing or waiting, the most it takes at once (a slot"
                    f" stays for shorter ones); {what} would take about {cost_s * self.slowdown:.1f} s; retry after"
                    f" {whole_seconds(first)} s",
                    first,
                )
            finish = free[0] + cost_s * self.slowdown
            if (self._running or self._waiting) and finish > self.budget_s:
                late = finish - self.budget_s
                raise self._refuse(
                    f"the server is busy ({busy}): {what} would be answered in about {finish:.1f} s, past its"
                    f" budget of {self.budget_s:g} s; retry after {whole_seconds(late)} s",
                    late,
                )
            job = _Job(cost_s, now, heavy)
            self._waiting.append(job)
            return job

    def _wait_turn(self, job: _Job, what: str) -> None:
        with self._cond:
            while not (self._waiting[0] is job and len(self._running) < self.max_in_flight):
                latest = job.admitted + self.budget_s - job.cost_s * self.slowdown  # the last start that finishes in time
                left = latest - self.clock()
                if left <= 0 or not self._cond.wait(timeout=left):
                    if self._waiting[0] is job and len(self._running) < self.max_in_flight:
                        break  # its turn came as the time ran out
                    if self.clock() >= latest:
                        _, starts = self._schedule(self.clock())
                        ahead = starts[list(self._waiting).index(job)]
                        raise self._refuse(
                            f"the server is busy: {what} waited until it could no longer be answered within its"
                            f" budget of {self.budget_s:g} s; retry after {whole_seconds(ahead)} s",
                            ahead,
                        )
            self._waiting.popleft()
            job.started = self.clock()
            self._running.append(job)
            self._cond.notify_all()  # the next in line may start too, where a slot is free

    def _leave(self, job: _Job) -> None:
        with self._cond:
            if job.started is None:
                self._waiting.remove(job)
            else:
                self._running.remove(job)
                self.served += 1
                if job.cost_s >= MEASURED_COST_S and not job.borrowed:
                    ratio = (self.clock() - job.started) / job.cost_s
                    mixed = (1 - SLOWDOWN_WEIGHT) * self.slowdown + SLOWDOWN_WEIGHT * ratio
                    self.slowdown = min(SLOWDOWN[1], max(SLOWDOWN[0], mixed))
            self._cond.notify_all()


class ShedWhenFull:
    """ASGI middleware: a ``POST`` to one of ``paths`` (the routes that compute) while every place of
    ``queue`` is taken is answered 503 with ``Retry-After`` at once, on the event loop: no thread
    taken, nothing parsed or validated (what a flood's refusals would otherwise cost the cheap
    routes). A JSON body is read and dropped (the connection stays open); an upload's is not read
    (``connection: close``)."""

    def __init__(self, app: Callable[..., Any], queue: WorkQueue, paths: tuple[str, ...]) -> None:
        self.app, self.queue, self.paths = app, queue, frozenset(paths)

    async def __call__(self, scope: dict[str, Any], receive: Callable[..., Any], send: Callable[..., Any]) -> None:
        busy = None
        if scope["type"] == "http" and scope.get("method") == "POST" and scope.get("path") in self.paths:
            busy = self.queue.full()
        if busy is None:
            await self.app(scope, receive, send)
            return
        headers = {k.lower(): v for k, v in scope.get("headers", [])}
        close = not headers.get(b"content-type", b"").lower().startswith(b"application/json")
        while not close:  # the JSON body (at most the service's 1 MiB: BodyLimit, outside this)
            message = await receive()
            close = message.get("type") != "http.request"
            if not message.get("more_body", False):
                break
        body = json.dumps({"detail": busy.message}, separators=(",", ":")).encode()
        out = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        out.append((b"retry-after", str(busy.retry_after_s).encode()))
        if close:
            out.append((b"connection", b"close"))
        await send({"type": "http.response.start", "status": 503, "headers": out})
        await send({"type": "http.response.body", "body": body, "more_body": False})
