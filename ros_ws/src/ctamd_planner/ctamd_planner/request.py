"""A plan request, validated field by field, and its resolution into a Job.

``PlanRequest`` checks every field on its own when built (each bad one raises
InvalidRequest naming it); ``resolve`` then applies what depends on the node
(speed range, defaults, its model) and builds the Problem to solve.

Canonical valve kind: without a gas force the valve kind does not enter the
physics, so an exhaust request without gas force is solved (and cached) as the
intake problem and labelled exhaust.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

from ctamd_model import TOPOLOGIES, ParameterError, SuiteParams

from .config import SAMPLE_RATE_RANGE, ServiceConfig
from .errors import Infeasible, InvalidRequest
from .phase_plane import DIRECTIONS, VALVE_KINDS, Problem
from .solvers import SOLVERS

OVERRIDE_RANGES = {        # (exclusive lower bound 0, inclusive upper bound)
    'bus_voltage': 1000.0,             # V
    'current_limit': 5000.0,           # A
    'landing_velocity_max': 10.0,      # m/s
    'gas_force_decay': 0.1,            # s
}
GAS_FORCE_MAX = 1.0e4      # N


def _finite(name, v) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise InvalidRequest(f'{name} must be a finite number, got {v!r}', name)
    return float(v)


def _one_of(name, v, allowed, default_ok=False) -> str:
    v = str(v)
    if not (v in allowed or (default_ok and v == '')):
        default = ' (or "" for the default)' if default_ok else ''
        raise InvalidRequest(f'{name} must be one of {allowed}{default}, got {v!r}', name)
    return v


@dataclass(frozen=True)
class PlanRequest:
    """The PlanTrajectory request fields (0 / '' = node default), each checked on its own."""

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

    def __post_init__(self):
        put = lambda k, v: object.__setattr__(self, k, v)   # noqa: E731 - frozen: normalise in place
        rpm = _finite('engine_speed_rpm', self.engine_speed_rpm)
        if rpm <= 0:
            raise InvalidRequest(f'engine_speed_rpm must be > 0, got {rpm:g}', 'engine_speed_rpm')
        put('engine_speed_rpm', rpm)
        put('valve_kind', _one_of('valve_kind', self.valve_kind, VALVE_KINDS))
        put('direction', _one_of('direction', self.direction, DIRECTIONS))
        put('method', _one_of('method', self.method, tuple(SOLVERS), default_ok=True))
        rate = _finite('sample_rate_hz', self.sample_rate_hz)
        lo, hi = SAMPLE_RATE_RANGE
        if rate != 0 and not lo <= rate <= hi:
            raise InvalidRequest(f'sample_rate_hz must be in [{lo:g}, {hi:g}] Hz (0 = default), got {rate:g}',
                                 'sample_rate_hz')
        put('sample_rate_hz', rate)
        for name, top in OVERRIDE_RANGES.items():
            v = _finite(name, getattr(self, name))
            if v < 0:
                raise InvalidRequest(f'{name} must be >= 0 (0 = default), got {v:g}', name)
            if v > top:
                raise InvalidRequest(f'{name} {v:g} is out of range (0, {top:g}]', name)
            put(name, v)
        gas = _finite('gas_force_peak', self.gas_force_peak)
        if gas < 0 or gas > GAS_FORCE_MAX:
            raise InvalidRequest(f'gas_force_peak must be in [0, {GAS_FORCE_MAX:g}] N, got {gas:g}', 'gas_force_peak')
        if gas > 0 and (self.valve_kind, self.direction) != ('exhaust', 'open'):
            raise InvalidRequest(f'a gas force applies to exhaust opening only, not {self.valve_kind}/'
                                 f'{self.direction}', 'gas_force_peak')
        put('gas_force_peak', gas)
        put('topology', _one_of('topology', self.topology, TOPOLOGIES, default_ok=True))

    @classmethod
    def from_fields(cls, obj) -> 'PlanRequest':
        """From anything with the request's attributes (the PlanTrajectory request message)."""
        return cls(**{f.name: getattr(obj, f.name) for f in dataclasses.fields(cls)})


