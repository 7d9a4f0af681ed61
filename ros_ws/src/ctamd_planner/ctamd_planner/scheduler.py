"""Running solves: cancellation and deadlines (Guard), a thread pool, one solve per problem.

The optimisers cannot be interrupted from outside, so a solve is stopped from
within: its grid (GuardedGrid) checks a Guard at every objective evaluation.
"""
from __future__ import annotations

import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor

from .errors import SolveAborted
from .phase_plane import PhaseGrid, Problem


class Guard:
    """Checked at every objective evaluation: raises SolveAborted on cancel or deadline."""

    def __init__(self, cancel: threading.Event | None = None, time_limit: float | None = None, what='solve'):
        self.cancel = cancel
        self.deadline = None if time_limit is None else time.monotonic() + time_limit
        self.time_limit = time_limit
        self.what = what

    @property
    def cancelled(self) -> bool:
        return self.cancel is not None and self.cancel.is_set()

    def check(self):
        if self.cancelled:
            raise SolveAborted(f'{self.what} cancelled (planner shutting down)')
        if self.deadline is not None and time.monotonic() > self.deadline:
            raise SolveAborted(f'{self.what} exceeded its time limit of {self.time_limit:g} s')

    def sub(self, time_limit: float, what: str) -> 'Guard':
        """A guard for a part of this solve: its own limit, never past this one's deadline."""
        left = None if self.deadline is None else self.deadline - time.monotonic()
        return Guard(self.cancel, time_limit if left is None else max(0.0, min(time_limit, left)), what)


class GuardedGrid(PhaseGrid):
    """A PhaseGrid that checks a Guard in the calls every objective evaluation makes.

    Every evaluation of a current profile goes through the grid (work, times,
    the profile): hooking those lets a solve stop within one evaluation (~ms) of
    a cancel or deadline, whichever of them a given optimiser version calls.
    """

    def __init__(self, prob: Problem, guard: Guard | None = None):
        super().__init__(prob)
        self.guard = guard

    def _check(self):
        guard = getattr(self, 'guard', None)      # None while PhaseGrid.__init__ runs
        if guard is not None:
            guard.check()

    def evaluate(self, *args, **kw):
        self._check()
        return super().evaluate(*args, **kw)

    def finish(self, *args, **kw):
        self._check()
        return super().finish(*args, **kw)

    def motion(self, *args, **kw):
        self._check()
        return super().motion(*args, **kw)

    def times(self, *args, **kw):
        self._check()
        return super().times(*args, **kw)

    def cumwork(self, *args, **kw):
        self._check()
        return super().cumwork(*args, **kw)


class SolveScheduler:
    """A small thread pool running ``service.solve(job, cancel)``; jobs with one key share one Future."""

    def __init__(self, service, workers: int = 2):
        self.svc = service
        self.cancel = threading.Event()
        self.pool = ThreadPoolExecutor(max_workers=max(1, int(workers)), thread_name_prefix='planner-solve')
        self._inflight: dict[str, Future] = {}
        self._lock = threading.Lock()
        self.shared = 0

    def submit(self, job) -> tuple[Future, bool]:
        """(future of the solve, shared): shared is True if it joined a solve already in flight."""
        return self.submit_call(job.key, lambda: self.svc.solve(job, self.cancel))

    def submit_call(self, key: str, fn) -> tuple[Future, bool]:
        """Run ``fn()`` in the pool (a map node, a polish); calls with one key share one Future."""
        with self._lock:
            f = self._inflight.get(key)
            if f is not None and not f.done():
                self.shared += 1
                return f, True
            if self.cancel.is_set():
                raise SolveAborted('planner shutting down')
            f = self.pool.submit(fn)
            self._inflight[key] = f
        # outside the lock: a solve that is already done runs the callback here, and _done takes the lock
        f.add_done_callback(lambda fut, k=key: self._done(k, fut))
        return f, False

    def _done(self, key, fut):
        with self._lock:
            if self._inflight.get(key) is fut:
                del self._inflight[key]

    def in_flight(self) -> int:
        with self._lock:
            return len(self._inflight)

    def shutdown(self):
        """Cancel queued solves, stop running ones at their next evaluation, do not wait."""
        self.cancel.set()
        self.pool.shutdown(wait=False, cancel_futures=True)
