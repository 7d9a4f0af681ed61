"""DriverConfig: the DriverCore's validated configuration (defaults and ranges from parameters.SCHEMA)."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from ctamd_runtime.schema import ConfigError

from .controller import ControllerGains
from .parameters import CONFIG_PARAMS, SCHEMA, SECTIONS, check_fields, check_value, default
from .supervisor import SupervisorParams
from .timing import TimingParams


@dataclass(frozen=True)
class DriverConfig:
    """Every field is checked against its parameter's range (ConfigError naming field and rule)."""
    dt: float = 1.0 / default('control_rate_hz')          # control step, s
    timing: TimingParams = field(default_factory=TimingParams)
    gains: ControllerGains = field(default_factory=ControllerGains)
    supervisor: SupervisorParams = field(default_factory=SupervisorParams)
    observer_bandwidth_hz: float = default('observer.bandwidth_hz')
    observer_disturbance: bool = default('observer.disturbance')
    learning: bool = default('learning.enabled')           # cycle-to-cycle ILC of the feedforward
    learning_gain: float = default('learning.gain')
    learning_lead_steps: int = default('learning.lead_steps')
    learning_smooth_steps: int = default('learning.smooth_steps')
    learning_max_current: float = default('learning.max_current')
    precharge: bool = default('precharge')
    precharge_voltage_fraction: float = default('precharge_voltage_fraction')   # of the bus
    latch_confirm_steps: int = default('latch_confirm_steps')
    landing_allowance_s: float = default('landing_allowance_s')   # bounce + latch after a plan's end (dwell check)
    start_enabled: bool = default('start_enabled')
    replan_deadband_rpm: float = default('plans.deadband_rpm')
    replan_deadband_frac: float = default('plans.deadband_frac')
    plan_request_timeout: float = default('plans.request_timeout')   # s (caller's clock); a solve takes ~10-60 s
    plan_retry_min: float = default('plans.retry_min')
    plan_retry_max: float = default('plans.retry_max')
    prefetch_rpm: tuple = default('plans.prefetch_rpm')
    require_digest_match: bool = default('plans.require_digest_match')
    max_speed_rpm: float = default('max_speed_rpm')           # engine-speed commands above are rejected
    gas_force_peak: float = default('exhaust_gas_force_peak')  # N an exhaust opening plan may count on

    def __post_init__(self):
        dt = self.dt
        if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt <= 0:
            raise ConfigError(f'DriverConfig.dt: expected a finite step > 0 s, got {dt!r}')
        check_value('control_rate_hz', 1.0 / dt, f'DriverConfig.dt = {dt!r} s: control rate 1/dt')
        for f, p in CONFIG_PARAMS.items():
            where = f'DriverConfig.{f}' + (f' (parameter {p})' if p != f else '')
            object.__setattr__(self, f, check_value(p, getattr(self, f), where))
        for s, cls in zip(SECTIONS, (TimingParams, ControllerGains, SupervisorParams)):
            v = getattr(self, s)
            if not isinstance(v, cls):
                raise ConfigError(f'DriverConfig.{s}: expected a {cls.__name__}, got {v!r}')
        check_fields(self.gains, 'gains', assign=False)   # ControllerGains checks > 0 only; the schema, ranges
        SCHEMA.check_all(self.to_params())

    def to_params(self) -> dict:
        """The flat parameter values this config stands for (the inverse of from_params)."""
        out = {'control_rate_hz': 1.0 / self.dt}
        for s in SECTIONS:
            sec = getattr(self, s)
            out.update({f'{s}.{f.name}': getattr(sec, f.name) for f in dataclasses.fields(sec)
                        if f'{s}.{f.name}' in SCHEMA})
        out.update({p: getattr(self, f) for f, p in CONFIG_PARAMS.items()})
        return out

    @classmethod
    def from_params(cls, cfg: dict) -> 'DriverConfig':
        """The config of a resolved parameters.SCHEMA (flat {name: value})."""
        sec = {s: {k.split('.', 1)[1]: v for k, v in cfg.items() if k.startswith(s + '.')} for s in SECTIONS}
        return cls(dt=1.0 / cfg['control_rate_hz'], timing=TimingParams(**sec['timing']),
                   gains=ControllerGains(**sec['gains']), supervisor=SupervisorParams(**sec['supervisor']),
                   **{f: cfg[p] for f, p in CONFIG_PARAMS.items()})

    @classmethod
    def from_dict(cls, d: dict | None) -> 'DriverConfig':
        """Nested mapping of field names: top-level scalars plus sections timing / gains / supervisor."""
        d = dict(d or {})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f'DriverConfig: unknown keys {sorted(unknown)}; known: {sorted(names)}')
        kw = {}
        for k, v in d.items():
            if k == 'timing':
                kw[k] = v if isinstance(v, TimingParams) else TimingParams.from_dict(v)
            elif k == 'gains':
                kw[k] = v if isinstance(v, ControllerGains) else ControllerGains(**(v or {}))
            elif k == 'supervisor':
                kw[k] = v if isinstance(v, SupervisorParams) else SupervisorParams(**(v or {}))
            elif k == 'prefetch_rpm':
                kw[k] = tuple(float(x) for x in v)
            else:
                kw[k] = v
        return cls(**kw)
