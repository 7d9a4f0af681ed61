"""The dense plan map: a plan for any speed in the map's range at once (no rclpy).

Nodes
-----
Nelder–Mead plans at evenly spaced speeds (``MapConfig.nodes``) of every
mapped problem, solved in the background by *continuation*: each chain of
nodes runs from its fastest speed down, and every solve is warm-started from
the nearest solved speed (``Runs.nelder_mead`` takes the nearest cache
entry's ``x``), i.e. from the neighbouring node.  A node is just the ordinary
cache entry at that speed: a cache filled from disk or from a map file counts
as built.

Between nodes (``DenseMap.serve``)
----------------------------------
1. the shape parameters x of the two neighbouring solved speeds (nodes, and
   speeds polished before), interpolated in 1/rpm, evaluated at the REQUESTED
   speed and passed through verify.final_check at the request's sample rate
   (that is the re-verification: every limit at that speed, on the samples the
   response carries, the same check as every served plan's), leaning towards
   the faster one where a time limit binds;
2. if that fails a limit: the nearer node's x, evaluated at the requested speed;
3. if that fails too, or a neighbour is missing (map not built yet): the
   covering rule, the plan of the slowest solved speed >= the request (its
   timing limits are tighter, so it is valid below), re-verified here.
Then a *polish* is queued: a short Nelder–Mead at the exact speed, warm-started
from the served x, whose result (once it passes the final check) becomes the
cache entry of that speed (served from then on) and is handed to
``on_polished`` (the node publishes it).  Until then the served plan is
*provisional* (``plan.extra['provisional']``, the response's ``provisional``):
the client should ask again.  A plan at the speed itself that fails the final
check (a cached or new solve) is replaced the same way (``fallback``).

Polishes run in the solve pool's threads, or (``DenseMap.processes``, the node's
``map.polish_processes``) in worker processes: the Nelder–Mead kernel releases
the GIL, but the Python around it (evaluations, the 16x finer plan) competes
with the requests served meanwhile.

Every served plan carries ``reference_gap`` when a reference loss is known
(``PlannerService.reference_gap``: a reference entry at that speed, else the
service's ``gap`` seam for the collocation yardstick; NaN while neither exists).
"""
from __future__ import annotations

import copy
import math
import threading
import time
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .cache import Entry, rpm_tag
from .errors import PlannerError, SolverFailed
from .optimiser import BernsteinShape, nelder_mead
from .phase_plane import PhaseGrid, Problem
from .plan import REFINE, plan_from_profile
from .scheduler import Guard, GuardedGrid
from .solvers import Solved
from .verify import final_check, profile_ok

METHOD = 'nelder_mead'       # the method the map holds (the node's default)


def polish_run(prob: Problem, x0, budget: int, time_limit: float | None):
    """One polish's Nelder–Mead, (x, current, evaluations): what a worker process runs."""
    r = nelder_mead(GuardedGrid(prob, Guard(None, time_limit, 'polish')), x0=x0, max_evaluations=budget)
    return np.asarray(r.x, float), np.asarray(r.current, float), int(r.evaluations)


def warm_up() -> bool:
    """Import and load the compiled kernels in a worker process (the first polish is not slower)."""
    return True


