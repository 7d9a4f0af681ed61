"""The five physics checks of the sim (issue 4) plus the integrator's consistency with ctamd_model."""
import math

import numpy as np
import pytest
from scipy.integrate import quad

from ctamd_model import ActuatorParams, cogging_potential, mechanical_energy, state_derivative
from ctamd_sim import EngineSim
from ctamd_sim.plant import FREE, Plant

P = ActuatorParams()
ONE = {'valves.names': ['cyl1_intake_a']}


def free_swing_sim(**cfg):
    """One valve with an open coil: no current, no back-EMF braking — the unforced plant."""
    c = dict(ONE, **{'faults.open_circuit': ['cyl1_intake_a'], 'contact.restitution': 0.0})
    c.update(cfg)
    return EngineSim(c)


def natural_time(p, omega0, th_from, th_to, E=None):
    """Free-swing time from th_from (speed omega0, or energy E) to th_to: quadrature of dθ/ω(θ)."""
    if E is None:
        E = float(mechanical_energy(p, th_from, omega0))

    def inv_speed(th):
        return 1.0 / math.sqrt(2.0 * (E - float(cogging_potential(p, th))) / p.J_eq)

    t, err = quad(inv_speed, th_from, th_to, limit=200, epsabs=1e-13, epsrel=1e-11)
    return t


