"""The optimiser runs the methods build on, each a cache entry: final when stored, else solved.

Nelder–Mead runs warm-start from the nearest solved speed of the same problem
(or of the nominal one); a reference run starts from the Nelder–Mead current.
Where the model is mirror-symmetric (phase_plane.mirror_opening) a closing plan is
the opening plan mirrored: no second solve.
Known-infeasible outcomes are cached, and since the limits only tighten with
speed, a speed above a confirmed infeasible one of the same problem is
infeasible at once.  ``CachedSolver`` is the lookup every cached method shares.
"""
from __future__ import annotations

import math
import threading

import numpy as np

from ..cache import Entry, PlanCache
from ..diagnosis import diagnose
from ..errors import Infeasible, SolveAborted, SolverFailed
from ..optimiser import nelder_mead
from ..phase_plane import PhaseGrid, Problem, mirror_opening
from ..reference import reference_optimum
from ..scheduler import Guard, GuardedGrid
from ..verify import Verifier, profile_ok
from .registry import Solved, Solver


class Runs:
    """Cache, settings and the Nelder–Mead / reference runs; thread-safe per cache key (``lock``)."""

    def __init__(self, suite, cache: PlanCache, cfg, verifier: Verifier, log):
        self.suite, self.cache, self.cfg, self.verifier, self.log = suite, cache, cfg, verifier, log
        self._locks: dict[str, threading.Lock] = {}
        self._locks_guard = threading.Lock()

    def lock(self, key: str) -> threading.Lock:
        with self._locks_guard:
            return self._locks.setdefault(key, threading.Lock())

    def final(self, e: Entry | None) -> Entry | None:
        """The entry if it is a final answer for this configuration (not a too-small-budget NM run)."""
        if e is None:
            return None
        if e.method == 'nelder_mead' and e.hit_budget and e.budget < int(self.cfg.max_evaluations):
            return None
        return e

    def infeasible_below(self, prob: Problem, method: str) -> Entry | None:
        """A confirmed infeasible entry of the same problem at a speed <= prob.rpm (limits only tighten)."""
        for e in self.cache.entries(prob, method):
            if e.rpm <= prob.rpm and e.status == 'infeasible' and self.final(e) is not None:
                return e
        return None

    def _nominal_of(self, prob: Problem) -> Problem:
        return Problem(self.suite, rpm=prob.rpm, direction=prob.direction, valve_kind='intake',
                       hump_velocity=prob.hump_velocity, time_margin=prob.time_margin)

    def nelder_mead(self, prob: Problem, guard: Guard) -> tuple[Entry, bool]:
        """(final NM entry for prob, fresh): from the cache or a new warm-started solve."""
        cached = self.cache.get(prob, 'nelder_mead')
        e = self.final(cached)
        if e is not None:
            return e, False
        op = mirror_opening(prob)
        if op is not None:
            e = self._mirrored(prob, op, guard)
            if e is not None:
                return e, True
        g = GuardedGrid(prob, guard)
        usable = lambda en: en.x is not None and en.status == 'ok'   # noqa: E731
        x0, src = None, 'generic start'
        if cached is not None and cached.x is not None:
            x0, src = cached.x, f'its own {cached.evaluations}-evaluation run'
        else:
            nb = self.cache.nearest(prob, 'nelder_mead', usable)
            nominal = self._nominal_of(prob)
            if nb is None and prob.key() != nominal.key():
                nb = self.cache.nearest(nominal, 'nelder_mead', usable, same_speed=True)
            if nb is not None:
                x0, src = nb.x, f'{nb.rpm:g} rpm'
        budget = int(self.cfg.max_evaluations)
        r = nelder_mead(g, x0=x0, max_evaluations=budget)
        prof = r.profile
        ok = profile_ok(prob, prof)
        loss = float(prof.loss) if prof is not None else float('inf')
        e = Entry(prob.rpm, 'nelder_mead', 'ok' if ok else 'solver_failed', r.current, np.asarray(r.x, float),
                  loss, int(r.evaluations), float(r.wall_time), budget)
        if not ok:
            name, v = prof.worst() if prof is not None else ('stall', math.inf)
            e.limit = name
            e.message = (f'Nelder–Mead found no feasible plan in {r.evaluations} evaluations '
                         f'(best exceeds {name} by {100 * v:.2g} %)')
        self.log(f'nelder_mead {prob.direction} @ {prob.rpm:g} rpm: {"ok" if ok else "FAILED"} {loss:.4g} J, '
                 f'{r.evaluations} evaluations, {r.wall_time:.1f} s (warm start from {src})')
        if ok:
            self.cache.put(prob, 'nelder_mead', e)
            self.yardstick(prob, guard)
        return e, True

    MIRROR_LOSS_TOL = 1e-9

    def _mirrored(self, prob: Problem, op: Problem, guard: Guard) -> Entry | None:
        """The closing entry from the opening one (solved or cached), mirrored: the same current
        along the path, evaluated on the closing grid; None (solve separately) if it disagrees."""
        with self.lock(self.cache.key(op, 'nelder_mead')):
            eo, _ = self.nelder_mead(op, guard)
        if eo.status != 'ok' or eo.current is None:
            return None
        prof = PhaseGrid(prob).evaluate(eo.current)
        if not (profile_ok(prob, prof) and abs(prof.loss - eo.loss) <= self.MIRROR_LOSS_TOL * eo.loss):
            self.log(f'nelder_mead close @ {prob.rpm:g} rpm: the mirrored opening plan differs '
                     f'({prof.loss:.6g} vs {eo.loss:.6g} J): solved separately')
            return None
        e = Entry(prob.rpm, 'nelder_mead', 'ok', np.asarray(eo.current, float), eo.x, float(prof.loss),
                  eo.evaluations, eo.wall_time, eo.budget)
        self.log(f'nelder_mead close @ {prob.rpm:g} rpm: ok {prof.loss:.4g} J, the opening plan mirrored')
        self.cache.put(prob, 'nelder_mead', e)
        self.yardstick(prob, guard)
        return e

    def yardstick(self, prob: Problem, guard: Guard):
        """Solve (once, cached) the collocation reference of prob, so its plans carry their gap."""
        if not self.cfg.yardstick or guard.cancelled:
            return
        try:
            self.verifier.yardstick.reference(prob)
            self.verifier.forget(prob, 'nelder_mead')
        except Exception as err:  # noqa: BLE001 - a yardstick failure never fails a plan
            self.log(f'collocation reference @ {prob.rpm:g} rpm failed: {err}')

    def reference(self, prob: Problem, nm: Entry | None, guard: Guard) -> Entry | None:
        """Final reference entry (cache or a new solve from the NM current); None if it timed out."""
        e = self.final(self.cache.get(prob, 'reference'))
        if e is not None:
            return e
        g = GuardedGrid(prob, guard.sub(self.cfg.reference_time_limit, 'reference solve'))
        starts = [nm.current] if nm is not None and nm.current is not None else []
        try:
            r = reference_optimum(g, starts=starts)
        except SolveAborted as err:
            if guard.cancelled:
                raise
            self.log(f'reference @ {prob.rpm:g} rpm: {err}')
            return None
        ok = r.success and profile_ok(prob, r.profile)
        nm_ok = nm is not None and nm.status == 'ok'
        status = 'ok' if ok else ('solver_failed' if nm_ok else 'infeasible')
        e = Entry(prob.rpm, 'reference', status, r.current, None, float(r.profile.loss),
                  int(r.evaluations), float(r.wall_time), 0)
        if not ok:
            name, v = r.profile.worst()
            e.limit = name
            e.message = f'the reference optimum found no feasible plan (best exceeds {name} by {100 * v:.2g} %)'
            if nm_ok:   # the problem is feasible: the reference solver failed, not the problem
                e.message += f'; Nelder–Mead\'s plan is feasible ({nm.loss:.4g} J)'
        self.log(f'reference {prob.direction} @ {prob.rpm:g} rpm: {status} '
                 f'{r.profile.loss:.4g} J, {r.evaluations} evaluations, {r.wall_time:.1f} s')
        self.cache.put(prob, 'reference', e)
        self.verifier.forget(prob, 'nelder_mead')    # the NM plan of this speed now has a reference gap
        return e

    def nominal_feasible(self, job, guard: Guard) -> bool:
        """Does Nelder–Mead solve the job's problem without its overrides?"""
        with self.lock(self.cache.key(job.nominal, 'nelder_mead')):
            nom, _ = self.nelder_mead(job.nominal, guard)
        return nom.status == 'ok'


