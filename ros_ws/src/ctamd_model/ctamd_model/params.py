"""Actuator, drive and valve-limit parameters as validated dataclasses.

Table 1 of the paper is the default actuator (J is 8.75 kg·mm² = 8.75e-6 kg·m²;
the table's "kg/mm²" is a typo).  Every value can be overridden from YAML; a
non-physical value raises :class:`ParameterError` naming the key and the rule.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from .shapes import COGGING_DEFAULT, ELECTRICAL_DEFAULT, ParameterError, TorqueShape

TOPOLOGIES = ('h_bridge', 'asymmetric_half_bridge', 'single_switch')
SWITCH_COUNT = {'h_bridge': 4, 'asymmetric_half_bridge': 2, 'single_switch': 1}


def _positive(obj, *names):
    for n in names:
        v = getattr(obj, n)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ParameterError(f'{type(obj).__name__}.{n} must be a finite number > 0, got {v!r}')


def _finite(obj, *names):
    for n in names:
        v = getattr(obj, n)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ParameterError(f'{type(obj).__name__}.{n} must be a finite number, got {v!r}')


def _from_mapping(cls, d, nested=None):
    """Build a dataclass from a mapping, rejecting unknown keys by name."""
    if d is None:
        return cls()
    if not isinstance(d, dict):
        raise ParameterError(f'{cls.__name__}: expected a mapping, got {type(d).__name__}')
    nested = nested or {}
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = set(d) - names
    if unknown:
        raise ParameterError(f'{cls.__name__}: unknown keys {sorted(unknown)}; known: {sorted(names)}')
    kw = {}
    for k, v in d.items():
        kw[k] = nested[k](v) if k in nested else v
    try:
        return cls(**kw)
    except TypeError as e:  # e.g. a list where a number belongs
        raise ParameterError(f'{cls.__name__}: {e}') from e


@dataclass(frozen=True)
class ActuatorParams:
    """The CTAMD actuator (paper Table 1) and its stroke geometry.

    Angles: θm mechanical rad, θe = (poles/2)·θm electrical rad, θe = 0 at
    mid-stroke.  The stroke swings between the cogging humps at θe = ∓90°; the
    seat and the open stop sit ``stop_margin_e_deg`` beyond them, where the
    cogging torque pushes the valve into the contact so both ends latch at zero
    current.  Lift is measured from the seat.
    """

    J: float = 8.75e-6          # rotor inertia, kg·m²
    m: float = 0.040            # valve mass, kg
    r: float = 0.0129           # excenter arm radius, m
    poles: int = 10             # magnetic poles
    Kt: float = 0.0345          # electrical torque constant, N·m/A
    Kc: float = 1.4             # cogging torque constant, N·m
    R: float = 0.0678           # winding resistance, Ω
    L: float = 129e-6           # winding inductance, H
    hump_e_deg: float = 90.0    # |θe| of the unstable cogging points bounding the stroke, deg el
    stop_margin_e_deg: float = 2.0  # seat/stop beyond the humps, deg el
    cogging_shape: TorqueShape = COGGING_DEFAULT
    electrical_shape: TorqueShape = ELECTRICAL_DEFAULT

    def __post_init__(self):
        _positive(self, 'J', 'm', 'r', 'Kt', 'Kc', 'R', 'L', 'hump_e_deg')
        _finite(self, 'stop_margin_e_deg')
        if isinstance(self.poles, bool) or int(self.poles) != self.poles or self.poles < 2 or self.poles % 2:
            raise ParameterError(f'ActuatorParams.poles must be an even integer >= 2, got {self.poles!r}')
        if not 0 <= self.stop_margin_e_deg < 30:
            raise ParameterError(f'ActuatorParams.stop_margin_e_deg must be in [0, 30), got {self.stop_margin_e_deg}')
        if self.hump_e_deg + self.stop_margin_e_deg >= 180:
            raise ParameterError('ActuatorParams: hump_e_deg + stop_margin_e_deg must stay below 180° el')
        for name in ('cogging_shape', 'electrical_shape'):
            shape = getattr(self, name)
            if not isinstance(shape, TorqueShape):
                raise ParameterError(f'ActuatorParams.{name} must be a TorqueShape')
            if shape.kind == 'table':
                lo, hi = shape.angle_e_deg[0], shape.angle_e_deg[-1]
                if lo > -self.stop_deg or hi < self.stop_deg:
                    raise ParameterError(
                        f'ActuatorParams.{name}: table spans [{lo}, {hi}]° el but must cover the stroke '
                        f'±{self.stop_deg}° el')

    # -- derived quantities ------------------------------------------------
    @property
    def pole_pairs(self) -> int:
        return int(self.poles) // 2

    @property
    def J_eq(self) -> float:
        """Equivalent inertia at the rotor, eq. (1): J + m·r², kg·m²."""
        return self.J + self.m * self.r ** 2

    @property
    def stop_deg(self) -> float:
        return self.hump_e_deg + self.stop_margin_e_deg

    @property
    def theta_e_seat(self) -> float:
        return -math.radians(self.stop_deg)

    @property
    def theta_e_stop(self) -> float:
        return math.radians(self.stop_deg)

    @property
    def theta_m_seat(self) -> float:
        return self.theta_e_seat / self.pole_pairs

    @property
    def theta_m_stop(self) -> float:
        return self.theta_e_stop / self.pole_pairs

    @property
    def full_lift(self) -> float:
        """Lift at the open stop, m."""
        return self.r * (self.theta_m_stop - self.theta_m_seat)

    # -- (de)serialisation --------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict | None) -> 'ActuatorParams':
        return _from_mapping(cls, d, {
            'cogging_shape': lambda v: TorqueShape.from_dict(v, COGGING_DEFAULT),
            'electrical_shape': lambda v: TorqueShape.from_dict(v, ELECTRICAL_DEFAULT),
        })

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d['cogging_shape'] = self.cogging_shape.to_dict()
        d['electrical_shape'] = self.electrical_shape.to_dict()
        return d

    def scaled(self, **factors) -> 'ActuatorParams':
        """A copy with named scalar parameters multiplied, e.g. scaled(Kc=0.9)."""
        return dataclasses.replace(self, **{k: getattr(self, k) * v for k, v in factors.items()})


@dataclass(frozen=True)
class DriveParams:
    """The power stage: bus voltage, current limit and switch topology.

    - ``h_bridge``: 4 switches, ±Vbus, bipolar current;
    - ``asymmetric_half_bridge``: 2 switches, ±Vbus while current flows, one
      current sign (regenerative demagnetisation through the diodes);
    - ``single_switch``: 1 low-side switch, +Vbus or a clamp of −clamp_voltage
      while current decays, one current sign.
    ``current_sign`` is the sign the one-sign topologies can carry; −1 suits
    this actuator (see ctamd_planner docs).
    """

    bus_voltage: float = 24.0       # V
    current_limit: float = 100.0    # A, peak
    topology: str = 'h_bridge'
    current_sign: int = -1          # allowed sign for one-sign topologies
    clamp_voltage: float = 24.0     # V, single switch turn-off clamp

    def __post_init__(self):
        _positive(self, 'bus_voltage', 'current_limit', 'clamp_voltage')
        if self.topology not in TOPOLOGIES:
            raise ParameterError(f'DriveParams.topology must be one of {TOPOLOGIES}, got {self.topology!r}')
        if self.current_sign not in (1, -1):
            raise ParameterError(f'DriveParams.current_sign must be +1 or -1, got {self.current_sign!r}')

    @property
    def unipolar(self) -> bool:
        return self.topology != 'h_bridge'

    @property
    def switches(self) -> int:
        return SWITCH_COUNT[self.topology]

    @classmethod
    def from_dict(cls, d: dict | None) -> 'DriveParams':
        return _from_mapping(cls, d)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class TransitionLimits:
    """What one transition may take at one engine speed (ValveLimits.at)."""
    t_5_95: float                        # s
    duration: float = math.inf           # s, seat to stop
    landing_velocity: float = math.inf   # m/s


@dataclass(frozen=True)
class ValveLimits:
    """Valve requirements; times scale with 1/rpm (same crank-angle duration).

    At the reference speed (6000 rpm) the 5–95 % lift time must not exceed
    3.5 ms; the whole transition (seat to stop) must fit the event's window of
    ``max_total_crank_deg`` crank degrees; the seating/landing velocity must
    not exceed ``landing_velocity_max``.

    Why 240° for the whole transition: the two 5 % tails are slow by physics,
    not by choice — the coil current can only rise at V/L ≈ 190 A/ms once the
    seat lets go, and the valve crosses the far cogging hump at ~0.12 m/s so
    it latches.  Together they take ~2.4 ms at 6000 rpm, so a 180° (5 ms)
    window would bind before the 5–95 % limit does and cost ~4× the loss.
    240° (6.67 ms) lets the 5–95 % limit bind, as a cam's 240–260° event would.
    """

    ref_rpm: float = 6000.0
    t_5_95_at_ref: float = 3.5e-3        # s
    max_total_crank_deg: float = 240.0   # crank deg for seat→stop (6.67 ms at 6000 rpm)
    landing_velocity_max: float = 0.3    # m/s
    min_lift: float = 8.0e-3             # m, the lift the valve must reach

    def __post_init__(self):
        _positive(self, 'ref_rpm', 't_5_95_at_ref', 'max_total_crank_deg', 'landing_velocity_max', 'min_lift')
        if self.total_time(self.ref_rpm) <= self.t_5_95_at_ref:
            raise ParameterError('ValveLimits: the total-time window must exceed the 5–95 % time')

    @staticmethod
    def _check_rpm(rpm):
        if isinstance(rpm, bool) or not isinstance(rpm, (int, float)) or not math.isfinite(rpm) or rpm <= 0:
            raise ParameterError(f'engine speed must be a finite number > 0 rpm, got {rpm!r}')

    def t_5_95(self, rpm: float) -> float:
        """Allowed 5–95 % lift time at this engine speed, s."""
        self._check_rpm(rpm)
        return self.t_5_95_at_ref * self.ref_rpm / rpm

    def total_time(self, rpm: float) -> float:
        """Allowed seat-to-stop time at this engine speed, s."""
        self._check_rpm(rpm)
        return self.max_total_crank_deg / (6.0 * rpm)  # crank deg/s = 6·rpm

    def at(self, rpm: float) -> TransitionLimits:
        """The limits of one transition at this engine speed."""
        return TransitionLimits(self.t_5_95(rpm), self.total_time(rpm), self.landing_velocity_max)

    @classmethod
    def from_dict(cls, d: dict | None) -> 'ValveLimits':
        return _from_mapping(cls, d)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SuiteParams:
    """Everything a model-based computation depends on, as one YAML document."""

    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    drive: DriveParams = field(default_factory=DriveParams)
    limits: ValveLimits = field(default_factory=ValveLimits)

    @classmethod
    def from_dict(cls, d: dict | None) -> 'SuiteParams':
        return _from_mapping(cls, d, {
            'actuator': ActuatorParams.from_dict,
            'drive': DriveParams.from_dict,
            'limits': ValveLimits.from_dict,
        })

    @classmethod
    def from_yaml(cls, path: str | Path) -> 'SuiteParams':
        """Load a YAML file with optional top-level keys actuator/drive/limits.

        A ROS 2 parameter file works too: the model is then the ``model``
        mapping of the ``/**`` (all nodes) section, so one engine YAML can
        carry the node parameters and the model they share.
        """
        path = Path(path)
        try:
            doc = yaml.safe_load(path.read_text())
        except OSError as e:
            raise ParameterError(f'cannot read parameter file {path}: {e}') from e
        except yaml.YAMLError as e:
            raise ParameterError(f'parameter file {path} is not valid YAML: {e}') from e
        if isinstance(doc, dict) and '/**' in doc:
            doc = (doc['/**'] or {}).get('ros__parameters', {}).get('model')
        try:
            return cls.from_dict(doc)
        except ParameterError as e:
            raise ParameterError(f'{path}: {e}') from e

    def to_dict(self) -> dict:
        return {'actuator': self.actuator.to_dict(), 'drive': self.drive.to_dict(),
                'limits': self.limits.to_dict()}

    def digest(self) -> str:
        """A stable hash of every parameter, to key caches on."""
        blob = json.dumps(self.to_dict(), sort_keys=True, default=float)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]
