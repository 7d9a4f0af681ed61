"""Physics of the CTAMD model: energy, small-swing period, round trips, lift range."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import ctamd_model as cm
from ctamd_model import ActuatorParams, TorqueShape


def _simulate(p, y0, t_end, voltage=lambda t, y: 0.0, rtol=1e-10, atol=1e-12, t_eval=None):
    def f(t, y):
        return cm.state_derivative(p, y[0], y[1], y[2], voltage(t, y))
    return solve_ivp(f, (0, t_end), y0, method='DOP853', rtol=rtol, atol=atol, t_eval=t_eval)


def _measured_table_shape():
    """−sin 2θe sampled every 15° el, as a bench measurement would give it."""
    ang = np.arange(-180.0, 180.0, 15.0)
    return TorqueShape('table', angle_e_deg=tuple(ang), value=tuple(-np.sin(2 * np.deg2rad(ang))))


@pytest.mark.parametrize('shape', ['sinusoidal', 'table'])
def test_unforced_swing_conserves_mechanical_energy(shape):
    p = ActuatorParams() if shape == 'sinusoidal' else ActuatorParams(cogging_shape=_measured_table_shape())
    # Released just past the closed hump at zero current: a hump-to-hump swing.
    th0 = math.radians(-85.0) / p.pole_pairs

    # With zero voltage the back-EMF drives a current: carry the energy it
    # dissipates (∫R·I² dt) as a fourth state so the balance is exact.
    def f(t, y):
        d = cm.state_derivative(p, y[0], y[1], y[2], 0.0)
        return [*d, p.R * y[2] ** 2]
    sol = solve_ivp(f, (0, 8e-3), [th0, 0.0, 0.0, 0.0], method='DOP853', rtol=1e-11, atol=1e-13)
    th, om, cur, e_ohm = sol.y
    total = cm.mechanical_energy(p, th, om) + 0.5 * p.L * cur ** 2 + e_ohm
    depth = p.Kc / p.pole_pairs  # cogging well depth, J
    assert np.max(np.abs(total - total[0])) < 1e-8 * depth
    assert np.ptp(e_ohm) > 1e-3 * depth  # the back-EMF current really did dissipate


def test_open_circuit_swing_conserves_energy_to_integrator_tolerance():
    """With the coil open (no current can flow) kinetic + cogging energy is constant."""
    p = ActuatorParams()
    th0 = math.radians(-80.0) / p.pole_pairs

    def f(t, y):
        th, om = y
        _, a, _ = cm.state_derivative(p, th, om, 0.0, 0.0)
        return [om, a]
    sol = solve_ivp(f, (0, 20e-3), [th0, 0.0], method='DOP853', rtol=1e-11, atol=1e-13, dense_output=True)
    e = cm.mechanical_energy(p, sol.y[0], sol.y[1])
    depth = p.Kc / p.pole_pairs  # cogging well depth, J
    assert np.max(np.abs(e - e[0])) < 1e-8 * depth
    # It really swings across the stroke and back.
    assert sol.y[0].max() > math.radians(75) / p.pole_pairs


def test_small_swing_period_matches_sqrt_J_over_k():
    p = ActuatorParams()
    k = cm.cogging_stiffness(p, 0.0)
    assert k == pytest.approx(2 * p.Kc * p.pole_pairs)
    expected = 2 * math.pi * math.sqrt(p.J_eq / k)
    amp = math.radians(1.0) / p.pole_pairs

    def f(t, y):
        _, a, _ = cm.state_derivative(p, y[0], y[1], 0.0, 0.0)
        return [y[1], a]
    ev = lambda t, y: y[1]  # noqa: E731  velocity zero crossings
    ev.direction = 1
    sol = solve_ivp(f, (0, 5 * expected), [amp, 0.0], rtol=1e-11, atol=1e-14, events=ev)
    crossings = sol.t_events[0]
    period = np.mean(np.diff(crossings))
    assert period == pytest.approx(expected, rel=1e-4)
    assert expected / 2 == pytest.approx(3.3e-3, rel=0.01)  # docs/design.md §1.1: ≈3.3 ms half period


def test_lift_range_is_zero_to_about_8_1_mm():
    p = ActuatorParams()
    assert cm.lift(p, p.theta_m_seat) == pytest.approx(0.0, abs=1e-15)
    assert cm.lift(p, p.theta_m_stop) == pytest.approx(p.full_lift)
    hump_to_hump = cm.lift(p, math.radians(90) / 5) - cm.lift(p, -math.radians(90) / 5)
    assert hump_to_hump == pytest.approx(8.1e-3, abs=0.01e-3)
    assert 8.0e-3 < p.full_lift < 8.4e-3
    assert cm.theta_m_from_lift(p, cm.lift(p, 0.123)) == pytest.approx(0.123)
    assert cm.theta_m_from_e(p, cm.theta_e(p, 0.2)) == pytest.approx(0.2)


def test_cogging_latches_both_contacts_and_centres_mid_stroke():
    p = ActuatorParams()
    assert cm.cogging_torque(p, p.theta_m_seat) < 0   # pushes into the seat
    assert cm.cogging_torque(p, p.theta_m_stop) > 0   # pushes into the stop
    assert cm.cogging_torque(p, 0.0) == pytest.approx(0.0, abs=1e-12)
    assert cm.cogging_stiffness(p, 0.0) > 0


def _cubic_plan(p, duration, n=4001):
    """Rest-to-rest cubic seat→stop: odd-symmetric in time about mid-stroke."""
    t = np.linspace(0, duration, n)
    s = t / duration
    d = p.theta_m_stop - p.theta_m_seat
    th = p.theta_m_seat + d * (3 * s ** 2 - 2 * s ** 3)
    om = d * (6 * s - 6 * s ** 2) / duration
    al = d * (6 - 12 * s) / duration ** 2
    return t, th, om, al


def test_inverse_then_forward_reproduces_the_trajectory():
    p = ActuatorParams()
    t, th, om, al = _cubic_plan(p, 5e-3)
    inv = cm.inverse_dynamics(p, t, th, om, al)
    assert inv.singular.any()              # the plan crosses mid-stroke…
    assert inv.singular_residual < 1e-9    # …where the cubic's symmetry keeps the current finite
    assert np.all(np.isfinite(inv.current))
    volt = lambda tt, y: np.interp(tt, t, inv.voltage)  # noqa: E731
    # Start on the planned state exactly (current included) and run open loop.
    sol = _simulate(p, [th[0], om[0], inv.current[0]], t[-1], voltage=volt, rtol=1e-9, atol=1e-11,
                    t_eval=t[::40])
    err = np.max(np.abs(cm.lift(p, sol.y[0]) - cm.lift(p, th[::40])))
    assert err < 0.02 * p.full_lift, err
    assert np.max(np.abs(sol.y[2] - inv.current[::40])) < 0.02 * np.max(np.abs(inv.current))


def test_singular_residual_flags_a_trajectory_no_finite_current_can_follow():
    p = ActuatorParams()
    t, th, om, al = _cubic_plan(p, 5e-3)
    # Shift the acceleration: now J·θ̈ ≠ T_c at mid-stroke.
    inv = cm.inverse_dynamics(p, t, th, om, al + 2000.0)
    assert inv.singular_residual > 1e-3
    assert np.all(np.isfinite(inv.current))  # bridged, but flagged


def test_inverse_is_vectorised_over_valves():
    p = ActuatorParams()
    t, th, om, al = _cubic_plan(p, 5e-3, n=501)
    th2 = np.stack([th, th], axis=1)
    inv2 = cm.inverse_dynamics(p, t, th2, np.stack([om, om], 1), np.stack([al, al], 1))
    inv1 = cm.inverse_dynamics(p, t, th, om, al)
    assert inv2.current.shape == (501, 2)
    np.testing.assert_allclose(inv2.current[:, 1], inv1.current)
    m = cm.transition_metrics(p, cm.DriveParams(), t, th2, np.stack([om, om], 1), inv2.current, inv2.voltage)
    assert m.ohmic_loss.shape == (2,) and m.t_5_95.shape == (2,)
    assert m.current_sign[0] == cm.BIPOLAR   # the cubic needs both current signs
    assert m.landing_velocity[0] == pytest.approx(0.0, abs=1e-9)


def test_metrics_on_a_known_profile():
    p = ActuatorParams()
    t = np.linspace(0, 1.0, 100001)
    current = np.full_like(t, -2.0)
    assert cm.ohmic_loss(p, t, current) == pytest.approx(p.R * 4.0)
    assert cm.current_sign(current) == -1
    assert cm.current_sign(np.zeros(3)) == 0
    x = p.full_lift * t  # linear ramp 0 → full lift in 1 s
    assert cm.t_5_95(t, x, p.full_lift) == pytest.approx(0.9, abs=1e-6)
    assert cm.t_5_95(t, x[::-1], p.full_lift, opening=False) == pytest.approx(0.9, abs=1e-6)


def test_external_torque_recovers_the_disturbance_of_the_equation_of_motion():
    from ctamd_model import external_torque, state_derivative
    p = ActuatorParams()
    th = np.linspace(p.theta_m_seat, p.theta_m_stop, 7)
    cur = np.linspace(-20.0, 30.0, 7)
    td = np.linspace(0.3, -0.2, 7)
    _, alpha, _ = state_derivative(p, th, np.zeros(7), cur, np.zeros(7), td)
    assert np.allclose(external_torque(p, th, alpha, cur), td, rtol=0, atol=1e-12)
