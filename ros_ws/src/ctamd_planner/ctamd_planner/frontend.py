"""The planner's front end (no rclpy): what the node's service and start-up do, testable alone.

* ``answer(fields, fill)``: one PlanTrajectory request → ``Answer`` (code,
  message, served plan); every failure becomes a result code and a log line,
  never an exception.  A request the cache answers is answered at once; a new
  solve goes to the SolveScheduler (identical problems share one Future) and
  the caller waits for it, at most ``request_timeout``.
* Admission control: the node's executor threads are shared by requests that
  wait on solves and those the cache answers at once, so at most
  ``executor_threads - 2`` may wait; beyond that a request is SOLVER_FAILED
  ("planner busy", its solve goes on).
* Presolve: a background thread solves the speed grid × (open, close),
  fastest first, logging ``presolve i/n: ...`` and ``presolve done: ...``.
* Publish de-duplication: each served plan is published on its (valve kind,
  direction) history unless it is that pair's latest already.
"""
from __future__ import annotations

import threading
import time
import traceback
from concurrent.futures import TimeoutError as FutureTimeout
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable

from .errors import PlannerError, SolverFailed, result_code
from .phase_plane import DIRECTIONS
from .request import PlanRequest
from .scheduler import SolveScheduler
from .service import PlannerService, Served


@dataclass(frozen=True)
class FrontEndConfig:
    executor_threads: int = 6        # the node's executor threads (2 are kept for cached answers)
    request_timeout: float = 300.0   # s a request waits for its solve
    grid: tuple = ()                 # rpm, presolved
    presolve: bool = True


@dataclass
class Answer:
    """The outcome of one request: ``served`` is set exactly when code is SUCCESS."""

    code: int
    message: str
    served: Served | None = None

    @property
    def from_cache(self) -> bool:
        return self.served is not None and self.served.from_cache


def describe(fields) -> str:
    """A request as logged (from the raw fields: they may be what failed validation)."""
    try:
        return (f'{fields.method or "default"} {fields.valve_kind!r}/{fields.direction!r} '
                f'@ {fields.engine_speed_rpm:g} rpm')
    except Exception:  # noqa: BLE001
        return '?'


