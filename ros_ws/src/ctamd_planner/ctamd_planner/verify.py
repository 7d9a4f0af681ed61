"""Never serve a violating plan: re-verify stored plans, check the sampled arrays.

Every plan (cached or new) is rebuilt from its stored current by evaluating it
on the *requested* problem's grid and must meet every limit at the requested
speed; then ``final_check``, the one check of what is served: the plan's
samples at the request's rate (sizes, finite, time strictly increasing, current
and voltage limits, one sign, 5–95 % time, duration, landing velocity).  The
dense map's in-between candidates and polishes pass that same check before
they are kept, so a plan the map picks is a plan the response can carry (the
served plan is evaluated 16x finer than the optimiser's grid: at low speeds its
duration is up to ~0.8 % longer, more than the time margin).
"""
from __future__ import annotations

import math
import threading

import numpy as np

from ctamd_model.metrics import t_5_95 as lift_t_5_95

from .cache import Entry, PlanCache
from .errors import SolverFailed
from .phase_plane import PhaseGrid, Problem
from .plan import Plan, plan_from_profile
from .yardstick import Yardstick

SAMPLED = ('time', 'theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage')


def profile_ok(prob: Problem, prof) -> bool:
    # the far-hump crossing (>= hump_velocity) is one of the profile's limits
    return prof is not None and prof.feasible


class Verifier:
    """Plans of 'ok' cache entries rebuilt on the requested problem, remembered per (key, speed)."""

    MEMO = 512

    def __init__(self, cache: PlanCache, log, yardstick: Yardstick | None = None):
        self.cache = cache
        self.log = log
        self.yardstick = yardstick or Yardstick(cache)     # the one the service's solves fill
        self._plans: dict[tuple, Plan] = {}
        self._lock = threading.Lock()

    def plan(self, prob: Problem, method: str, e: Entry, key: str) -> Plan | None:
        """The verified plan of entry ``e``; None if it does not fit the grid or violates a limit."""
        vk = (key, prob.rpm)
        with self._lock:
            p = self._plans.get(vk)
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
        # the gap to the yardstick (the collocation optimum of this problem), when it is stored
        plan.reference_gap = 0.0 if method == 'collocation' else self.yardstick.gap(prob, prof.loss, solve=False)
        with self._lock:
            if len(self._plans) > self.MEMO:
                self._plans.clear()
            self._plans[vk] = plan
        return plan

    def forget(self, prob: Problem, method: str):
        """Drop the remembered plan (e.g. the NM plan once its reference gap becomes known)."""
        with self._lock:
            self._plans.pop((self.cache.key(prob, method), prob.rpm), None)


def check_samples(prob: Problem, s: dict, method: str) -> None:
    """The last gate before a response: raise SolverFailed naming the failed check."""
    a, dr, lim = prob.suite.actuator, prob.suite.drive, prob.suite.limits
    t = s['time']
    n = t.size
    if n < 3:
        raise SolverFailed(f'sampled plan has {n} samples')
    for k in SAMPLED:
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


def final_check(prob: Problem, plan: Plan, rate: float) -> dict:
    """The one final check of a served plan: its samples at ``rate`` (Hz), checked by check_samples
    (SolverFailed names the failed check).  The samples are kept on the plan for that rate, so a plan
    checked once (a map candidate, a cached plan) is served without sampling it again."""
    rate = float(rate)
    memo = plan.extra.get('samples')
    if memo is not None and memo[0] == rate:
        return memo[1]
    s = plan.sample(rate)
    check_samples(prob, s, plan.method)
    plan.extra['samples'] = (rate, s)
    return s
