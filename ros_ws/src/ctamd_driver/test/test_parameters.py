"""The driver's parameter table: defaults = the configs' defaults, and every bad value is a clear error.

Each parameter gets values of the wrong type and just outside its range, both
through the schema (what the node resolves) and through the config dataclass
field it feeds (what in-process users construct).
"""
import math
import re

import pytest

from ctamd_runtime.schema import SHARED, ConfigError
from ctamd_driver.config import DriverConfig
from ctamd_driver.controller import ControllerGains
from ctamd_driver.parameters import CONFIG_PARAMS, SCHEMA, suite_of
from ctamd_driver.supervisor import SupervisorParams
from ctamd_driver.timing import TimingParams

DRIVER_KEYS = [p for p in SCHEMA if p.name not in SHARED]
FIELD_OF = {p: f for f, p in CONFIG_PARAMS.items()}


def _bad_values(p):
    """Values parameter ``p`` must reject: the wrong type, NaN, just outside the range, not a choice."""
    t = p.scalar_type
    out = []
    if p.is_list:
        out.append('abc')
        if p.lo is not None:
            out.append([t(p.lo) - 1])
        return out
    if t is bool:
        return ['yes', 1]
    if t is str:
        return ['bogus'] if p.choices else [3]
    out += ['x', True]
    out.append(2.5 if t is int else math.nan)
    if p.lo is not None:
        out.append(t(p.lo - 1) if t is int else p.lo - (abs(p.lo) * 0.5 or 1.0))
    if p.hi is not None:
        out.append(t(p.hi + 1) if t is int else p.hi + (abs(p.hi) * 0.5 or 1.0))
    return out


def _construct(name, value):
    """Build the config object parameter ``name`` feeds, with ``value`` in its field."""
    section, _, leaf = name.partition('.')
    if name in FIELD_OF:
        return DriverConfig(**{FIELD_OF[name]: value})
    if section == 'timing':
        return TimingParams(**{leaf: value})
    if section == 'supervisor':
        return SupervisorParams(**{leaf: value})
    if section == 'gains':
        return DriverConfig(gains=ControllerGains(**{leaf: value}))
    return None       # a node-only parameter (no config field)


CASES = [(p.name, v) for p in DRIVER_KEYS for v in _bad_values(p)]


def test_defaults_are_the_configs_defaults():
    cfg = SCHEMA.resolve()
    assert DriverConfig.from_params(cfg) == DriverConfig()
    assert DriverConfig().to_params() == {k: (tuple(v) if isinstance(v, list) else v)
                                          for k, v in cfg.items() if k in DriverConfig().to_params()}
    # every field of every config has its row
    for sec, obj in (('timing', TimingParams()), ('gains', ControllerGains()), ('supervisor', SupervisorParams())):
        for f in obj.__dataclass_fields__:
            assert f == 'overrides' or f'{sec}.{f}' in SCHEMA, f'{sec}.{f} has no parameter'
    assert set(DriverConfig.__dataclass_fields__) == set(CONFIG_PARAMS) | {'dt', 'timing', 'gains', 'supervisor'}


def test_every_parameter_has_a_bad_value_to_try():
    assert {n for n, _ in CASES} == {p.name for p in DRIVER_KEYS}


@pytest.mark.parametrize('name, value', CASES, ids=[f'{n}={v!r}' for n, v in CASES])
def test_bad_value_is_a_clear_error(name, value):
    with pytest.raises(ConfigError, match=re.escape(name)):
        SCHEMA.resolve({name: value})
    if name in FIELD_OF or name.startswith(('timing.', 'supervisor.', 'gains.')):
        leaf = FIELD_OF.get(name, name.partition('.')[2])
        with pytest.raises(ValueError, match=re.escape(leaf)):
            _construct(name, value)


def test_the_issue_examples_fail_at_construction_not_at_the_next_plan():
    with pytest.raises(ConfigError, match=r'DriverConfig\.precharge_voltage_fraction: 0(\.0)? is below the minimum 0\.05'):
        DriverConfig(precharge_voltage_fraction=0)
    with pytest.raises(ConfigError, match=r'DriverConfig\.latch_confirm_steps: -5 is below the minimum 1'):
        DriverConfig(latch_confirm_steps=-5)


@pytest.mark.parametrize('dt', [0, -5e-5, math.nan, math.inf, True, '50e-6', 10.0])
def test_bad_control_step(dt):
    with pytest.raises(ConfigError, match='DriverConfig.dt'):
        DriverConfig(dt=dt)


@pytest.mark.parametrize('user, match', [
    ({'plans.retry_min': 5.0, 'plans.retry_max': 1.0}, 'plans.retry_max'),
    ({'observer.bandwidth_hz': 12000.0}, r'observer\.bandwidth_hz .* below half the control rate'),
    ({'control_rate_hz': 1500.0}, r'gains\.current_bandwidth_hz'),      # a 1 kHz PI at a 1.5 kHz rate
])
def test_cross_field_rules(user, match):
    with pytest.raises(ConfigError, match=match):
        SCHEMA.resolve(user)
    kw = {'plans.retry_min': 'plan_retry_min', 'plans.retry_max': 'plan_retry_max',
          'observer.bandwidth_hz': 'observer_bandwidth_hz'}
    args = {kw[k]: v for k, v in user.items() if k in kw}
    if 'control_rate_hz' in user:
        args['dt'] = 1.0 / user['control_rate_hz']
    with pytest.raises(ConfigError, match=match):
        DriverConfig(**args)


def test_values_are_typed():
    c = DriverConfig(max_speed_rpm=9000, prefetch_rpm=[3000, 6000], latch_confirm_steps=3.0)
    assert type(c.max_speed_rpm) is float and c.prefetch_rpm == (3000.0, 6000.0) and type(c.latch_confirm_steps) is int
    assert SupervisorParams(sensor_nan_steps=5.0).sensor_nan_steps == 5
    with pytest.raises(ConfigError, match='DriverConfig.timing'):
        DriverConfig(timing={'max_late_deg': 2.0})
    with pytest.raises(ConfigError, match='unknown keys'):
        DriverConfig.from_dict({'precharge_fraction': 0.5})


def test_model_overrides_reach_the_suite():
    suite = suite_of(SCHEMA.resolve({'model': {'drive': {'bus_voltage': 36.0}}}))
    assert suite.drive.bus_voltage == 36.0
    assert suite_of(SCHEMA.resolve()).digest() != suite.digest()
