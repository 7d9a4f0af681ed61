"""The one right-hand side and RK4 sub-step: numpy face, compiled face, physics."""
import math

import numpy as np
import pytest

import ctamd_model as cm
from ctamd_model import ActuatorParams, TorqueShape
from ctamd_model import equations as eq
from ctamd_model.jit import available, njit

P0 = ActuatorParams()


def _table_params():
    ang = np.arange(-180.0, 180.0, 15.0)
    return ActuatorParams(cogging_shape=TorqueShape('table', angle_e_deg=tuple(ang),
                                                    value=tuple(-np.sin(2 * np.deg2rad(ang)))))


def _states(n=400, seed=2):
    rng = np.random.default_rng(seed)
    th = rng.uniform(P0.theta_m_seat, P0.theta_m_stop, n)
    om, I, V = rng.normal(0, 100, n), rng.normal(0, 20, n), rng.uniform(-24, 24, n)
    I[::7] = 0.0                                  # exactly zero: where a one-sign drive blocks
    sg = rng.choice([-1.0, 0.0, 1.0], n)
    cd = np.where(rng.random(n) < 0.1, 0.0, 1.0)
    g0 = np.where(rng.random(n) < 0.5, -np.inf, rng.uniform(-1e-3, 1e-3, n))
    g0[::11] = np.inf
    return th, om, I, V, sg, cd, g0


def test_fast_torque_maps_match_the_shapes():
    th = np.linspace(P0.theta_m_seat, P0.theta_m_stop, 1001)
    m = cm.torque_maps(P0)
    assert m.fast and m.shapes is None
    k, tc = m(th)
    np.testing.assert_allclose(k, cm.torque_factor(P0, th), rtol=0, atol=1e-15)
    np.testing.assert_allclose(tc, cm.cogging_torque(P0, th), rtol=0, atol=1e-14)
    np.testing.assert_array_equal(m.kf(th), k)
    t = cm.torque_maps(_table_params())
    assert not t.fast and t.shapes is not None
    np.testing.assert_array_equal(t(th)[1], cm.cogging_torque(t.p, th))


def test_state_derivative_is_the_written_out_model():
    th, om, I, V, *_ = _states()
    for p in (P0, _table_params()):
        _, a, di = cm.state_derivative(p, th, om, I, V, 0.01)
        k = cm.torque_factor(p, th)
        np.testing.assert_allclose(a, (cm.cogging_torque(p, th) + k * I + 0.01) / p.J_eq, rtol=1e-12, atol=1e-6)
        np.testing.assert_allclose(di, (V - p.R * I - k * om) / p.L, rtol=1e-12, atol=1e-6)


def test_pack_applies_mismatch_friction_and_gas():
    P = eq.pack(P0, {'Kc': 0.9, 'J': 1.1}, viscous=1e-4, gas_force_peak=100.0, gas_decay=5e-4)
    assert P[eq.P_KC2] == pytest.approx(2 * 0.9 * P0.Kc * -1)
    assert 1 / P[eq.P_INV_J] == pytest.approx(1.1 * P0.J_eq)
    assert P[eq.P_VISC] == 1e-4 and P[eq.P_GAS] == pytest.approx(100.0 * P0.r)
    assert P[eq.P_INV_TAU] == pytest.approx(2000.0)


@pytest.mark.parametrize('friction', [False, True])
def test_one_definition_for_arrays_python_scalars_and_compiled_code(friction):
    """The numpy face over arrays, the plain-Python face on floats and (with numba) the compiled
    face agree per valve — with blocking, open coils, gas and friction in play."""
    P = eq.pack(P0, viscous=2e-4 if friction else 0.0, coulomb=0.02 if friction else 0.0, gas_force_peak=150.0)
    th, om, I, V, sg, cd, g0 = _states()
    h, t = 12.5e-6, 2e-4
    fr = np.where(np.arange(th.size) % 5 == 0, 0.0, 1.0)
    vec = eq.rk4_step(th, om, I, V, t, h, fr, sg, cd, g0, P, None)
    compiled = njit(lambda *a: eq.rk4_step(*a, None))
    for i in range(0, th.size, 7):
        args = (th[i], om[i], I[i], V[i], t, h, fr[i], sg[i], cd[i], g0[i], P)
        py = eq.rk4_step(*args, None)
        c = compiled(*args)
        for j in range(5):
            assert float(py[j]) == pytest.approx(float(vec[j][i]), rel=1e-14, abs=1e-300)
            assert c[j] == pytest.approx(float(py[j]), rel=1e-14, abs=1e-300)
    if available():
        assert isinstance(c[0], float)      # really compiled: plain floats, not numpy scalars


