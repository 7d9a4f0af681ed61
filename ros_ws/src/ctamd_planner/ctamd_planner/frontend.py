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
* Presolve: a background thread builds the dense plan map (dense_map.py) of
  the default method: its nodes × (open, close), chains of nodes solved by
  continuation fastest first, as many chains at once as the scheduler has
  workers; without a map, the speed grid × (open, close), fastest first.
  Either logs ``presolve i/n: ...`` and ``presolve done: ...``.
* In-between speeds: a request the cache cannot answer gets the map's
  in-between plan at once, marked provisional (its polish queued in the
  scheduler's pool, the Nelder–Mead itself in ``polish_processes`` worker
  processes); a finished polish is published on the latched topic.
* Publishing is off the answer's path: a served plan goes to a publisher
  thread, so the response is sent without waiting for the second message.
* Publish de-duplication: each served plan is published on its (valve kind,
  direction) history unless it is that pair's latest already.
"""
from __future__ import annotations

import multiprocessing
import queue
import threading
import time
import traceback
from concurrent.futures import ProcessPoolExecutor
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
    polish_processes: int = 0        # worker processes of the map's polishes (0: in the solve threads)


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
        self._progress_lock = threading.Lock()
        self._outbox: queue.SimpleQueue = queue.SimpleQueue()     # (pair, served) to publish, None: stop
        self._publisher: threading.Thread | None = None
        self.processes = None
        dense = service.map
        if dense is not None:       # polishes run in the solve pool; their plans are published
            dense.submit = getattr(scheduler, 'submit_call', None)
            dense.cancel = scheduler.cancel
            dense.on_polished = self._on_polished
            if config.polish_processes > 0:
                # forkserver: a fork of this (threaded, rclpy) process is unsafe; the server imports the
                # planner once and forks each worker from there
                ctx = multiprocessing.get_context('forkserver')
                ctx.set_forkserver_preload(['ctamd_planner.dense_map'])
                self.processes = dense.processes = ProcessPoolExecutor(int(config.polish_processes), mp_context=ctx)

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
                self._publish_later(served)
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
        solved = self.svc.instant(job)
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

    def _publish_later(self, served: Served):
        """Publish on the publisher thread (started with the front end), else here."""
        if self._publisher is not None and self._publisher.is_alive():
            self._outbox.put(served)
            return
        self._publish_safely(served)

    def _publish_safely(self, served: Served):
        try:
            self._publish(served)
        except Exception as e:  # noqa: BLE001 - a publish failure must not lose the answer
            self.log.error(f'publish failed: {type(e).__name__}: {e}')

    def _publishing(self):
        while True:
            served = self._outbox.get()
            if served is None:
                return
            self._publish_safely(served)

    def _publish(self, served: Served):
        job = served.job
        pair = (job.valve_kind, job.direction)
        # the note too: a polish replaces the in-between plan of the same key (notes say which)
        ident = (job.key, job.rate, served.solved.method, job.valve_kind, served.solved.note)
        with self._publish_lock:
            if self._last_published.get(pair) == ident:
                return                       # the same plan again: already the latest of this pair
            self._last_published[pair] = ident
        self.publish(pair, served)

    def _on_polished(self, job, solved):
        try:
            self._publish(self.svc.serve(job, solved))
        except Exception as e:  # noqa: BLE001 - a polish is a background improvement: log, go on
            self.log.error(f'publishing the polished plan of {job.describe()}: {type(e).__name__}: {e}')

    # -- presolve ------------------------------------------------------------------
    def uses_map(self) -> bool:
        """The presolve builds the dense map (the default method is the map's), not the grid."""
        dense = self.svc.map
        return dense is not None and dense.handles_method(self.svc.cfg.method)

    def start(self):
        """Start the publisher, the polish processes and the presolve thread (if enabled and there is a
        map or a grid)."""
        self._publisher = threading.Thread(target=self._publishing, name='planner-publish', daemon=True)
        self._publisher.start()
        if self.processes is not None:
            from .dense_map import warm_up
            self.processes.submit(warm_up)
        if self.cfg.presolve and (self.uses_map() or self.grid):
            self._presolve_thread = threading.Thread(target=self.presolve, name='planner-presolve', daemon=True)
            self._presolve_thread.start()

    def presolve(self):
        """Build the map (or solve the grid), logging progress; stops early on shutdown."""
        log = self.log
        t0 = time.monotonic()
        try:
            if self.uses_map():
                speeds = self.svc.map.nodes
                chains = [self.svc.grid_jobs(c, (d,)) for d in DIRECTIONS for c in self.svc.map.node_chains()]
                what = f'map of {len(speeds)} nodes {speeds[0]:g}..{speeds[-1]:g} rpm'
            else:
                speeds = self.grid
                chains = [self.svc.grid_jobs(self.grid)]
                what = f'{len(speeds)} speeds'
        except PlannerError as e:
            log.error(f'presolve: {e}')
            return
        dense = self.svc.map if self.uses_map() else None
        refine = []
        if dense is not None and dense.cfg.refine:
            # the second pass: every interval's midpoint polished into a node of its own
            mids = [0.5 * (a + b) for a, b in zip(dense.nodes[:-1], dense.nodes[1:])]
            refine = [self.svc.grid_jobs(c, (d,)) for d in DIRECTIONS for c in
                      (mids[k::dense.cfg.chains] for k in range(dense.cfg.chains))]
            what += f' + {len(mids)} midpoint{"s" if len(mids) != 1 else ""} polished'
        n = sum(len(c) for c in chains) + sum(len(c) for c in refine)
        log.info(f'presolve: {n} plans ({what} x {len(DIRECTIONS)} directions, method {self.svc.cfg.method}'
                 f'{f", {len(chains)} chains" if len(chains) > 1 else ""})')
        count = {'i': 0, 'ok': 0}
        self._run_chains(chains, n, count, self._solve_now)
        if refine and not self.sched.cancel.is_set():
            self._run_chains(refine, n, count, self._refine_now)
        if self.sched.cancel.is_set():
            return
        log.info(f'presolve done: {count["ok"]}/{n} plans in {time.monotonic() - t0:.1f} s')

    def _run_chains(self, chains, n, count, run):
        if len(chains) == 1:
            self._chain(chains[0], n, count, run)
            return
        # one thread per chain: each waits on its own solves, the pool runs as many as it has workers
        threads = [threading.Thread(target=self._chain, args=(c, n, count, run), name=f'planner-map-{k}',
                                    daemon=True) for k, c in enumerate(chains)]
        for th in threads:
            th.start()
        for th in threads:
            th.join()

    def _solve_now(self, job):
        """(solved, cached): the cache's answer, else a solve in the pool."""
        s = self.svc.lookup(job)
        if s is not None:
            return s, True
        fut, _ = self.sched.submit(job)
        return fut.result(), False

    def _refine_now(self, job):
        s = self.svc.lookup(job)
        if s is not None:
            return s, True
        fut, _ = self.sched.submit_call(f'polish:{job.key}', lambda: self.svc.map.refine(job))
        return fut.result(), False

    def _chain(self, jobs, n, count, run):
        """Solve jobs in order (each warm-starts from the nearest solved speed: the previous one)."""
        log = self.log

        def tick(ok):
            with self._progress_lock:
                count['i'] += 1
                count['ok'] += int(ok)
                return count['i']

        for job in jobs:
            if self.sched.cancel.is_set():
                return
            t1 = time.monotonic()
            try:
                s, cached = run(job)
                m = s.plan.metrics()
                log.info(f'presolve {tick(True)}/{n}: {job.direction} @ {job.rpm:g} rpm: {m["ohmic_loss"]:.4g} J, '
                         f'5-95 % {m["t_5_95"] * 1e3:.3f} ms ({s.method}, '
                         f'{"cached" if cached else f"{time.monotonic() - t1:.1f} s"})')
            except PlannerError as e:
                if self.sched.cancel.is_set():
                    return
                log.warning(f'presolve {tick(False)}/{n}: {job.direction} @ {job.rpm:g} rpm: code {e.code}: {e}')
            except Exception as e:  # noqa: BLE001 - the presolve never takes the node down
                log.error(f'presolve {tick(False)}/{n}: {type(e).__name__}: {e}')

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
        self._outbox.put(None)
        if self.processes is not None:
            self.processes.shutdown(wait=False, cancel_futures=True)

    def wait_idle(self, timeout: float) -> bool:
        """Wait until no answer runs (waiting ones return once their solve is cancelled)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._active_lock:
                if self._active == 0:
                    return True
            time.sleep(0.01)
        return False