def test_derivative_matches_ctamd_model():
    rng = np.random.default_rng(1)
    n = 50
    pl = Plant(P, n)
    th = rng.uniform(P.theta_m_seat, P.theta_m_stop, n)
    om, I, V = rng.normal(0, 100, n), rng.normal(0, 20, n), rng.uniform(-24, 24, n)
    a, di = pl._f(th, om, I, V, 0.0, None, None, None)
    _, a_ref, di_ref = state_derivative(P, th, om, I, V)
    np.testing.assert_allclose(a, a_ref, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(di, di_ref, rtol=1e-12, atol=1e-9)
    # a measured (table) cogging shape takes the generic path and still agrees
    ang = np.arange(-180, 180, 15.0)
    p2 = ActuatorParams.from_dict({'cogging_shape': {'kind': 'table', 'angle_e_deg': ang.tolist(),
                                                     'value': (-np.sin(2 * np.deg2rad(ang))).tolist()}})
    pl2 = Plant(p2, n)
    assert not pl2.fast
    a2, _ = pl2._f(th, om, I, V, 0.0, None, None, None)
    _, a2_ref, _ = state_derivative(p2, th, om, I, V)
    np.testing.assert_allclose(a2, a2_ref, rtol=1e-12, atol=1e-9)


def test_unforced_swing_conserves_energy():
    """Open coil, no friction: kinetic + cogging energy is constant to 1e-9 relative.

    A swing about the mid-stroke detent (never touching a contact) over 40 ms
    (six periods), and the seat→stop flight of a kicked valve up to its landing.
    """
    sim = free_swing_sim()
    sim.plant.set_state(0.0, 120.0, 0.0, latched=FREE)
    E0 = float(sim.plant.mechanical_energy()[0])
    drift = 0.0
    for _ in range(800):
        sim.step([0.0])
        drift = max(drift, abs(float(sim.plant.mechanical_energy()[0]) - E0))
    assert not sim.impacts
    swing = E0 - float(cogging_potential(P, 0.0))      # the energy that moves
    assert drift / swing < 1e-9, drift

    sim = free_swing_sim()
    sim.plant.set_state(P.theta_m_seat, 20.0, 0.0, latched=FREE)
    E0 = float(sim.plant.mechanical_energy()[0])
    while not sim.impacts:
        E = float(sim.plant.mechanical_energy()[0])
        if not sim.impacts and sim.true_state.latched[0] == FREE:
            assert abs(E - E0) < 1e-9 * E0
        sim.step([0.0])
        assert sim.step_index < 400


# The kick must lift the valve over the cogging hump at 90° el: from the seat (92° el) that
# takes ω > sqrt(2·ΔU/J_eq) ≈ 6.65 rad/s (0.086 m/s).
@pytest.mark.parametrize('kick', [7.0, 10.0, 20.0])   # rad/s  (0.09–0.26 m/s)
def test_release_from_seat_swings_to_stop_in_natural_time(kick):
    """Latched on the seat at I = 0, a small velocity kick: the valve lands on the stop
    after exactly the free-swing time ∫dθ/ω (quadrature), within 1 µs, at the kick speed
    (the seat and stop are at equal cogging potential)."""
    sim = free_swing_sim()
    assert sim.true_state.latched[0] == -1
    sim.step([0.0])
    assert sim.true_state.latched[0] == -1             # latched: stays at zero current
    t_kick = sim.time
    sim.plant.set_state(P.theta_m_seat, kick, 0.0, latched=FREE)
    while not sim.impacts:
        sim.step([0.0])
        assert sim.time < 0.1
    ev = sim.impacts[0]
    assert ev.contact == 'stop' and ev.landing
    t_nat = natural_time(P, kick, P.theta_m_seat, P.theta_m_stop)
    assert abs((ev.time - t_kick) - t_nat) < 1e-6, (ev.time - t_kick, t_nat)
    assert ev.velocity == pytest.approx(P.r * kick, rel=1e-7)
    for _ in range(100):
        sim.step([0.0])
    assert sim.true_state.latched[0] == 1 and sim.measurement.at_stop[0]    # latched at the stop


def test_free_swing_5_95_time():
    """The free swing from rest on the hump: 5–95 % of the seat→stop lift (stops at ±92° el)
    takes 5.80 ms by quadrature (docs/design.md §4: first estimated at 'about 5.3 ms'), and the sim agrees."""
    lo = P.theta_m_seat + 0.05 * (P.theta_m_stop - P.theta_m_seat)
    hi = P.theta_m_seat + 0.95 * (P.theta_m_stop - P.theta_m_seat)
    E_hump = float(cogging_potential(P, math.radians(P.hump_e_deg) / P.pole_pairs))
    E = E_hump + 1e-9
    t = natural_time(P, None, lo, hi, E=E)
    assert 5.7e-3 < t < 5.9e-3, t
    sim = free_swing_sim()
    w_lo = math.sqrt(2 * (E - float(cogging_potential(P, lo))) / P.J_eq)
    sim.plant.set_state(lo, w_lo, 0.0, latched=FREE)
    x = [0.0]
    while sim.measurement.lift[0] < 0.95 * P.full_lift:
        x.append(sim.step([0.0]).lift[0])
    # linear interpolation of the 95 % crossing between the last two samples
    k = len(x) - 1
    t_sim = (k - 1 + (0.95 * P.full_lift - x[-2]) / (x[-1] - x[-2])) * sim.dt
    assert t_sim == pytest.approx(t, abs=2e-6)


DRIVEN = {'drive.topology': 'asymmetric_half_bridge'}   # current_sign -1: V = -24 drives current


def driven_profile(n_steps=600):
    """Pull the valve off the seat with a current pulse, demagnetise (the current then stays
    at zero and the valve swings freely), land on the stop, bounce, latch; pull it off the
    stop and land on the seat."""
    v = np.full(n_steps, 24.0)   # −Vbus in the allowed direction: demagnetise / float
    v[:8] = -24.0                # pull off the seat (negative current)
    v[100:104] = -12.0           # a brake pulse near the stop (torque k·I < 0 past mid-stroke)
    v[300:306] = -24.0           # pull off the stop
    return v


def run_profile(cfg, v, repeat=1):
    sim = EngineSim(dict(ONE, **DRIVEN, **cfg))
    th, om, I = [], [], []
    for x in v:
        for _ in range(repeat):
            sim.step([x])
        ts = sim.true_state
        th.append(ts.theta_m[0])
        om.append(ts.omega_m[0])
        I.append(ts.current[0])
    return np.array(th), np.array(om), np.array(I), sim


def test_halving_the_step_changes_the_trajectory_little():
    """Halving the sub-step (4 → 8 RK4 sub-steps) or the control step (50 → 25 µs with the
    same zero-order-hold input) moves a driven trajectory — releases, one-sign current
    blocking, landings and bounces included — by less than 1e-9 rad (13 pm of lift),
    1e-6 rad/s and 1e-7 A; impact velocities by < 1e-9 m/s and impact times by < 1e-11 s.
    (Measured: 8e-11 rad, 4e-8 rad/s, 7e-9 A, 4e-11 m/s, 1e-12 s.)  Events are located in
    time, so none of them is quantised to the step."""
    v = driven_profile()
    th1, om1, I1, s1 = run_profile({}, v)
    th2, om2, I2, s2 = run_profile({'substeps': 8}, v)
    th3, om3, I3, s3 = run_profile({'control_dt': 2.5e-5}, v, repeat=2)
    assert len(s1.impacts) >= 2 and {e.contact for e in s1.impacts} == {'seat', 'stop'}
    for th, om, I, s in ((th2, om2, I2, s2), (th3, om3, I3, s3)):
        assert np.max(np.abs(th - th1)) < 1e-9
        assert np.max(np.abs(om - om1)) < 1e-6
        assert np.max(np.abs(I - I1)) < 1e-7
        assert len(s.impacts) == len(s1.impacts)
        for a, b in zip(s.impacts, s1.impacts):
            assert abs(a.velocity - b.velocity) < 1e-9 and abs(a.time - b.time) < 1e-11


def test_recorded_impact_velocity_is_the_velocity_just_before_contact():
    """(a) From mid-stroke with a known energy, the open-coil valve reaches the seat at
    ω_c = sqrt(2(E − U_seat)/J_eq): the record matches to 1e-9.  (b) Driven: the record
    equals the velocity of the last sample before the contact, extrapolated over the gap."""
    sim = free_swing_sim()
    sim.plant.set_state(0.0, -200.0, 0.0, latched=FREE)    # enough to pass the hump
    E = float(sim.plant.mechanical_energy()[0])
    while not sim.impacts:
        sim.step([0.0])
        assert sim.step_index < 400
    w_c = math.sqrt(2 * (E - float(cogging_potential(P, P.theta_m_seat))) / P.J_eq)
    assert sim.impacts[0].contact == 'seat'
    assert sim.impacts[0].velocity == pytest.approx(P.r * w_c, rel=1e-9)
    assert sim.measurement.last_impact_velocity[0] == sim.impacts[0].velocity
    assert sim.measurement.impact_count[0] == 1

    # (b) a driven landing on the stop with current flowing
    sim = EngineSim(dict(ONE, **DRIVEN))
    v = driven_profile()
    prev = None
    for x in v:
        before = sim.true_state, sim.time
        sim.step([x])
        if sim.impacts:
            prev = before
            break
    ts, t_prev = prev
    ev = sim.impacts[0]
    gap = ev.time - t_prev
    assert 0 <= gap <= sim.dt
    th, om, I = ts.theta_m, ts.omega_m, ts.current
    _, alpha, _ = state_derivative(P, th, om, I, sim.measurement.voltage)
    extrapolated = P.r * abs(om[0] + alpha[0] * gap)
    assert ev.velocity == pytest.approx(extrapolated, rel=2e-3)
    assert ev.velocity == pytest.approx(P.r * abs(om[0]), rel=0.05)


@pytest.mark.parametrize('sign', [-1, 1])
def test_single_switch_never_produces_the_wrong_current_sign(sign):
    """Random commands (including NaN, ±inf, far over range) on 8 valves for 4000 steps:
    the current never takes the wrong sign, the bus only ever delivers energy, the clamp
    only burns it, and the energy balance closes."""
    rng = np.random.default_rng(7)
    names = [f'cyl{c}_{k}_{x}' for c in (1, 2) for k in ('intake', 'exhaust') for x in 'ab']
    sim = EngineSim({'valves.names': names, 'drive.topology': 'single_switch', 'drive.current_sign': sign,
                     'drive.current_limit': 1000.0})
    n = sim.n_valves
    e_bus_prev = np.zeros(n)
    worst = 0.0
    for k in range(4000):
        if k % 20 == 0:
            v = rng.uniform(-60, 60, n)
            v[rng.random(n) < 0.05] = np.nan
            v[rng.random(n) < 0.02] = np.inf
        sim.step(v)
        I = sim.true_state.current
        worst = min(worst, float(np.min(sign * I)))
        e = sim.energy
        assert np.all(e.supply >= e_bus_prev - 1e-15)
        e_bus_prev = e.supply
        assert np.all(e.clamp >= -1e-15)
    assert worst == 0.0
    assert sim.counters['clamped_commands'] > 0
    e = sim.energy
    pl = sim.plant
    mech = pl.mechanical_energy() - float(mechanical_energy(P, P.theta_m_seat, 0.0))
    balance = e.supply - e.clamp - e.ohmic - mech - pl.magnetic_energy()
    # impacts take the kinetic energy they destroy; bound by what was lost at landings
    lost = sum(0.5 * P.J_eq * (ev.velocity / P.r) ** 2 for ev in sim.impacts)
    assert np.all(balance >= -1e-6) and float(balance.sum()) <= lost + 1e-6


def test_h_bridge_energy_balance_without_impacts():
    """H-bridge, a driven swing about mid-stroke with no contact: supply = ohmic + Δmech + ½LI²."""
    sim = EngineSim(dict(ONE))
    sim.plant.set_state(0.0, 0.0, 0.0, latched=FREE)
    E0 = float(sim.plant.mechanical_energy()[0])
    t = np.arange(400) * sim.dt
    for x in 3.0 * np.sin(2 * np.pi * 300 * t):
        sim.step([x])
    assert not sim.impacts
    e, pl = sim.energy, sim.plant
    rhs = e.ohmic + (pl.mechanical_energy() - E0) + pl.magnetic_energy()
    assert e.supply[0] == pytest.approx(rhs[0], abs=1e-9, rel=1e-7)


def test_backends_agree():
    """numpy (reference) and numba (compiled) run the same algorithm: a driven profile with
    releases, current blocking, landings and bounces agrees to rounding."""
    from ctamd_sim import _kernel
    if not _kernel.available():
        pytest.skip('numba not installed')
    v = driven_profile()
    th1, om1, I1, s1 = run_profile({'backend': 'numpy'}, v)
    th2, om2, I2, s2 = run_profile({'backend': 'numba'}, v)
    assert s1.backend == 'numpy' and s2.backend == 'numba'
    assert np.max(np.abs(th1 - th2)) < 1e-11 and np.max(np.abs(I1 - I2)) < 1e-9
    assert [e.contact for e in s1.impacts] == [e.contact for e in s2.impacts]
    np.testing.assert_allclose([e.velocity for e in s1.impacts], [e.velocity for e in s2.impacts], rtol=1e-9)
    np.testing.assert_allclose(s1.energy.ohmic, s2.energy.ohmic, rtol=1e-9)
