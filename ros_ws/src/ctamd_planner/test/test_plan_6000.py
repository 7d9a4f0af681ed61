"""The paper's benchmark, 6000 rpm, checked by forward simulation of the planned voltage.

Forward simulation: the plan's voltage (linear between the dense plan nodes) is
applied open-loop to ctamd_model.state_derivative (RK45, rtol 1e-10) from rest
on the seat with the planned initial current.  The swing between two unstable
humps amplifies any model/plan mismatch slowly, so we compare over the
transition (5 %→95 % and the landing) with tolerances of 1 % on the 5–95 %
time (the plan keeps a 0.5 % time margin, plus the check's own discretisation)
and 0.05 mm on the lift trajectory, and check landing ≤ 0.3 m/s.
"""
import numpy as np
import pytest

from ctamd_model import SuiteParams, lift, ohmic_loss, t_5_95
from ctamd_planner.baseline import baseline_trajectory
from ctamd_planner.optimiser import nelder_mead
from ctamd_planner.phase_plane import PhaseGrid, Problem
from ctamd_planner.plan import plan_from_profile
from ctamd_planner.reference import reference_optimum

from sim import simulate_voltage

RPM = 6000.0


@pytest.fixture(scope='module')
def solved():
    prob = Problem(SuiteParams(), RPM)
    g = PhaseGrid(prob)
    nm = nelder_mead(g)
    ref = reference_optimum(g, starts=[nm.current])
    base = baseline_trajectory(prob)
    plan = plan_from_profile('nelder_mead', g, nm.profile, evaluations=nm.evaluations,
                             wall_time=nm.wall_time)
    return prob, g, nm, ref, base, plan


def test_report_numbers(solved, capsys):
    prob, g, nm, ref, base, plan = solved
    m = plan.metrics()
    t, th, om, al, cur, volt, res, T = base
    eb = float(ohmic_loss(prob.suite.actuator, t, cur))
    with capsys.disabled():
        print(f'\nNM loss {nm.profile.loss:.4f} J  ref {ref.profile.loss:.4f} J  baseline {eb:.4f} J  '
              f'gap {100 * (nm.profile.loss / ref.profile.loss - 1):.2f} %  t595 {m["t_5_95"] * 1e3:.3f} ms  '
              f'dur {m["duration"] * 1e3:.3f} ms  land {m["landing_velocity"]:.3f}  Ipk {m["peak_current"]:.1f}  '
              f'Vpk {m["peak_voltage"]:.1f}  evals {nm.evaluations}  wall {nm.wall_time:.1f} s  '
              f'viol {nm.profile.violations}  baseline residual {res:.2e}')


def test_baseline_is_finite_symmetric_and_bipolar(solved):
    prob, g, nm, ref, base, plan = solved
    t, th, om, al, cur, volt, res, T = base
    assert abs(res) < 1e-6
    a = prob.suite.actuator
    assert t_5_95(t, lift(a, th), a.full_lift) == pytest.approx(prob.t_5_95_limit, rel=1e-3)
    assert np.all(np.isfinite(cur))


def test_forward_simulation_meets_the_paper_limits(solved):
    prob, g, nm, ref, base, plan = solved
    a = prob.suite.actuator
    sol = simulate_voltage(a, plan.t, plan.voltage, plan.theta[0], plan.current[0], plan.t[-1])
    ts = np.linspace(0, plan.t[-1], 20001)
    th, om, cur = sol.sol(ts)
    x = lift(a, th)
    xp = np.interp(ts, plan.t, lift(a, plan.theta))
    i95 = np.searchsorted(xp, 0.95 * a.full_lift)
    assert np.max(np.abs(x[:i95] - xp[:i95])) < 5e-5
    t595 = float(t_5_95(ts, x, a.full_lift))
    assert t595 <= 3.5e-3
    assert t595 == pytest.approx(plan.metrics()['t_5_95'], rel=1e-2)
    # landing: the simulated valve reaches the stop at ≤ 0.3 m/s (the plan lands at
    # (1 − landing_margin)·0.3: braking past the hump puts it on its landing limit)
    k = np.nonzero(th >= a.theta_m_stop)[0]
    v_land = a.r * om[k[0]] if k.size else a.r * om[-1]
    assert nm.profile.landing_velocity <= 0.3 * (1 - prob.landing_margin) * (1 + 1e-6)
    assert 0 < v_land <= 0.3
    # one current sign in simulation too
    # One current sign while the plan drives the coil.  Past the far hump the
    # plan's current is zero and its voltage is just the planned back-EMF, so
    # open loop a small mismatch current of either sign flows there (a drive
    # opens its switch instead): allow it 5 % of the peak, no more.
    peak = np.max(np.abs(plan.current))
    t_far = plan.t[np.nonzero(np.abs(plan.current) > 0.05)[0][-1]]
    assert np.all(cur[ts <= t_far] <= 0.05)
    assert np.max(cur) < 0.05 * peak


def test_one_sign(solved):
    prob, g, nm, ref, base, plan = solved
    m = plan.metrics()
    assert m['current_sign'] == -1 and m['switches_needed'] == 1


def test_half_the_baseline_loss(solved):
    prob, g, nm, ref, base, plan = solved
    m = plan.metrics()
    assert m['current_sign'] == -1 and m['switches_needed'] == 1
    t, th, om, al, cur, volt, res, T = base
    eb = float(ohmic_loss(prob.suite.actuator, t, cur))
    assert m['ohmic_loss'] < 0.5 * eb


def test_plan_meets_every_limit(solved):
    prob, g, nm, ref, base, plan = solved
    assert nm.profile.feasible, nm.profile.violations


def test_within_two_percent_of_reference(solved):
    prob, g, nm, ref, base, plan = solved
    # The SLSQP reference still pins I = 0 past the far hump (a subset of the problem, since
    # the hump crossing became an inequality with braking after it): Nelder–Mead, which may brake
    # there, must not be above it (it is ~10 % below at 6000 rpm).
    assert ref.success, ref.message
    assert nm.profile.loss <= 1.02 * ref.profile.loss