class PlannerFrontEnd:
    """Requests, presolve and publishing over a PlannerService and its SolveScheduler.

    ``log`` has info/warning/error (the node's logger); ``publish(pair, served)``
    sends a plan on the (valve kind, direction) topic history ``pair``;
    ``to_request(fields)`` turns the request message into a PlanRequest.
    """

    def __init__(self, service: PlannerService, scheduler: SolveScheduler, config: FrontEndConfig, log,
                 publish: Callable[[tuple, Served], None] = lambda pair, served: None,
                 to_request: Callable[[object], PlanRequest] = PlanRequest.from_fields):
        self.svc, self.sched, self.cfg, self.log = service, scheduler, config, log
        self.publish, self.to_request = publish, to_request
        self.grid = sorted(set(config.grid))
        self.stats = {'requests': 0, 'errors': 0, 'from_cache': 0, 'solved': 0, 'shared': 0}
        self._stats_lock = threading.Lock()     # answers run on several executor threads at once
        self._waiting = 0                   # requests waiting on a solve (admission control)
        self._waiting_lock = threading.Lock()
        self._active = 0                    # answers running (shutdown waits for them)
        self._active_lock = threading.Lock()
        self._last_published: dict[tuple, tuple] = {}
        self._publish_lock = threading.Lock()
        self._presolve_thread: threading.Thread | None = None

    def _count(self, key: str):
        with self._stats_lock:
            self.stats[key] += 1

    # -- requests ------------------------------------------------------------------
    def answer(self, fields, fill: Callable[[Served], None] = lambda served: None) -> Answer:
        """Answer one request; ``fill(served)`` writes the response's trajectory (a failure there is
        INTERNAL_ERROR)."""
        with self._running():
            t0 = time.monotonic()
            self._count('requests')
            try:
                served = self.handle(self.to_request(fields))
                fill(served)
                self._count('from_cache' if served.from_cache else 'solved')
                try:
                    self._publish(served)
                except Exception as e:  # noqa: BLE001 - a publish failure must not lose the answer
                    self.log.error(f'publish failed: {type(e).__name__}: {e}')
                self.log.info(f'{served.message} [{1e3 * (time.monotonic() - t0):.1f} ms]')
                return Answer(result_code(None), served.message, served)
            except PlannerError as e:
                self._count('errors')
                self.log.warning(f'request {describe(fields)} -> code {e.code}: {e}', throttle_duration_sec=1.0)
                return Answer(e.code, str(e))
            except Exception as e:  # noqa: BLE001 - never let a callback take the node down
                self._count('errors')
                self.log.error(f'request {describe(fields)}: {traceback.format_exc()}')
                return Answer(result_code(e), f'internal error: {type(e).__name__}: {e}')

    def handle(self, req: PlanRequest) -> Served:
        """The served plan of a request (the cache path at once, else admission, solve, wait)."""
        job = self.svc.resolve(req)
        solved = self.svc.lookup(job)
        if solved is None:
            with self._waiting_lock:
                if self._waiting >= self.cfg.executor_threads - 2:
                    # keep threads free for cached answers; the solve (if started) goes on
                    raise SolverFailed(f'planner busy: {self._waiting} requests already wait on solves; '
                                       'ask again later')
                self._waiting += 1
            try:
                fut, shared = self.sched.submit(job)
                if shared:
                    self._count('shared')
                try:
                    solved = fut.result(timeout=self.cfg.request_timeout)
                except FutureTimeout:
                    raise SolverFailed(f'still solving after {self.cfg.request_timeout:g} s (the solve goes on; '
                                       'ask again later)') from None
            finally:
                with self._waiting_lock:
                    self._waiting -= 1
        return self.svc.serve(job, solved)

    def _publish(self, served: Served):
        job = served.job
        pair = (job.valve_kind, job.direction)
        ident = (job.key, job.rate, served.solved.method, job.valve_kind)
        with self._publish_lock:
            if self._last_published.get(pair) == ident:
                return                       # the same plan again: already the latest of this pair
            self._last_published[pair] = ident
        self.publish(pair, served)

    # -- presolve ------------------------------------------------------------------
    def start(self):
        """Start the presolve thread (if enabled and there is a grid)."""
        if self.cfg.presolve and self.grid:
            self._presolve_thread = threading.Thread(target=self.presolve, name='planner-presolve', daemon=True)
            self._presolve_thread.start()

    def presolve(self):
        """Solve the grid, fastest first, logging progress; stops early on shutdown."""
        log = self.log
        t0 = time.monotonic()
        try:
            jobs = self.svc.grid_jobs(self.grid)
        except PlannerError as e:
            log.error(f'presolve: {e}')
            return
        n, ok = len(jobs), 0
        log.info(f'presolve: {n} plans ({len(self.grid)} speeds x {len(DIRECTIONS)} directions, method '
                 f'{self.svc.cfg.method})')
        for i, job in enumerate(jobs, 1):
            if self.sched.cancel.is_set():
                return
            t1 = time.monotonic()
            try:
                s = self.svc.lookup(job)
                cached = s is not None
                if s is None:
                    fut, _ = self.sched.submit(job)
                    s = fut.result()
                m = s.plan.metrics()
                ok += 1
                log.info(f'presolve {i}/{n}: {job.direction} @ {job.rpm:g} rpm: {m["ohmic_loss"]:.4g} J, '
                         f'5-95 % {m["t_5_95"] * 1e3:.3f} ms ({s.method}, '
                         f'{"cached" if cached else f"{time.monotonic() - t1:.1f} s"})')
            except PlannerError as e:
                if self.sched.cancel.is_set():
                    return
                log.warning(f'presolve {i}/{n}: {job.direction} @ {job.rpm:g} rpm: code {e.code}: {e}')
            except Exception as e:  # noqa: BLE001 - the presolve never takes the node down
                log.error(f'presolve {i}/{n}: {type(e).__name__}: {e}')
        log.info(f'presolve done: {ok}/{n} plans in {time.monotonic() - t0:.1f} s')

    # -- shutdown ------------------------------------------------------------------
    @contextmanager
    def _running(self):
        with self._active_lock:
            self._active += 1
        try:
            yield
        finally:
            with self._active_lock:
                self._active -= 1

    def close(self):
        """Stop solves without waiting for them (they stop at their next evaluation)."""
        self.sched.shutdown()

    def wait_idle(self, timeout: float) -> bool:
        """Wait until no answer runs (waiting ones return once their solve is cancelled)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._active_lock:
                if self._active == 0:
                    return True
            time.sleep(0.01)
        return False
