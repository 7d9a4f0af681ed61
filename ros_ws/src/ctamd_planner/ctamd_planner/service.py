"""The planner service logic: request → validated problem → plan (no rclpy).

``PlannerService`` is what the ROS node wraps:

    job    = svc.resolve(request)        # validate every field, build the Problem (raises InvalidRequest/Infeasible)
    solved = svc.lookup(job)             # answer at once from the cache (or the cheap baseline), else None
    solved = svc.solve(job)              # the full solve (blocking: run it in a worker thread)
    served = svc.serve(job, solved)      # sample at the request's rate, final check, metrics, message

``SolveScheduler`` runs ``solve`` on a small thread pool and lets concurrent
requests for the same problem share one Future.

Outcomes (typed errors → PlanTrajectory codes, see errors.py)
-------------------------------------------------------------
* **INVALID_REQUEST**: NaN/inf/zero/negative or out-of-range speed or sample
  rate, unknown valve kind, direction, method or topology, a negative or
  non-finite override, a gas force on anything but exhaust opening.
* **INFEASIBLE**, the message naming the binding limit: no plan meets the
  limits.  Nelder–Mead is a heuristic, so its failure alone does not prove it:
  the reference optimum (SLSQP on 8× more degrees of freedom, started from the
  Nelder–Mead result, time-limited) confirms it.  If the request tightens a
  drive limit (bus voltage, current limit, landing limit, topology, gas force)
  and the node's nominal problem at that speed is feasible, the tightened
  override is the binding limit ("bus_voltage" for a bus too low for the
  speed); otherwise it is the requirement the best plan misses (e.g.
  "total_time" above the feasible speed range), with the drive limits the best
  plan already saturates named in the message.  Known-infeasible outcomes are
  cached, and since the limits only tighten with speed, a speed above a
  confirmed infeasible one of the same problem is infeasible at once.
* **SOLVER_FAILED**: Nelder–Mead found no feasible plan but the reference did
  (served instead with method "reference" when ``fallback_to_reference``), a
  solve exceeded its time limit, or a plan failed the final sampled check.

Never serve a violating plan: every plan (cached or new) is rebuilt from its
stored current by evaluating it on the *requested* problem's grid and must
meet every limit at the requested speed; the sampled arrays are checked again
(sizes, finite, time strictly increasing, current and voltage limits, one sign,
5–95 % time, landing velocity) before a response is built.

Canonical valve kind: without a gas force the valve kind does not enter the
physics, so an exhaust request without gas force is solved (and cached) as the
intake problem and labelled exhaust.
"""
from __future__ import annotations

import dataclasses
import math
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ctamd_model import TOPOLOGIES, ParameterError, SuiteParams
from ctamd_model.metrics import t_5_95 as lift_t_5_95

from .baseline import baseline_trajectory
from .cache import Entry, PlanCache
from .errors import Infeasible, InvalidRequest, PlannerError, SolverFailed
from .optimiser import nelder_mead
from .phase_plane import DIRECTIONS, VALVE_KINDS, PhaseGrid, Problem
from .plan import Plan, plan_from_profile
from .reference import reference_optimum

METHODS = ('nelder_mead', 'reference', 'baseline')
HUMP_TOL = 1e-3            # relative tolerance on the planned far-hump velocity
SAMPLE_RATE_RANGE = (1.0e3, 1.0e6)   # Hz
OVERRIDE_RANGES = {        # (exclusive lower bound 0, inclusive upper bound)
    'bus_voltage': 1000.0,             # V
    'current_limit': 5000.0,           # A
    'landing_velocity_max': 10.0,      # m/s
    'gas_force_decay': 0.1,            # s
}
GAS_FORCE_MAX = 1.0e4      # N
# override → the limit it tightens, in the order blamed when several are tightened
TIGHTENED_LIMIT = {'bus_voltage': 'bus_voltage', 'current_limit': 'current_limit',
                   'landing_velocity_max': 'landing_velocity', 'topology': 'current_sign',
                   'gas_force_peak': 'gas_force'}


