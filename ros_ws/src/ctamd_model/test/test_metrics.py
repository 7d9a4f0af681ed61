"""Duty, supply energy per topology, 5–95 % time (batch and streaming), limits check."""
import math

import numpy as np
import pytest

import ctamd_model as cm
from ctamd_model import ActuatorParams, DriveParams, TransitionLimits, TransitionMetrics
from ctamd_model.jit import njit

P = ActuatorParams()
SS = DriveParams(topology='single_switch', bus_voltage=24.0, clamp_voltage=36.0, current_sign=-1)


def test_single_switch_duty_formula():
    # carried sense s = −1: V = −24 is "switch on" (d = 1), V = +36 the clamp (d = 0)
    assert cm.single_switch_duty(SS, -24.0) == 1.0
    assert cm.single_switch_duty(SS, 36.0) == 0.0
    assert cm.single_switch_duty(SS, 0.0) == pytest.approx(36.0 / 60.0)
    assert cm.single_switch_duty(SS, -100.0) == 1.0 and cm.single_switch_duty(SS, 100.0) == 0.0
    v = np.linspace(-40, 40, 81)
    np.testing.assert_array_equal(cm.single_switch_duty(SS, v), np.clip((-v + 36.0) / 60.0, 0.0, 1.0))
    assert cm.drive_levels(SS) == (-36.0, 24.0) and cm.drive_levels(DriveParams()) == (-24.0, 24.0)
    duty_c = njit(cm.duty)
    assert duty_c(5.0, -36.0, 24.0) == cm.duty(5.0, -36.0, 24.0)


def test_bus_power_per_topology():
    h = DriveParams()
    assert cm.bus_power(h, -12.0, -3.0) == 36.0 and cm.bus_power(h, 12.0, -3.0) == -36.0   # regenerates
    # single switch: d·Vbus·|I|, never negative; the clamp takes the rest
    assert cm.bus_power(SS, 0.0, -3.0) == pytest.approx(0.6 * 24.0 * 3.0)
    assert cm.bus_power(SS, 36.0, -3.0) == 0.0
    assert cm.bus_power(SS, 0.0, 0.01) == pytest.approx(0.6 * 24.0 * 0.01)    # noise of the wrong sign: |I|


def test_supply_energy_nodes_and_held_agree_on_a_constant():
    t = np.linspace(0, 1e-3, 21)
    I, V = np.full(21, -4.0), np.full(21, -6.0)
    for drive, p_w in ((DriveParams(), 24.0), (SS, (42.0 / 60.0) * 24.0 * 4.0)):   # d = (6 + 36)/60
        assert cm.supply_energy(drive, t, V, I) == pytest.approx(p_w * 1e-3)
        assert cm.supply_energy(drive, t, V, I, held=True) == pytest.approx(p_w * 1e-3)
    # held: V[k] acts over the step into sample k, with the current's trapezoid
    t, V, I = np.array([0.0, 1.0, 2.0]), np.array([99.0, 2.0, 4.0]), np.array([0.0, 1.0, 1.0])
    assert cm.supply_energy(DriveParams(), t, V, I, held=True) == pytest.approx(2.0 * 0.5 + 4.0 * 1.0)
    assert cm.supply_increment(DriveParams(), 1.0, 2.0, 0.0, 1.0) == 1.0


def test_ohmic_increment_is_the_trapezoid():
    t = np.linspace(0, 1e-3, 101)
    I = 10 * np.sin(3000 * t)
    steps = cm.ohmic_increment(P.R, np.diff(t), I[:-1], I[1:])
    assert np.sum(steps) == pytest.approx(float(cm.ohmic_loss(P, t, I)), rel=1e-12)


def _ramp(n=2001, noise=0.0, opening=True):
    t = np.linspace(0, 4e-3, n)
    s = np.clip(t / 4e-3, 0, 1)
    x = P.full_lift * (3 * s ** 2 - 2 * s ** 3)
    x = x + noise * np.random.default_rng(4).standard_normal(n)
    return t, (x if opening else x[::-1])