@dataclass(frozen=True)
class Job:
    """A request resolved against the node: the problem to solve and how to answer."""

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


def resolve(req: PlanRequest, suite: SuiteParams, cfg: ServiceConfig, key: Callable[[Problem, str], str]) -> Job:
    """The Job of a request on the node's model and settings; ``key(problem, method)`` is the cache key."""
    rpm = req.engine_speed_rpm
    if not cfg.min_speed_rpm <= rpm <= cfg.max_speed_rpm:
        raise InvalidRequest(f'engine_speed_rpm {rpm:g} is out of range '
                             f'[{cfg.min_speed_rpm:g}, {cfg.max_speed_rpm:g}] rpm', 'engine_speed_rpm')
    kind, direction = req.valve_kind, req.direction
    method, rate = req.method or cfg.method, req.sample_rate_hz or cfg.sample_rate_hz
    ov = {k: getattr(req, k) for k in OVERRIDE_RANGES if getattr(req, k) > 0}
    gas = req.gas_force_peak
    if gas > 0:
        ov['gas_force_peak'] = gas
    if req.topology and req.topology != suite.drive.topology:
        ov['topology'] = req.topology
    try:
        drive = dataclasses.replace(suite.drive, **{k: ov[k] for k in ('bus_voltage', 'current_limit', 'topology')
                                                    if k in ov})
        limits = dataclasses.replace(suite.limits, **({'landing_velocity_max': ov['landing_velocity_max']}
                                                      if 'landing_velocity_max' in ov else {}))
    except ParameterError as e:     # a combination the model rejects: name the overrides involved
        raise InvalidRequest(str(e), ','.join(k for k in ('bus_voltage', 'current_limit', 'topology',
                                                          'landing_velocity_max') if k in ov)) from e
    if limits.landing_velocity_max <= cfg.hump_velocity:
        raise Infeasible('landing_velocity', f'landing limit {limits.landing_velocity_max:g} m/s is below the '
                         f'planned far-hump crossing speed {cfg.hump_velocity:g} m/s (the valve accelerates '
                         'from the hump onto the contact)')
    pkw = dict(rpm=rpm, direction=direction, valve_kind=kind if gas > 0 else 'intake',
               hump_velocity=cfg.hump_velocity, gas_force_peak=gas, time_margin=cfg.time_margin)
    if 'gas_force_decay' in ov:
        if gas == 0:
            ov.pop('gas_force_decay')          # meaningless without a gas force
        else:
            pkw['gas_force_decay'] = ov['gas_force_decay']
    prob = Problem(dataclasses.replace(suite, drive=drive, limits=limits), **pkw)
    prob.check_drive()                         # Infeasible('current_sign') for a wrong one-sign drive
    nominal = Problem(suite, rpm=rpm, direction=direction, valve_kind='intake', hump_velocity=cfg.hump_velocity,
                      time_margin=cfg.time_margin)
    return Job(rpm, kind, direction, method, rate, prob, nominal, tuple(sorted(ov.items())),
               _tightened(ov, suite, drive), key(prob, method))


def _tightened(ov: dict, suite: SuiteParams, drive) -> tuple:
    """The overrides stricter than the node's model, in the order diagnosis blames them."""
    tight = []
    if ov.get('bus_voltage', math.inf) < suite.drive.bus_voltage:
        tight.append('bus_voltage')
    if ov.get('current_limit', math.inf) < suite.drive.current_limit:
        tight.append('current_limit')
    if ov.get('landing_velocity_max', math.inf) < suite.limits.landing_velocity_max:
        tight.append('landing_velocity_max')
    if 'topology' in ov and drive.unipolar and not suite.drive.unipolar:
        tight.append('topology')
    if 'gas_force_peak' in ov:
        tight.append('gas_force_peak')
    return tuple(tight)