@dataclass(frozen=True)
class MapConfig:
    min_rpm: float = 500.0
    max_rpm: float = 7000.0
    step_rpm: float = 250.0            # node spacing (docs/nodes.md: interpolation within 1 % of exact)
    polish: bool = True                # queue a polish of every served in-between speed
    polish_evaluations: int = 1500     # Nelder–Mead budget of one polish
    max_polishes: int = 4              # polishes queued at once (a speed ramp asks for many speeds)
    refine: bool = True                # build: polish every interval's midpoint into a node too
    chains: int = 1                    # continuation chains per direction (1: a reproducible map)

    def __post_init__(self):
        if not (0 < self.min_rpm < self.max_rpm and math.isfinite(self.max_rpm)):
            raise ValueError(f'map needs 0 < min_rpm < max_rpm, got {self.min_rpm!r}, {self.max_rpm!r}')
        if not (self.step_rpm > 0 and math.isfinite(self.step_rpm)):
            raise ValueError(f'map step_rpm must be > 0, got {self.step_rpm!r}')
        if int(self.polish_evaluations) < 10 or int(self.chains) < 1 or int(self.max_polishes) < 1:
            raise ValueError('map polish_evaluations must be >= 10, chains and max_polishes >= 1')

    def nodes(self) -> tuple[float, ...]:
        n = int(math.floor((self.max_rpm - self.min_rpm) / self.step_rpm + 1e-9))
        pts = [self.min_rpm + k * self.step_rpm for k in range(n + 1)]
        if pts[-1] < self.max_rpm - 1e-6:
            pts.append(self.max_rpm)
        return tuple(float(round(p, 6)) for p in pts)

    def covers(self, rpm: float) -> bool:
        return self.min_rpm <= rpm <= self.max_rpm


def chains(nodes, k: int) -> list[list[float]]:
    """``nodes`` cut into k contiguous chains, each ordered fastest first (continuation downwards)."""
    nodes = sorted(nodes)
    k = max(1, min(int(k), len(nodes)))
    cuts = np.array_split(np.arange(len(nodes)), k)
    return [[nodes[i] for i in reversed(c)] for c in reversed(cuts) if len(c)]


def interpolation_weight(lo: float, hi: float, rpm: float) -> float:
    """Weight of the upper node at rpm, linear in 1/rpm: the time limits scale as 1/rpm, so the
    interpolated shape's transition time follows the limit between the nodes."""
    if hi == lo:
        return 0.0
    return (1.0 / lo - 1.0 / rpm) / (1.0 / lo - 1.0 / hi)


class Shapes:
    """PhaseGrid and BernsteinShape of a problem at any speed without building them again (~3 ms).

    The angle grid, torque maps and shape basis do not depend on the engine speed:
    PhaseGrid.at_speed gives that speed's grid (test_dense_map checks it evaluates as a
    fresh one), and a copy of the shape points at it.
    """

    MEMO = 64
    PASSES = 10

    def __init__(self):
        self._base: dict[tuple, tuple] = {}
        self._fine: dict[tuple, PhaseGrid] = {}

    def at(self, prob: Problem, degree: int) -> BernsteinShape:
        k = (prob.replace(rpm=1.0), degree)
        base = self._base.get(k)
        if base is None:
            g = PhaseGrid(prob)
            base = (g, BernsteinShape(g, degree))
            if len(self._base) >= self.MEMO:
                self._base.clear()
            self._base[k] = base
        g = base[0].at_speed(prob)
        shape = copy.copy(base[1])
        shape.g = g
        # converge the brake scale's fixed point (the optimiser's 3 passes leave an interpolated
        # shape up to 1 % off the planned far-hump speed; the loop stops once converged)
        shape.passes = self.PASSES
        return shape

    def fine(self, prob: Problem) -> PhaseGrid:
        """The served plan's grid (plan.REFINE times finer) of prob, from one kept per problem family."""
        k = prob.replace(rpm=1.0)
        base = self._fine.get(k)
        if base is None:
            base = PhaseGrid(prob.replace(n_grid=prob.n_grid * REFINE))
            if len(self._fine) >= self.MEMO:
                self._fine.clear()
            self._fine[k] = base
        return base.at_speed(prob.replace(n_grid=prob.n_grid * REFINE))


def degree_of(x) -> int:
    return BernsteinShape.degree_of(np.asarray(x).size)


def evaluate_x(shape: BernsteinShape, x):
    """The profile of Nelder–Mead parameters x on ``shape``'s problem (None: would need a second sign)."""
    _, a, prof = shape.current(np.asarray(x, dtype=float))
    return prof if a >= 0 else None