class SolveAborted(SolverFailed):
    """A solve was cancelled (shutdown) or ran past its time limit."""


# -- request ---------------------------------------------------------------------------
@dataclass(frozen=True)
class PlanRequest:
    """The PlanTrajectory request fields (0 / '' = node default)."""

    engine_speed_rpm: float
    valve_kind: str = 'intake'
    direction: str = 'open'
    method: str = ''
    sample_rate_hz: float = 0.0
    bus_voltage: float = 0.0
    current_limit: float = 0.0
    landing_velocity_max: float = 0.0
    topology: str = ''
    gas_force_peak: float = 0.0
    gas_force_decay: float = 0.0

    @classmethod
    def from_msg(cls, msg) -> 'PlanRequest':
        return cls(**{f.name: getattr(msg, f.name) for f in dataclasses.fields(cls)})


@dataclass
class ServiceConfig:
    method: str = 'nelder_mead'          # default method
    sample_rate_hz: float = 20000.0      # default sample rate (the driver's control rate)
    hump_velocity: float = 0.12          # m/s over the far hump
    max_evaluations: int = 15000         # Nelder–Mead budget
    min_speed_rpm: float = 100.0
    max_speed_rpm: float = 20000.0
    confirm_with_reference: bool = True  # confirm a Nelder–Mead failure with the reference before INFEASIBLE
    fallback_to_reference: bool = True   # serve the reference plan when Nelder–Mead fails but it succeeds
    reference_time_limit: float = 60.0   # s, per reference solve
    solve_time_limit: float = 600.0      # s, per Nelder–Mead solve

    def __post_init__(self):
        if self.method not in METHODS:
            raise ValueError(f'method must be one of {METHODS}, got {self.method!r}')
        lo, hi = SAMPLE_RATE_RANGE
        if not (math.isfinite(self.sample_rate_hz) and lo <= self.sample_rate_hz <= hi):
            raise ValueError(f'sample_rate_hz must be in [{lo:g}, {hi:g}] Hz, got {self.sample_rate_hz!r}')
        if not (math.isfinite(self.hump_velocity) and self.hump_velocity > 0):
            raise ValueError(f'hump_velocity must be > 0, got {self.hump_velocity!r}')
        if int(self.max_evaluations) < 10:
            raise ValueError(f'max_evaluations must be >= 10, got {self.max_evaluations!r}')
        if not (0 < self.min_speed_rpm < self.max_speed_rpm and math.isfinite(self.max_speed_rpm)):
            raise ValueError('need 0 < min_speed_rpm < max_speed_rpm')
        for n in ('reference_time_limit', 'solve_time_limit'):
            if not getattr(self, n) > 0:
                raise ValueError(f'{n} must be > 0')


@dataclass(frozen=True)
class Job:
    """A validated request."""

    rpm: float
    valve_kind: str               # as requested (the label of the answer)
    direction: str
    method: str
    rate: float                   # Hz
    problem: Problem              # the problem solved (canonical kind, overrides applied)
    nominal: Problem              # the same without overrides (diagnosis, warm starts)
    overrides: tuple              # ((name, value), ...) as applied
    tightened: tuple              # override names stricter than the node's model
    key: str                      # cache key of (problem, method): requests with one key share one solve

    def describe(self) -> str:
        ov = ''.join(f', {k}={v:g}' if isinstance(v, float) else f', {k}={v}' for k, v in self.overrides)
        return f'{self.method} {self.valve_kind}/{self.direction} @ {self.rpm:g} rpm{ov}'


@dataclass
class Solved:
    """A verified plan for one job's problem (any sample rate)."""

    plan: Plan
    method: str                   # method that made it (may be 'reference' as a fallback)
    from_cache: bool
    note: str = ''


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