@pytest.mark.parametrize('opening', [True, False])
def test_t_5_95_of_a_cubic(opening):
    t, x = _ramp(opening=opening)
    # 5 % and 95 % of 3s²−2s³ at s = 0.13535 and 0.86465
    assert cm.t_5_95(t, x, P.full_lift, opening) == pytest.approx(0.72929 * 4e-3, rel=1e-4)
    assert math.isnan(float(cm.t_5_95(t, x, P.full_lift, not opening)))   # wrong way: never crossed
    two = cm.t_5_95(t, np.stack([x, x], 1), P.full_lift, opening)
    assert two.shape == (2,) and two[0] == two[1]


def test_t_5_95_counts_the_second_level_only_after_the_first():
    t = np.arange(6.0)
    fl = 1.0
    x = np.array([0.0, 0.97, 0.0, 0.5, 0.97, 1.0])    # one step crosses both levels: both count there
    assert cm.t_5_95(t, x, fl) == pytest.approx((0.95 / 0.97) - (0.05 / 0.97))
    y = np.array([0.5, 0.97, 0.99, 0.2, 0.0, 0.0])    # starts above 5 %: the rising 5 % is never crossed
    assert math.isnan(float(cm.t_5_95(t, y, fl)))


def test_streaming_recorder_equals_the_batch_functions():
    """The recorder fed one noisy sample at a time gives the batch 5–95 % time bit for bit, and
    the batch energies (held convention) to rounding."""
    t, x = _ramp(noise=2e-6)
    rng = np.random.default_rng(5)
    I = -20 * np.sin(np.pi * t / 4e-3) + 0.1 * rng.standard_normal(t.size)
    V = -10 * np.cos(np.pi * t / 4e-3)
    for drive in (DriveParams(), SS):
        rec = cm.TransitionRecorder(2, P.R, P.full_lift, drive)
        rec.start(1, t[0], x[0], I[0], True)
        for k in range(1, t.size):
            rec.update(t[k], np.array([0.0, x[k]]), np.array([0.0, I[k]]), np.array([0.0, V[k]]))
        m = rec.finish(1, t[-1], 0.1)
        assert isinstance(m, TransitionMetrics)
        assert m.t_5_95 == float(cm.t_5_95(t, x, P.full_lift))
        assert m.supply_energy == pytest.approx(float(cm.supply_energy(drive, t, V, I, held=True)), rel=1e-12)
        assert m.ohmic_loss == pytest.approx(float(cm.ohmic_loss(P, t, I)), rel=1e-12)
        assert m.duration == t[-1] and m.landing_velocity == 0.1
        assert not rec.active.any()


def test_transition_metrics_and_limits_check():
    t, x = _ramp()
    th = cm.theta_m_from_lift(P, x)
    om = np.gradient(th, t)
    I = np.full(t.size, -5.0)
    V = np.full(t.size, -3.0)
    m = cm.transition_metrics(P, DriveParams(), t, th, om, I, V, precharged=True)
    assert m.t_5_95 == pytest.approx(0.72929 * 4e-3, rel=1e-4)
    assert m.supply_energy == pytest.approx(15.0 * 4e-3 + 0.5 * P.L * 25.0)
    assert m.ohmic_loss == pytest.approx(P.R * 25.0 * 4e-3) and m.current_sign == -1
    assert m.landing_velocity == pytest.approx(P.r * abs(om[-1])) and m.peak_current == 5.0
    with pytest.raises(AttributeError):
        m.t_5_95 = 0.0                                # frozen
    lim = cm.ValveLimits().at(6000.0)
    assert lim == TransitionLimits(3.5e-3, 240 / 36000, 0.3)
    assert cm.check_limits(m, lim, slack=0.0) == {}
    tight = TransitionLimits(t_5_95=0.99 * float(m.t_5_95))
    assert set(cm.check_limits(m, tight, slack=0.0)) == {'t_5_95'}
    assert cm.check_limits(m, tight, slack=0.02) == {}
    bad = TransitionMetrics(t_5_95=math.nan, duration=1e-3, landing_velocity=0.5, ohmic_loss=0.1, supply_energy=0.1)
    v = cm.check_limits(bad, lim, slack=0.0)
    assert set(v) == {'t_5_95', 'landing_velocity'} and math.isnan(v['t_5_95'])
    assert v['landing_velocity'] == pytest.approx(0.5 / 0.3 - 1)