def test_one_sign_blocking_and_open_coil():
    P = eq.pack(P0)
    k = 0.02
    # at I = 0 a voltage that would drive the wrong sign leaves the coil floating
    assert eq.current_rate(k, 0.0, 0.0, 10.0, -1.0, 1.0, P) == 0.0
    assert eq.current_rate(k, 0.0, 0.0, -10.0, -1.0, 1.0, P) < 0.0
    assert eq.current_rate(k, 0.0, 0.0, 10.0, 0.0, 1.0, P) > 0.0      # bipolar: no blocking
    assert eq.current_rate(k, 0.0, 1e-3, 10.0, -1.0, 1.0, P) > 0.0   # only exactly at zero
    assert eq.current_rate(k, 0.0, 5.0, 10.0, None, 0.0, P) == 0.0    # open coil


def test_gas_force_opposes_with_its_decay_and_none_means_none():
    P = eq.pack(P0, gas_force_peak=200.0, gas_decay=3e-4)
    base = eq.acceleration(0.0, 0.0, 0.0, 0.0, 1e-3, None, None, P)
    assert base == 0.0
    a_now = eq.acceleration(0.0, 0.0, 0.0, 0.0, 1e-3, 1e-3, None, P)
    a_later = eq.acceleration(0.0, 0.0, 0.0, 0.0, 1.3e-3, 1e-3, None, P)
    assert a_now == pytest.approx(-200.0 * P0.r / P0.J_eq)
    assert a_later == pytest.approx(a_now * math.exp(-1.0))
    assert eq.acceleration(0.0, 0.0, 0.0, 0.0, 1e-3, -np.inf, None, P) == 0.0
    assert eq.acceleration(0.0, 0.0, 0.0, 0.0, 1e-3, np.inf, None, P) == pytest.approx(a_now)   # held: full force


def _integrate(P, th, om, I, V, h, n, cd=None):
    e_ohm = e_supply = 0.0
    for _ in range(n):
        th, om, I, q, w = eq.rk4_step(th, om, I, V, 0.0, h, 1.0, None, cd, None, P, None)
        e_ohm += P[eq.P_R] * w
        e_supply += V * q
    return th, om, I, e_ohm, e_supply


def test_substep_conserves_energy_unforced():
    """Open coil: kinetic + cogging energy stays constant to RK4 accuracy over a swing."""
    P = eq.pack(P0)
    th0, om0 = math.radians(-80.0) / P0.pole_pairs, 0.0
    E0 = float(cm.mechanical_energy(P0, th0, om0))
    th, om, *_ = _integrate(P, th0, om0, 0.0, 0.0, 12.5e-6, 800, cd=0.0)
    depth = P0.Kc / P0.pole_pairs
    assert abs(float(cm.mechanical_energy(P0, th, om)) - E0) < 1e-9 * depth
    assert abs(th - th0) > 1e-3                 # it did move


def test_substep_energy_balance_driven():
    """Driven: ∫V·I dt = ∫R·I² dt + Δ(mechanical) + Δ(½LI²) with q, w from the sub-step."""
    P = eq.pack(P0)
    th0 = 0.02
    E0 = float(cm.mechanical_energy(P0, th0, 0.0))
    th, om, I, e_ohm, e_sup = _integrate(P, th0, 0.0, 0.0, 3.0, 12.5e-6, 400)
    dE = float(cm.mechanical_energy(P0, th, om)) - E0 + float(cm.magnetic_energy(P0, I))
    assert e_sup == pytest.approx(e_ohm + dE, rel=1e-8)
    assert e_ohm > 0.1 * e_sup


def test_fixed_step_converges_at_fourth_order():
    P = eq.pack(P0)
    end = []
    for n in (50, 100, 200):
        th, om, I, *_ = _integrate(P, 0.03, 10.0, -2.0, 5.0, 2e-3 / n, n)
        end.append(th)
    e1, e2 = abs(end[0] - end[2]), abs(end[1] - end[2])
    assert e1 / e2 > 10.0                        # ≈ 2⁴·(1 + 1/15) for a 4th-order scheme
