"""The yardstick: the collocation optimum of the planning problem, and the SLSQP reference's closing."""
import numpy as np
import pytest

from ctamd_model import SuiteParams
from ctamd_planner import yardstick as yardstick_mod
from ctamd_planner.cache import PlanCache
from ctamd_planner.collocation import collocation_optimum
from ctamd_planner.phase_plane import PhaseGrid, Problem
from ctamd_planner.reference import reference_optimum
from ctamd_planner.yardstick import Yardstick

SUITE = SuiteParams()


@pytest.fixture(scope='module')
def opening_6000():
    g = PhaseGrid(Problem(SUITE, 6000.0))
    return g, collocation_optimum(g)


def test_the_optimum_is_feasible_as_evaluated(opening_6000):
    g, r = opening_6000
    assert r.success
    p = g.evaluate(r.current)
    assert p.feasible and p.loss == pytest.approx(r.profile.loss, rel=1e-12)
    assert p.current[-1] == 0.0                  # it lands unpowered


def test_it_bounds_the_slsqp_subset_problem(opening_6000):
    """SLSQP pins I = 0 past the far hump and crosses it at exactly hump_velocity: a feasible
    point of the whole problem, so the optimum of the whole problem is not above it."""
    g, r = opening_6000
    ref = reference_optimum(g, starts=[r.current])
    assert ref.success
    assert r.profile.loss <= ref.profile.loss * (1 + 1e-6)


@pytest.mark.parametrize('rpm', [6000.0, 5000.0, 4000.0])
def test_closing_converges_and_equals_opening(rpm):
    po, pc = PhaseGrid(Problem(SUITE, rpm, 'open')), PhaseGrid(Problem(SUITE, rpm, 'close'))
    ro, rc = collocation_optimum(po), collocation_optimum(pc)
    assert ro.success and rc.success
    assert rc.profile.loss == pytest.approx(ro.profile.loss, rel=1e-6)


def test_gas_force_is_constraints_and_the_evaluation_agrees():
    g = PhaseGrid(Problem(SUITE, 6000.0, 'open', valve_kind='exhaust', gas_force_peak=150.0))
    r = collocation_optimum(g)
    assert r.success and r.profile.feasible
    # the evaluation's gas torque is the fixed point of its own times
    assert np.max(np.abs(g.ext_torque(r.profile.t) - r.profile.ext_torque)) < 1e-8
    nominal = collocation_optimum(PhaseGrid(Problem(SUITE, 6000.0)))
    assert r.profile.loss > nominal.profile.loss


def test_slsqp_closing_converges_where_the_5_95_limit_binds():
    """The closing gradient of the 5–95 % constraint had the wrong sign: it never converged."""
    out = {}
    for d in ('open', 'close'):
        g = PhaseGrid(Problem(SUITE, 6000.0, d))
        start = collocation_optimum(g).current.copy()
        start[g.i_far:] = 0.0
        r = reference_optimum(g, starts=[start])
        assert r.success, r.message
        assert r.profile.violations['t_5_95'] == pytest.approx(0.0, abs=1e-6)     # it binds
        out[d] = r.profile.loss
    assert out['close'] == pytest.approx(out['open'], rel=1e-6)


def test_yardstick_solves_once_per_problem_and_caches_on_disk(tmp_path, monkeypatch):
    prob = Problem(SUITE, 6000.0)
    ys = Yardstick(PlanCache(tmp_path))
    e = ys.reference(prob)
    assert e.status == 'ok' and e.method == 'collocation'
    assert ys.gap(prob, 1.1 * e.loss) == pytest.approx(0.1)

    def no_solve(*a, **k):
        raise AssertionError('solved again')

    monkeypatch.setattr(yardstick_mod, 'collocation_optimum', no_solve)
    again = Yardstick(PlanCache(tmp_path))            # another process: from the disk
    assert again.reference(prob).loss == e.loss
    assert np.isnan(again.gap(prob.replace(rpm=5000.0), 1.0, solve=False))
    assert yardstick_mod.gap(prob, e.loss, PlanCache(tmp_path)) == pytest.approx(0.0, abs=1e-12)


def test_a_unipolar_drive_gets_one_sign():
    import dataclasses
    suite = dataclasses.replace(SUITE, drive=dataclasses.replace(SUITE.drive, topology='single_switch'))
    g = PhaseGrid(Problem(suite, 6000.0))
    r = collocation_optimum(g)
    assert r.success and 'current_sign' in r.profile.violations
    assert np.all(r.current * g.prob.sign >= 0.0)
