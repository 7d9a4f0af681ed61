"""The planner service: request → validated job → plan → served samples (no rclpy).

``PlannerService`` is what the node's front end wraps:

    job    = svc.resolve(request)        # the node's view of a PlanRequest (raises InvalidRequest/Infeasible)
    solved = svc.lookup(job)             # answer at once from the cache (or the cheap baseline), else None
    solved = svc.instant(job)            # ... or from the dense plan map (dense_map.py), else None
    solved = svc.solve(job)              # the full solve (blocking: run it in a worker thread)
    served = svc.serve(job, solved)      # sample at the request's rate, final check, metrics, message

The final check (verify.final_check) is one check, here and in the dense map:
a plan failing it at its own speed is not an error while the map has a plan
that passes (``DenseMap.fallback``: an in-between or covering plan, served as
*provisional* while a polish at this speed is made).

The parts: request.py (fields, validation, the Job), solvers/ (one per method,
by name), verify.py (re-verification, the sampled check), diagnosis.py (the
binding limit of an infeasible problem), scheduler.py (threads, cancellation,
deadlines, one solve per problem).  Outcomes are the typed errors of errors.py:

* **INVALID_REQUEST**: NaN/inf/zero/negative or out-of-range speed or sample
  rate, unknown valve kind, direction, method or topology, a negative or
  non-finite override, a gas force on anything but exhaust opening.
* **INFEASIBLE**, the message naming the binding limit (diagnosis.py).
* **SOLVER_FAILED**: Nelder–Mead found no feasible plan but the reference did
  (served instead with method "reference" when ``fallback_to_reference``), a
  solve exceeded its time limit, or a plan failed the final sampled check and the
  map had nothing passing it to serve instead.
"""
from __future__ import annotations

import math
import threading
from dataclasses import dataclass

from ctamd_model import SuiteParams

from .cache import PlanCache
from .config import ServiceConfig
from .dense_map import DenseMap, MapConfig
from .phase_plane import DIRECTIONS, Problem
from .request import Job, PlanRequest, resolve
from .scheduler import Guard
from .solvers import SOLVERS, Solved
from .solvers.runs import Runs
from .errors import SolverFailed
from .verify import Verifier, final_check
from .yardstick import Yardstick


@dataclass
class Served:
    job: Job
    solved: Solved
    samples: dict
    metrics: dict
    message: str

    @property
    def from_cache(self) -> bool:
        return self.solved.from_cache

    @property
    def provisional(self) -> bool:
        """A fallback or in-between plan served while an exact one for this speed is made: ask again."""
        return bool(self.solved.plan.extra.get('provisional', False))