# -- cancellation ------------------------------------------------------------------
class Guard:
    """Checked at every objective evaluation: raises SolveAborted on cancel or deadline."""

    def __init__(self, cancel: threading.Event | None = None, time_limit: float | None = None, what='solve'):
        self.cancel = cancel
        self.deadline = None if time_limit is None else time.monotonic() + time_limit
        self.time_limit = time_limit
        self.what = what

    def check(self):
        if self.cancel is not None and self.cancel.is_set():
            raise SolveAborted(f'{self.what} cancelled (planner shutting down)')
        if self.deadline is not None and time.monotonic() > self.deadline:
            raise SolveAborted(f'{self.what} exceeded its time limit of {self.time_limit:g} s')

    def sub(self, time_limit: float, what: str) -> 'Guard':
        left = None if self.deadline is None else self.deadline - time.monotonic()
        return Guard(self.cancel, time_limit if left is None else max(0.0, min(time_limit, left)), what)


class GuardedGrid(PhaseGrid):
    """A PhaseGrid that checks a Guard in the calls every objective evaluation makes.

    The optimisers cannot be interrupted from outside, but every evaluation of a
    current profile goes through the grid (work, times, the profile): hooking
    those lets a solve stop within one evaluation (~ms) of a cancel or deadline,
    whichever of them a given optimiser version calls.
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

    def times(self, *args, **kw):
        self._check()
        return super().times(*args, **kw)

    def cumwork(self, *args, **kw):
        self._check()
        return super().cumwork(*args, **kw)


def _finite(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InvalidRequest(f'{name} must be a finite number, got {v!r}')
    return float(v)


def profile_ok(prob: Problem, prof) -> bool:
    return (prof is not None and prof.feasible
            and abs(prof.hump_velocity / prob.hump_velocity - 1.0) <= HUMP_TOL)


def check_samples(prob: Problem, s: dict, method: str) -> None:
    """The last gate before a response: raise SolverFailed naming the failed check."""
    a, dr, lim = prob.suite.actuator, prob.suite.drive, prob.suite.limits
    t = s['time']
    names = ('time', 'theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage')
    n = t.size
    if n < 3:
        raise SolverFailed(f'sampled plan has {n} samples')
    for k in names:
        if s[k].shape != t.shape:
            raise SolverFailed(f'sampled {k} has {s[k].size} samples, time has {n}')
        if not np.all(np.isfinite(s[k])):
            raise SolverFailed(f'sampled {k} is not finite')
    if abs(t[0]) > 1e-12 or np.any(np.diff(t) <= 0):
        raise SolverFailed('sampled time does not start at 0 and increase strictly')
    ipk = float(np.max(np.abs(s['current'])))
    if ipk > dr.current_limit * (1 + 1e-6):
        raise SolverFailed(f'sampled peak current {ipk:.4g} A exceeds {dr.current_limit:g} A')
    vpk = float(np.max(np.abs(s['voltage'])))
    if vpk > dr.bus_voltage * 1.02:
        raise SolverFailed(f'sampled peak voltage {vpk:.4g} V exceeds the bus {dr.bus_voltage:g} V')
    if dr.unipolar and np.any(s['current'] * dr.current_sign < -0.05):
        raise SolverFailed(f'sampled current has both signs on a {dr.topology}')
    opening = prob.direction == 'open'
    t595 = float(lift_t_5_95(t, s['lift'], a.full_lift, opening))
    if not math.isfinite(t595) or t595 > prob.t_5_95_limit * (1 + 1e-3):
        raise SolverFailed(f'sampled 5-95 % time {t595 * 1e3:.4g} ms exceeds {prob.t_5_95_limit * 1e3:.4g} ms')
    if t[-1] > prob.total_time_limit * (1 + 1e-3):
        raise SolverFailed(f'sampled duration {t[-1] * 1e3:.4g} ms exceeds {prob.total_time_limit * 1e3:.4g} ms')
    v_land = abs(a.r * s['omega_m'][-1])
    if v_land > lim.landing_velocity_max * (1 + 1e-3):
        raise SolverFailed(f'sampled landing velocity {v_land:.3g} m/s exceeds {lim.landing_velocity_max:g} m/s')


# -- the service -------------------------------------------------------------------
class PlannerService:
    """Validation, cache, solves and serving; thread-safe (lookups and solves may run concurrently)."""

    def __init__(self, suite: SuiteParams | None = None, cache: PlanCache | None = None,
                 config: ServiceConfig | None = None, log=None):
        self.suite = suite or SuiteParams()
        self.cache = cache if cache is not None else PlanCache(None)
        self.cfg = config or ServiceConfig()
        self.log = log if log is not None else (lambda msg: None)
        self._locks: dict[str, threading.Lock] = {}
        self._locks_guard = threading.Lock()
        self._verified: dict[tuple, Plan] = {}          # (cache key, exact rpm) → verified plan
        self._verified_lock = threading.Lock()
        self.stats = {'solves': 0, 'cache_hits': 0}

    # -- validation ----------------------------------------------------------------
    def resolve(self, req: PlanRequest) -> Job:
        cfg = self.cfg
        rpm = _finite('engine_speed_rpm', req.engine_speed_rpm)
        if rpm <= 0:
            raise InvalidRequest(f'engine_speed_rpm must be > 0, got {rpm:g}')
        if not cfg.min_speed_rpm <= rpm <= cfg.max_speed_rpm:
            raise InvalidRequest(f'engine_speed_rpm {rpm:g} is out of range '
                                 f'[{cfg.min_speed_rpm:g}, {cfg.max_speed_rpm:g}] rpm')
        kind, direction, method = str(req.valve_kind), str(req.direction), str(req.method) or cfg.method
        if kind not in VALVE_KINDS:
            raise InvalidRequest(f'valve_kind must be one of {VALVE_KINDS}, got {kind!r}')
        if direction not in DIRECTIONS:
            raise InvalidRequest(f'direction must be one of {DIRECTIONS}, got {direction!r}')
        if method not in METHODS:
            raise InvalidRequest(f'method must be one of {METHODS} (or "" for the default), got {method!r}')
        rate = _finite('sample_rate_hz', req.sample_rate_hz)
        if rate == 0:
            rate = cfg.sample_rate_hz
        lo, hi = SAMPLE_RATE_RANGE
        if not lo <= rate <= hi:
            raise InvalidRequest(f'sample_rate_hz must be in [{lo:g}, {hi:g}] Hz (0 = default), got {rate:g}')
        ov = {}
        for name, top in OVERRIDE_RANGES.items():
            v = _finite(name, getattr(req, name))
            if v < 0:
                raise InvalidRequest(f'{name} must be >= 0 (0 = default), got {v:g}')
            if v > top:
                raise InvalidRequest(f'{name} {v:g} is out of range (0, {top:g}]')
            if v > 0:
                ov[name] = v
        gas = _finite('gas_force_peak', req.gas_force_peak)
        if gas < 0 or gas > GAS_FORCE_MAX:
            raise InvalidRequest(f'gas_force_peak must be in [0, {GAS_FORCE_MAX:g}] N, got {gas:g}')
        if gas > 0:
            if (kind, direction) != ('exhaust', 'open'):
                raise InvalidRequest(f'a gas force applies to exhaust opening only, not {kind}/{direction}')
            ov['gas_force_peak'] = gas
        topo = str(req.topology)
        if topo:
            if topo not in TOPOLOGIES:
                raise InvalidRequest(f'topology must be one of {TOPOLOGIES} (or "" for the default), got {topo!r}')
            if topo != self.suite.drive.topology:
                ov['topology'] = topo

        s = self.suite
        try:
            drive = dataclasses.replace(s.drive, **{k: ov[k] for k in ('bus_voltage', 'current_limit', 'topology')
                                                    if k in ov})
            limits = dataclasses.replace(s.limits, **({'landing_velocity_max': ov['landing_velocity_max']}
                                                      if 'landing_velocity_max' in ov else {}))
        except ParameterError as e:
            raise InvalidRequest(str(e)) from e
        suite = dataclasses.replace(s, drive=drive, limits=limits)
        if limits.landing_velocity_max <= cfg.hump_velocity:
            raise Infeasible('landing_velocity', f'landing limit {limits.landing_velocity_max:g} m/s is below the '
                             f'planned far-hump crossing speed {cfg.hump_velocity:g} m/s (the valve accelerates '
                             'from the hump onto the contact)')
        solve_kind = kind if gas > 0 else 'intake'
        pkw = dict(rpm=rpm, direction=direction, valve_kind=solve_kind, hump_velocity=cfg.hump_velocity,
                   gas_force_peak=gas)
        if 'gas_force_decay' in ov:
            if gas == 0:
                ov.pop('gas_force_decay')          # meaningless without a gas force
            else:
                pkw['gas_force_decay'] = ov['gas_force_decay']
        prob = Problem(suite, **pkw)
        prob.check_drive()                         # Infeasible('current_sign') for a wrong one-sign drive
        nominal = Problem(s, rpm=rpm, direction=direction, valve_kind='intake', hump_velocity=cfg.hump_velocity)
        tight = []
        if ov.get('bus_voltage', math.inf) < s.drive.bus_voltage:
            tight.append('bus_voltage')
        if ov.get('current_limit', math.inf) < s.drive.current_limit:
            tight.append('current_limit')
        if ov.get('landing_velocity_max', math.inf) < s.limits.landing_velocity_max:
            tight.append('landing_velocity_max')
        if 'topology' in ov and drive.unipolar and not s.drive.unipolar:
            tight.append('topology')
        if gas > 0:
            tight.append('gas_force_peak')
        return Job(rpm, kind, direction, method, rate, prob, nominal, tuple(sorted(ov.items())), tuple(tight),
                   self.cache.key(prob, method))

    # -- cache lookups -------------------------------------------------------------
    def _final(self, e: Entry | None) -> Entry | None:
        """The entry if it is a final answer for this configuration (not a too-small-budget NM run)."""
        if e is None:
            return None
        if e.method == 'nelder_mead' and e.hit_budget and e.budget < int(self.cfg.max_evaluations):
            return None
        return e

    def _lock(self, key: str) -> threading.Lock:
        with self._locks_guard:
            return self._locks.setdefault(key, threading.Lock())

    def _verify(self, prob: Problem, method: str, e: Entry, key: str) -> Plan | None:
        """Rebuild the plan of an 'ok' entry on the requested problem; None if it violates a limit."""
        vk = (key, prob.rpm)
        with self._verified_lock:
            p = self._verified.get(vk)
        if p is not None:
            return p
        if e.current is None:
            return None
        g = PhaseGrid(prob)
        if e.current.shape != g.theta.shape:
            return None
        prof = g.evaluate(e.current)
        if not profile_ok(prob, prof):
            self.log(f'cached {method} plan @ {prob.rpm:g} rpm fails re-verification '
                     f'({prof.worst()[0]}): solving again')
            return None
        plan = plan_from_profile(method, g, prof, evaluations=e.evaluations, wall_time=e.wall_time)
        if method == 'nelder_mead':
            ref = self.cache.get(prob, 'reference')
            if ref is not None and ref.status == 'ok' and ref.loss > 0:
                plan.reference_gap = float(prof.loss / ref.loss - 1.0)
        with self._verified_lock:
            if len(self._verified) > 512:
                self._verified.clear()
            self._verified[vk] = plan
        return plan

    def _from_entry(self, job_prob: Problem, method: str, e: Entry, from_cache: bool) -> Solved | None:
        """Solved for an entry, or raise its cached error; None if it must be solved again."""
        if e.status == 'infeasible':
            raise Infeasible(e.limit or 'unknown', e.message)
        if e.status == 'solver_failed':
            ref = self._final(self.cache.get(job_prob, 'reference'))
            if method == 'nelder_mead' and self.cfg.fallback_to_reference and ref is not None and ref.status == 'ok':
                plan = self._verify(job_prob, 'reference', ref, self.cache.key(job_prob, 'reference'))
                if plan is not None:
                    return Solved(plan, 'reference', from_cache, f'fallback: {e.message}')
            raise SolverFailed(e.message)
        plan = self._verify(job_prob, method, e, self.cache.key(job_prob, method))
        return None if plan is None else Solved(plan, method, from_cache)

    def _infeasible_below(self, prob: Problem, method: str) -> Entry | None:
        """A confirmed infeasible entry of the same problem at a speed <= prob.rpm (limits only tighten)."""
        for e in self.cache.entries(prob, method):
            if e.rpm <= prob.rpm and e.status == 'infeasible' and self._final(e) is not None:
                return e
        return None

    def lookup(self, job: Job) -> Solved | None:
        """Answer at once if the cache (or the cheap baseline) can; None = needs a solve."""
        if job.method == 'baseline':
            return Solved(self._baseline(job.problem), 'baseline', False)
        e = self._final(self.cache.get(job.problem, job.method))
        if e is not None:
            s = self._from_entry(job.problem, job.method, e, True)
            if s is not None:
                self.stats['cache_hits'] += 1
                return s
        below = self._infeasible_below(job.problem, job.method)
        if below is not None:
            raise Infeasible(below.limit, f'{below.message} (already infeasible at {below.rpm:g} rpm; '
                                          'the limits only tighten with speed)')
        return None

    # -- solves --------------------------------------------------------------------
    def solve(self, job: Job, cancel: threading.Event | None = None) -> Solved:
        """Blocking: the cached answer or a new solve (stored in the cache)."""
        guard = Guard(cancel, self.cfg.solve_time_limit, f'solve of {job.describe()}')
        with self._lock(job.key):
            s = self.lookup(job)
            if s is not None:
                return s
            self.stats['solves'] += 1
            if job.method == 'nelder_mead':
                return self._solve_nm(job, guard)
            return self._solve_reference(job, guard)

    def _nm_entry(self, prob: Problem, guard: Guard) -> tuple[Entry, bool]:
        """(final NM entry for prob, fresh) — from the cache or a new warm-started solve."""
        cached = self.cache.get(prob, 'nelder_mead')
        e = self._final(cached)
        if e is not None:
            return e, False
        g = GuardedGrid(prob, guard)
        x0, src = None, 'generic start'
        if cached is not None and cached.x is not None:
            x0, src = cached.x, f'its own {cached.evaluations}-evaluation run'
        else:
            nb = self.cache.nearest(prob, 'nelder_mead', lambda en: en.x is not None and en.status == 'ok')
            nominal = self._nominal_of(prob)
            if nb is None and prob.key() != nominal.key():
                nb = self.cache.nearest(nominal, 'nelder_mead',
                                        lambda en: en.x is not None and en.status == 'ok', same_speed=True)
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
        return e, True

    def _nominal_of(self, prob: Problem) -> Problem:
        return Problem(self.suite, rpm=prob.rpm, direction=prob.direction, valve_kind='intake',
                       hump_velocity=prob.hump_velocity)

    def _reference_entry(self, prob: Problem, nm: Entry, guard: Guard) -> Entry | None:
        """Final reference entry (cache or a new solve from the NM current); None if it timed out."""
        e = self._final(self.cache.get(prob, 'reference'))
        if e is not None:
            return e
        g = GuardedGrid(prob, guard.sub(self.cfg.reference_time_limit, 'reference solve'))
        starts = [nm.current] if nm is not None and nm.current is not None else []
        try:
            r = reference_optimum(g, starts=starts)
        except SolveAborted as err:
            if guard.cancel is not None and guard.cancel.is_set():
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
        with self._verified_lock:      # the NM plan of this speed now has a reference gap to report
            self._verified.pop((self.cache.key(prob, 'nelder_mead'), prob.rpm), None)
        return e

    def _solve_nm(self, job: Job, guard: Guard) -> Solved:
        prob = job.problem
        nm, fresh = self._nm_entry(prob, guard)
        if nm.status == 'ok':
            plan = self._verify(prob, 'nelder_mead', nm, job.key)
            if plan is None:
                raise SolverFailed('the Nelder–Mead plan failed verification on the requested problem')
            return Solved(plan, 'nelder_mead', not fresh)
        # Nelder–Mead failed: is the problem infeasible, or did the heuristic miss?
        ref = self._reference_entry(prob, nm, guard) if self.cfg.confirm_with_reference else None
        if ref is not None and ref.status == 'ok':
            nm.status = 'solver_failed'
            nm.message += f'; the reference optimum is feasible ({ref.loss:.4g} J)'
            self.cache.put(prob, 'nelder_mead', nm)
            return self._from_entry(prob, 'nelder_mead', nm, False)
        limit, msg = self._diagnose(job, nm, ref, guard)
        nm.status, nm.limit, nm.message = 'infeasible', limit, msg
        self.cache.put(prob, 'nelder_mead', nm)
        raise Infeasible(limit, msg)

    def _solve_reference(self, job: Job, guard: Guard) -> Solved:
        prob = job.problem
        nm, _ = self._nm_entry(prob, guard)
        ref = self._reference_entry(prob, nm, guard)
        if ref is None:
            raise SolverFailed(f'the reference solve did not finish within {self.cfg.reference_time_limit:g} s')
        if ref.status == 'ok':
            plan = self._verify(prob, 'reference', ref, job.key)
            if plan is None:
                raise SolverFailed('the reference plan failed verification on the requested problem')
            return Solved(plan, 'reference', False)
        if ref.status == 'solver_failed':
            raise SolverFailed(ref.message)
        limit, msg = self._diagnose(job, nm, ref, guard)
        ref.limit, ref.message = limit, msg
        self.cache.put(prob, 'reference', ref)
        raise Infeasible(limit, msg)

    def _diagnose(self, job: Job, nm: Entry, ref: Entry | None, guard: Guard) -> tuple[str, str]:
        """Name the binding limit of a problem no method could solve."""
        prob = job.problem
        best = ref if ref is not None and ref.current is not None else nm
        g = PhaseGrid(prob)
        prof = g.evaluate(best.current) if best.current is not None else None
        worst, v = prof.worst() if prof is not None else ('stall', math.inf)
        how = 'the reference optimum' if best is ref else 'Nelder–Mead'
        miss = 'the valve stalls before the far hump' if worst == 'stall' else f'exceeds {worst} by {100 * v:.2g} %'
        checked = '' if ref is not None else (' (not confirmed by the reference optimum)'
                                              if self.cfg.confirm_with_reference else '')
        if job.tightened:
            with self._lock(self.cache.key(job.nominal, 'nelder_mead')):
                nom, _ = self._nm_entry(job.nominal, guard)
            if nom.status == 'ok':
                names = [TIGHTENED_LIMIT[t] for t in job.tightened]
                limit = worst if worst in names else names[0]
                name = next(t for t in job.tightened if TIGHTENED_LIMIT[t] == limit)
                val = dict(job.overrides)[name]
                nominal_val = {'bus_voltage': self.suite.drive.bus_voltage,
                               'current_limit': self.suite.drive.current_limit,
                               'landing_velocity_max': self.suite.limits.landing_velocity_max,
                               'topology': self.suite.drive.topology, 'gas_force_peak': 0.0}[name]
                return limit, (f'{name} {val} is too {"low" if name != "gas_force_peak" else "high"} for '
                               f'{job.rpm:g} rpm: the plan meets every limit with the node\'s {name} '
                               f'{nominal_val}, but with {val} the best plan of {how} {miss}{checked}')
        if worst == 'stall':
            return 'current_limit', f'the valve cannot be moved over its hump within the drive limits{checked}'
        active = []
        if prof is not None:
            if float(np.max(np.abs(prof.current))) >= 0.98 * prob.suite.drive.current_limit:
                active.append(f'current_limit ({prob.suite.drive.current_limit:g} A)')
            if prof.violations.get('bus_voltage', -1.0) >= -0.05:
                active.append(f'bus_voltage ({prob.suite.drive.bus_voltage:g} V)')
        what = {'t_5_95': f'5-95 % time ({prob.t_5_95_limit * 1e3:.3g} ms allowed)',
                'total_time': f'whole-transition time ({prob.total_time_limit * 1e3:.3g} ms allowed)'}.get(worst, worst)
        return worst, (f'no plan meets the {what} at {job.rpm:g} rpm: {how} exceeds it by {100 * v:.2g} %'
                       + (f'; drive limits saturated: {", ".join(active)}' if active else '') + checked)

    # -- baseline ----------------------------------------------------------------
    def _baseline(self, prob: Problem) -> Plan:
        t, th, om, al, cur, volt, res, T = baseline_trajectory(prob)
        plan = Plan('baseline', prob, t, th, om, al, cur, volt)
        m = plan.metrics()
        dr = prob.suite.drive
        if dr.unipolar and m['current_sign'] == 2:
            raise Infeasible('current_sign', f'the cubic baseline needs current of both signs; the {dr.topology} '
                             'carries one')
        if m['peak_current'] > dr.current_limit:
            raise Infeasible('current_limit', f'the baseline needs {m["peak_current"]:.1f} A, the limit is '
                             f'{dr.current_limit:g} A')
        if m['peak_voltage'] > dr.bus_voltage:
            raise Infeasible('bus_voltage', f'the baseline needs {m["peak_voltage"]:.1f} V, the bus gives '
                             f'{dr.bus_voltage:g} V')
        if m['duration'] > prob.total_time_limit:
            raise Infeasible('total_time', f'the baseline takes {m["duration"] * 1e3:.3g} ms, '
                             f'{prob.total_time_limit * 1e3:.3g} ms allowed')
        return plan

    # -- serving -----------------------------------------------------------------
    def serve(self, job: Job, solved: Solved) -> Served:
        """Sample at the job's rate, check the samples, build metrics and the message."""
        plan = solved.plan
        samples = plan.sample(job.rate)
        check_samples(job.problem, samples, solved.method)
        m = plan.metrics()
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
        return Served(job, solved, samples, m, msg)

    def plan(self, req: PlanRequest, cancel: threading.Event | None = None) -> Served:
        """Synchronous convenience: resolve, lookup or solve, serve."""
        job = self.resolve(req)
        s = self.lookup(job)
        if s is None:
            s = self.solve(job, cancel)
        return self.serve(job, s)

    def grid_jobs(self, speeds, directions=DIRECTIONS, method: str | None = None) -> list[Job]:
        """Jobs for a speed grid, fastest first (each warm-starts the next slower one)."""
        jobs = []
        for rpm in sorted({float(r) for r in speeds}, reverse=True):
            for d in directions:
                jobs.append(self.resolve(PlanRequest(rpm, 'intake', d, method or self.cfg.method)))
        return jobs


