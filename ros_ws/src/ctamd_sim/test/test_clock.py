"""ctamd_sim.clock: the decimated /clock's rule and its parameter, validated in the sim's schema."""
from __future__ import annotations

import pytest

from ctamd_runtime.schema import ConfigError
from ctamd_sim.clock import clock_every
from ctamd_sim.parameters import SCHEMA


@pytest.mark.parametrize('dt, rate, every', [
    (5e-5, 1000.0, 20),              # the default: 1 kHz at 20 kHz
    (5e-5, 20000.0, 1),              # the control rate: every step (the old behaviour)
    (5e-5, 1e6, 1),                  # above it: still every step
    (4e-5, 1000.0, 25),              # 25 kHz
    (1 / 30000, 1000.0, 30),         # a control step that is not a short decimal
    (5e-5, 0.5, 40000),
])
def test_steps_between_two_clocks(dt, rate, every):
    assert clock_every(dt, rate) == every


@pytest.mark.parametrize('dt, rate', [(5e-5, 3000.0), (5e-5, 1500.0), (1e-4, 0.3)])
def test_a_rate_that_does_not_divide_the_control_rate_is_refused_with_a_hint(dt, rate):
    with pytest.raises(ConfigError, match='does not divide the control rate'):
        clock_every(dt, rate)


def test_the_sim_schema_checks_it_against_control_dt_or_control_rate_hz():
    assert SCHEMA.resolve({})['clock.rate_hz'] == 1000.0
    assert SCHEMA.resolve({'clock': {'rate_hz': 2000.0}})['clock.rate_hz'] == 2000.0
    with pytest.raises(ConfigError, match='clock.rate_hz 3000'):
        SCHEMA.resolve({'clock.rate_hz': 3000.0})
    with pytest.raises(ConfigError, match='clock.rate_hz 1000'):
        SCHEMA.resolve({'control_dt': 3e-4})                 # 3.33 steps per ms
    SCHEMA.resolve({'control_dt': 2e-4, 'control_rate_hz': 12345.0})    # control_dt wins: 5 steps
    with pytest.raises(ConfigError):
        SCHEMA.resolve({'clock.rate_hz': 0.0})