class PlannerService:
    """Validation, cache, solves and serving; thread-safe (lookups and solves may run concurrently)."""

    def __init__(self, suite: SuiteParams | None = None, cache: PlanCache | None = None,
                 config: ServiceConfig | None = None, log=None, map_config: MapConfig | None = None):
        self.suite = suite or SuiteParams()
        self.cache = cache if cache is not None else PlanCache(None)
        self.cfg = config or ServiceConfig()
        self.log = log if log is not None else (lambda msg: None)
        # one yardstick (the collocation optimum of each problem, cached): its per-problem lock keeps a
        # collocation request and a Nelder–Mead solve's gap from solving the same reference twice
        self.yardstick = Yardstick(self.cache, self.cfg.reference_time_limit, self.log)
        self.runs = Runs(self.suite, self.cache, self.cfg, Verifier(self.cache, self.log, self.yardstick), self.log)
        self.solvers = {name: cls(self.runs) for name, cls in SOLVERS.items()}
        self.stats = {'solves': 0, 'cache_hits': 0, 'from_map': 0}
        # The dense plan map of the default method (None: no map, every new speed is solved);
        # the front end connects it to the scheduler (polishes) and the publisher.
        self.map = DenseMap(self, map_config) if map_config is not None else None

    def resolve(self, req: PlanRequest) -> Job:
        return resolve(req, self.suite, self.cfg, self.cache.key)

    def lookup(self, job: Job) -> Solved | None:
        """Answer at once if the cache (or the cheap baseline) can; None = needs a solve."""
        s = self.solvers[job.method].lookup(job)
        if s is not None and s.from_cache:
            self.stats['cache_hits'] += 1
        return s

    def instant(self, job: Job) -> Solved | None:
        """The answer without waiting: the cache, else the dense map (an in-between plan, its polish
        queued); None = needs a solve."""
        s = self.lookup(job)
        if s is None and self.map is not None:
            s = self.map.serve(job)
            if s is not None:
                self.stats['from_map'] += 1
        return s

    def reference_gap(self, prob: Problem, loss: float) -> float:
        """The gap of a plan of ohmic loss ``loss`` (J) to the yardstick (the collocation optimum of
        ``prob``); NaN while none is stored.  Never solves: this is the serving path."""
        try:
            return float(self.yardstick.gap(prob, loss, solve=False))
        except Exception as e:  # noqa: BLE001 - a yardstick failure leaves the gap unknown, not the plan
            self.log(f'reference gap @ {prob.rpm:g} rpm unknown: {type(e).__name__}: {e}')
            return float('nan')

    def solve(self, job: Job, cancel: threading.Event | None = None) -> Solved:
        """Blocking: the cached answer or a new solve (stored in the cache)."""
        guard = Guard(cancel, self.cfg.solve_time_limit, f'solve of {job.describe()}')
        with self.runs.lock(job.key):
            s = self.lookup(job)
            if s is not None:
                return s
            self.stats['solves'] += 1
            return self.solvers[job.method].solve(job, guard)

    def serve(self, job: Job, solved: Solved) -> Served:
        """Sample at the job's rate, the final check (a plan failing it: the map's fallback, else
        SolverFailed), metrics and the message."""
        try:
            samples = final_check(job.problem, solved.plan, job.rate)
        except SolverFailed as e:
            alt = self.map.fallback(job, str(e)) if self.map is not None else None
            if alt is None:
                raise
            solved = alt
            samples = final_check(job.problem, solved.plan, job.rate)     # checked by the map: kept samples
        plan = solved.plan
        memo = plan.extra.get('metrics')      # a plan served again (the map's memo, a cached node)
        if memo is None:
            memo = plan.extra['metrics'] = plan.metrics()
        m = dict(memo, reference_gap=float(plan.reference_gap))
        if not math.isfinite(m['reference_gap']) and not plan.extra.get('gap_looked_up'):
            plan.reference_gap = m['reference_gap'] = self.reference_gap(job.problem, m['ohmic_loss'])
        if solved.from_cache:
            m['solve_wall_time'] = 0.0
        prob = job.problem
        msg = (f'{solved.method} {job.valve_kind}/{job.direction} @ {job.rpm:g} rpm: {m["ohmic_loss"]:.4g} J, '
               f'5-95 % {m["t_5_95"] * 1e3:.3f} ms of {prob.t_5_95_limit * 1e3:.3f} ms allowed, '
               f'whole transition {m["duration"] * 1e3:.3f} ms of {prob.total_time_limit * 1e3:.3f} ms, '
               f'{m["switches_needed"]} switch{"es" if m["switches_needed"] > 1 else ""} needed'
               f'{" (cached)" if solved.from_cache else ""}')
        if math.isfinite(m['reference_gap']):
            msg += f', {100 * m["reference_gap"]:.1f} % above the reference'
        if solved.note:
            msg += f'; {solved.note}'
        served = Served(job, solved, samples, m, msg)
        if served.provisional:
            served.message += '; provisional: ask again, a plan for this speed is being polished'
        return served

    def plan(self, req: PlanRequest, cancel: threading.Event | None = None) -> Served:
        """Synchronous convenience: resolve, lookup or solve, serve."""
        job = self.resolve(req)
        s = self.lookup(job)
        if s is None:
            s = self.solve(job, cancel)
        return self.serve(job, s)

    def grid_jobs(self, speeds, directions=DIRECTIONS, method: str | None = None) -> list[Job]:
        """Jobs for a speed grid, fastest first (each warm-starts the next slower one)."""
        return [self.resolve(PlanRequest(rpm, 'intake', d, method or self.cfg.method))
                for rpm in sorted({float(r) for r in speeds}, reverse=True) for d in directions]


__all__ = ['PlannerService', 'PlanRequest', 'ServiceConfig', 'Served', 'Solved', 'Job']