class CachedSolver(Solver):
    """A method whose answers are cache entries of its own name."""

    label = ''          # the method's name in messages

    def lookup(self, job) -> Solved | None:
        r = self.runs
        e = r.final(r.cache.get(job.problem, self.name))
        if e is not None:
            s = self.from_entry(job, e, True)
            if s is not None:
                return s
        below = r.infeasible_below(job.problem, self.name)
        if below is not None:
            raise Infeasible(below.limit, f'{below.message} (already infeasible at {below.rpm:g} rpm; '
                                          'the limits only tighten with speed)')
        return None

    def from_entry(self, job, e: Entry, from_cache: bool) -> Solved | None:
        """Solved for an entry, or raise its stored error; None if it must be solved again."""
        if e.status == 'infeasible':
            raise Infeasible(e.limit or 'unknown', e.message)
        if e.status == 'solver_failed':
            return self.failed(job, e, from_cache)
        prob = job.problem
        plan = self.runs.verifier.plan(prob, self.name, e, self.runs.cache.key(prob, self.name))
        return None if plan is None else Solved(plan, self.name, from_cache)

    def failed(self, job, e: Entry, from_cache: bool) -> Solved:
        """The answer to a stored solver failure."""
        raise SolverFailed(e.message)

    def verified(self, job, e: Entry, from_cache: bool) -> Solved:
        """Solved for an 'ok' entry just run or looked up; SolverFailed if it fails verification."""
        plan = self.runs.verifier.plan(job.problem, self.name, e, job.key)
        if plan is None:
            raise SolverFailed(f'the {self.label} plan failed verification on the requested problem')
        return Solved(plan, self.name, from_cache)

    def infeasible(self, job, e: Entry, nm: Entry, ref: Entry | None, guard: Guard) -> Infeasible:
        """Store ``e`` as infeasible with the diagnosed binding limit; the error to raise."""
        r = self.runs
        e.status = 'infeasible'
        e.limit, e.message = diagnose(job, nm, ref, lambda: r.nominal_feasible(job, guard),
                                      r.cfg.confirm_with_reference)
        r.cache.put(job.problem, self.name, e)
        return Infeasible(e.limit, e.message)