# -- scheduling ------------------------------------------------------------------------
class SolveScheduler:
    """A small thread pool for solves; requests with one job key share one Future."""

    def __init__(self, service: PlannerService, workers: int = 2):
        self.svc = service
        self.cancel = threading.Event()
        self.pool = ThreadPoolExecutor(max_workers=max(1, int(workers)), thread_name_prefix='planner-solve')
        self._inflight: dict[str, Future] = {}
        self._lock = threading.Lock()
        self.shared = 0

    def submit(self, job: Job) -> tuple[Future, bool]:
        """(future of svc.solve(job), shared) — shared is True if it joined a solve already in flight."""
        with self._lock:
            f = self._inflight.get(job.key)
            if f is not None and not f.done():
                self.shared += 1
                return f, True
            if self.cancel.is_set():
                raise SolveAborted('planner shutting down')
            f = self.pool.submit(self.svc.solve, job, self.cancel)
            self._inflight[job.key] = f
            f.add_done_callback(lambda fut, k=job.key: self._done(k, fut))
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


__all__ = ['METHODS', 'PlanRequest', 'ServiceConfig', 'Job', 'Solved', 'Served', 'PlannerService',
           'SolveScheduler', 'SolveAborted', 'Guard', 'GuardedGrid', 'check_samples', 'profile_ok',
           'PlannerError']