class DenseMap:
    """Nodes, in-between serving and polishes over a PlannerService (``svc``); thread-safe.

    ``submit(key, fn)`` runs fn() in the background (the SolveScheduler's
    ``submit_call``: calls with one key share one run; None: no polishes);
    ``on_polished(job, solved)`` receives every finished polish; ``cancel``
    stops a running polish (the scheduler's shutdown event).
    """

    MEMO = 256
    LEAN = (0.0, 1 / 64, 1 / 32, 1 / 16, 1 / 8, 1 / 4, 1 / 2)

    def __init__(self, svc, config: MapConfig, submit: Callable | None = None,
                 on_polished: Callable | None = None, cancel: threading.Event | None = None):
        self.svc, self.cfg = svc, config
        self.processes = None            # an executor of worker processes for the polishes (None: in-thread)
        self.submit = submit
        self.on_polished = on_polished or (lambda job, solved: None)
        self.cancel = cancel
        self.nodes = np.array(config.nodes())
        self.shapes = Shapes()
        self._lean: dict[tuple, int] = {}         # (family, lo, hi) → index of the lean that passed last
        self._served: dict[tuple, Solved] = {}   # (job key, rate) → in-between plan served (until polished)
        self._lock = threading.Lock()
        self._polishing: set[str] = set()         # job keys whose polish is queued or running
        self._final: set[str] = set()             # job keys whose polish failed: their served plan is final
        self.stats = {'interpolated': 0, 'nearest': 0, 'covering': 0, 'polished': 0, 'polish_failed': 0,
                      'polish_skipped': 0, 'final_check_failed': 0, 'fallback': 0}

    # -- nodes ------------------------------------------------------------------------
    def bracket(self, rpm: float) -> tuple[float, float]:
        """(lower, upper) node speeds around rpm (equal on a node)."""
        i = int(np.searchsorted(self.nodes, rpm))
        if i < self.nodes.size and abs(self.nodes[i] - rpm) < 1e-6:
            return float(self.nodes[i]), float(self.nodes[i])
        return float(self.nodes[max(i - 1, 0)]), float(self.nodes[min(i, self.nodes.size - 1)])

    def node(self, prob: Problem, rpm: float) -> Entry | None:
        """The ok Nelder–Mead entry (with x) of prob's family at ``rpm``: a built node, or None."""
        e = self.svc.cache.get(prob.replace(rpm=rpm), METHOD)
        return e if e is not None and e.status == 'ok' and e.x is not None else None

    def built(self, prob: Problem) -> int:
        return sum(self.node(prob, r) is not None for r in self.nodes)

    # -- serving ----------------------------------------------------------------------
    @staticmethod
    def handles_method(method: str) -> bool:
        return method == METHOD

    def handles(self, job) -> bool:
        return job.method == METHOD and self.cfg.covers(job.rpm)

    def serve(self, job) -> Solved | None:
        """An in-between plan for ``job`` at once (and a polish queued), or None (solve it)."""
        if not self.handles(job):
            return None
        s = self._memo(job)
        if s is not None:
            return s
        prob, rate = job.problem, job.rate
        own = self.svc.cache.get(prob, METHOD)
        s = x0 = None
        if own is not None and own.status == 'ok' and own.current is not None:
            # a polish that stopped on its budget: not final for a full solve, but the best at this speed
            s = self._from_current(prob, rate, own.current, own.x, 'polished at this speed', own)
        if s is None:
            s, x0 = self._in_between(job)
            if s is None:
                return None
        return self._keep(job, s, x0)

    def fallback(self, job, why: str) -> Solved | None:
        """The answer when the plan at job's own speed (cached or just solved) fails the final check:
        an in-between or covering plan, provisional, with a polish queued; None if there is none."""
        if not self.handles(job):
            return None
        s = self._memo(job)
        if s is not None:
            return s
        s, x0 = self._in_between(job)
        if s is None:
            return None
        self.stats['fallback'] += 1
        self.svc.log(f'{job.describe()}: the plan at this speed fails the final check ({why}): serving '
                     f'{s.note}')
        s = Solved(s.plan, s.method, s.from_cache, f'{s.note}; the plan at this speed fails the final check ({why})')
        return self._keep(job, s, x0)

    def _in_between(self, job):
        s, x0 = self._between(job.problem, job.rate)
        if s is None:
            s, x0 = self._covering(job.problem, job.rate)
        if s is not None:
            s.plan.extra['x'] = x0           # the served shape's parameters (the polish starts there)
        return s, x0

    def _memo(self, job) -> Solved | None:
        with self._lock:
            return self._served.get((job.key, float(job.rate)))

    def _keep(self, job, s: Solved, x0) -> Solved:
        """Remember the served plan, mark it provisional while a better one is coming, queue its polish."""
        s.plan.extra['provisional'] = x0 is not None and self.polish_coming(job)
        with self._lock:
            if len(self._served) > self.MEMO:
                self._served.clear()
            self._served[(job.key, float(job.rate))] = s
        self._queue_polish(job, x0)          # nothing to polish (x0 None) for a polished one
        return s

    def polish_coming(self, job) -> bool:
        """Asked again, ``job`` will get a polished plan (polishes on, and this one has not failed)."""
        with self._lock:
            return bool(self.cfg.polish) and self.submit is not None and job.key not in self._final

    def neighbours(self, prob: Problem) -> tuple[Entry | None, Entry | None]:
        """The nearest solved speeds below and above prob.rpm: the map's nodes, and every other ok
        Nelder–Mead entry (polished speeds: the map grows denser where the engine runs)."""
        lo = hi = None
        tag = rpm_tag(prob.rpm)
        for e in self.svc.cache.entries(prob, METHOD):
            if e.status != 'ok' or e.x is None or rpm_tag(e.rpm) == tag:
                continue
            if e.rpm < prob.rpm:
                lo = e                     # entries come sorted by speed: the last below is the nearest
            elif hi is None:
                hi = e
        return lo, hi

    def _between(self, prob: Problem, rate: float):
        e_lo, e_hi = self.neighbours(prob)
        if e_lo is None or e_hi is None or e_lo.x.shape != e_hi.x.shape:
            return None, None
        lo, hi = e_lo.rpm, e_hi.rpm
        w = interpolation_weight(lo, hi, prob.rpm)
        what = f'interpolated between the map nodes {lo:g} and {hi:g} rpm'
        # Where the time limit binds, a shape a little short of it fails at this speed: lean the
        # weight towards the faster node's shape, in steps growing from 1/64 of the way, until the
        # plan passes (the loss grows with the lean: the least that passes is the one to serve).
        # Neighbouring speeds need about the same lean: start at the one that passed last in this
        # interval, going down while the next smaller passes too, else up (~2 tries, not ~5).
        def attempt(k):
            f = self.LEAN[k]
            wk = w + (1.0 - w) * f
            x = (1.0 - wk) * e_lo.x + wk * e_hi.x
            return self._from_x(prob, rate, x, what if f == 0 else f'{what}, leaning {100 * f:.3g} % to {hi:g}'), x

        mk = (prob.replace(rpm=1.0), lo, hi)
        k0 = self._lean.get(mk, 0)
        best = None
        s, x = attempt(k0)
        if s is not None:
            best = (k0, s, x)
            for k in range(k0 - 1, -1, -1):
                s, x = attempt(k)
                if s is None:
                    break
                best = (k, s, x)
        else:
            for k in range(k0 + 1, len(self.LEAN)):
                s, x = attempt(k)
                if s is not None:
                    best = (k, s, x)
                    break
            if best is None:
                for k in range(k0 - 1, -1, -1):    # (the lean that passed last was needed nearer the upper node)
                    s, x = attempt(k)
                    if s is not None:
                        best = (k, s, x)
                        break
        if best is not None:
            if len(self._lean) > self.MEMO:
                self._lean.clear()
            self._lean[mk] = best[0]
            self.stats['interpolated'] += 1
            return best[1], best[2]
        near = e_lo if prob.rpm - lo < hi - prob.rpm else e_hi
        s = self._from_x(prob, rate, near.x, f'the nearer map node {near.rpm:g} rpm ({what} fails a limit)')
        if s is not None:
            self.stats['nearest'] += 1
            return s, near.x
        return None, None

    def _covering(self, prob: Problem, rate: float):
        """The slowest ok plan made for a speed >= the request, re-verified at the request."""
        above = [e for e in self.svc.cache.entries(prob, METHOD)
                 if e.status == 'ok' and e.current is not None and e.rpm >= prob.rpm
                 and rpm_tag(e.rpm) != rpm_tag(prob.rpm)]
        for e in above:
            s = self._from_current(prob, rate, e.current, e.x, f'covering plan of {e.rpm:g} rpm', e)
            if s is not None:
                self.stats['covering'] += 1
                return s, e.x
        return None, None

    def _from_x(self, prob: Problem, rate: float, x, what: str) -> Solved | None:
        shape = self.shapes.at(prob, degree_of(x))
        prof = evaluate_x(shape, x)
        if not profile_ok(prob, prof):
            return None
        return self._solved(prob, rate, shape.g, prof, what, 0, 0.0)

    def _from_current(self, prob, rate, current, x, what, e: Entry) -> Solved | None:
        g = self.shapes.at(prob, degree_of(x) if x is not None else 6).g
        if current.shape != g.theta.shape:
            return None
        prof = g.evaluate(current)
        if not profile_ok(prob, prof):
            return None
        return self._solved(prob, rate, g, prof, what, e.evaluations, e.wall_time)

    def _solved(self, prob, rate, g, prof, what, evaluations, wall_time) -> Solved | None:
        """The served plan of a candidate profile, if it passes the final check (else None: the next)."""
        plan = plan_from_profile(METHOD, g, prof, fine=self.shapes.fine(prob), evaluations=evaluations,
                                 wall_time=wall_time)
        try:
            final_check(prob, plan, rate)
        except SolverFailed:
            self.stats['final_check_failed'] += 1
            return None
        plan.reference_gap = self.svc.reference_gap(prob, prof.loss)
        plan.extra['gap_looked_up'] = True        # NaN: no reference stored at this speed (serve need not look again)
        plan.extra['map'] = what
        return Solved(plan, METHOD, True, what)

    # -- polish -----------------------------------------------------------------------
    def _queue_polish(self, job, x0):
        if not self.cfg.polish or self.submit is None or x0 is None:
            return
        with self._lock:
            if job.key in self._polishing:
                return
            if len(self._polishing) >= self.cfg.max_polishes:
                # the engine moved on (a ramp): this speed keeps its served plan; asked again, it is
                # polished then (it is dropped from the served memo so that re-queues the polish)
                self.stats['polish_skipped'] += 1
                self._served.pop((job.key, float(job.rate)), None)
                return
            self._polishing.add(job.key)
        try:
            self.submit(f'polish:{job.key}', lambda: self._polish_logged(job, x0))
        except PlannerError:
            with self._lock:
                self._polishing.discard(job.key)     # shutting down: the served plan stays

    def _polish_logged(self, job, x0):
        try:
            return self.polish(job, x0)
        except PlannerError as e:     # cancelled or over its time limit: the served plan stays
            self.svc.log(f'polish of {job.describe()}: {e}')
        except Exception as e:  # noqa: BLE001 - a background polish never takes the node down
            self.svc.log(f'polish of {job.describe()} failed: {type(e).__name__}: {e}')
        finally:
            with self._lock:
                self._polishing.discard(job.key)
        self._forget(job)
        return None

    def refine(self, job) -> Solved:
        """The map's second pass: the speed of ``job`` (between two nodes) polished into a node of its
        own, from its in-between plan; not published.  SolverFailed if no feasible plan results."""
        s, x0 = self._in_between(job)
        out = self.polish(job, x0, publish=False) if s is not None else None
        if out is None:
            raise SolverFailed(f'no map node around {job.rpm:g} rpm gave a feasible polish')
        return out

    # a polish whose plan fails the final check (the served plan, 16x finer, runs up to ~0.8 % longer
    # than the grid it was optimised on) is polished again this much further inside the time limits
    FINAL_MARGINS = (0.0, 0.005, 0.01)

    def _final_ok(self, job) -> Solved | None:
        """The cached answer at job's speed if it passes the final check, else None."""
        s = self.svc.lookup(job)
        if s is None:
            return None
        try:
            final_check(job.problem, s.plan, job.rate)
        except SolverFailed:
            return None
        return s

    def polish(self, job, x0, publish: bool = True) -> Solved | None:
        """A short warm-started Nelder–Mead at the exact speed; its entry replaces the served plan
        (and goes to ``on_polished``).  None if it found no plan passing the final check (the served
        one stays, and is then final)."""
        prob = job.problem
        t0 = time.monotonic()
        guard = Guard(self.cancel, self.svc.cfg.solve_time_limit, f'polish of {job.describe()}')
        with self.svc.runs.lock(job.key):
            done = self.svc.runs.final(self.svc.cache.get(prob, METHOD))
            if done is not None and done.status == 'ok':
                ok = self._final_ok(job)
                if ok is not None:
                    self._forget(job)          # solved meanwhile (a full solve or a map node)
                    return ok
            budget = int(self.cfg.polish_evaluations)
            s = e = None
            evaluations = 0
            for extra in self.FINAL_MARGINS:       # each from the served x0 (it passes the final check)
                tighter = prob.replace(time_margin=prob.time_margin + extra) if extra else prob
                x, current, n, prof = self._nelder_mead(tighter, x0, budget, guard)
                evaluations += n
                if not profile_ok(tighter, prof):
                    continue
                # the loss of a current does not depend on the limits: its loss at prob too
                e = Entry(prob.rpm, METHOD, 'ok', current, x, float(prof.loss), evaluations,
                          float(time.monotonic() - t0), budget)
                s = self._from_current(prob, job.rate, e.current, e.x, 'polished at this speed', e)
                if s is not None:
                    break
            if s is None:
                self.stats['polish_failed'] += 1
                self.svc.log(f'polish @ {prob.rpm:g} rpm found no plan passing the final check: keeping the '
                             'served one')
                with self._lock:
                    if len(self._final) > self.MEMO:
                        self._final.clear()
                    self._final.add(job.key)
                self._forget(job)
                return None
            self.svc.cache.put(prob, METHOD, e)
            self.svc.runs.verifier.forget(prob, METHOD)
        self._forget(job)
        self.stats['polished'] += 1
        s = Solved(s.plan, METHOD, False, f'polished at this speed ({e.evaluations} evaluations, '
                                           f'{time.monotonic() - t0:.1f} s)')
        self.svc.log(f'polish {job.describe()}: {e.loss:.4g} J, {e.evaluations} evaluations, '
                     f'{time.monotonic() - t0:.1f} s')
        if publish:
            self.on_polished(job, s)
        return s

    def _nelder_mead(self, prob, x0, budget, guard):
        """(x, current, evaluations, profile) of a polish's Nelder–Mead: here, or in a worker process
        (waited on in short steps, so a cancel or the deadline still stops the wait)."""
        if self.processes is None:
            r = nelder_mead(GuardedGrid(prob, guard), x0=x0, max_evaluations=budget)
            return np.asarray(r.x, float), r.current, int(r.evaluations), r.profile
        left = None if guard.deadline is None else max(0.0, guard.deadline - time.monotonic())
        fut = self.processes.submit(polish_run, prob, np.asarray(x0, float), int(budget), left)
        while True:
            try:
                x, current, n = fut.result(timeout=0.05)
                break
            except FutureTimeout:
                try:
                    guard.check()
                except PlannerError:
                    fut.cancel()
                    raise
        return x, current, n, self.shapes.at(prob, degree_of(x)).g.evaluate(current)

    def _forget(self, job):
        """Drop the served plans of job's key (every rate): the next request is answered afresh."""
        with self._lock:
            for k in [k for k in self._served if k[0] == job.key]:
                del self._served[k]

    # -- building ---------------------------------------------------------------------
    def node_chains(self) -> list[list[float]]:
        return chains(self.nodes, self.cfg.chains)
