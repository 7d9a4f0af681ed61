"""Shared helpers for the ctamd_driver core tests (plain pytest, no rclpy)."""
import numpy as np
import pytest

from ctamd_model import ActuatorParams, DriveParams, ValveLimits
from ctamd_driver.plans import Plan


def quintic_plan(kind='intake', direction='open', rpm=6000.0, T=4.5e-3, dt=50e-6, p=None, **kw):
    """A smooth rest-to-rest plan (not energy-optimal; for validation/scheduling tests)."""
    p = p or ActuatorParams()
    t = np.arange(0.0, T + dt / 2, dt)
    u = t / T
    s = 10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5
    ds = (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / T
    dds = (60 * u - 180 * u ** 2 + 120 * u ** 3) / T ** 2
    a, b = (p.theta_m_seat, p.theta_m_stop) if direction == 'open' else (p.theta_m_stop, p.theta_m_seat)
    th = a + (b - a) * s
    om = (b - a) * ds
    al = (b - a) * dds
    lift = p.r * (th - p.theta_m_seat)
    cur = -10.0 * np.sin(np.pi * u)
    volt = -5.0 * np.sin(np.pi * u)
    return Plan.from_arrays(kind, direction, rpm, t, th, om, al, lift, cur, volt, **kw)


@pytest.fixture
def actuator():
    return ActuatorParams()


@pytest.fixture
def drive():
    return DriveParams()


@pytest.fixture
def limits():
    return ValveLimits()
