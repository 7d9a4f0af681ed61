"""The Nelder–Mead objective: its compiled kernel agrees with the numpy face of the same lines."""
import numpy as np
import pytest

from ctamd_model import SuiteParams
from ctamd_model.jit import available
from ctamd_planner.optimiser import BernsteinShape, nelder_mead
from ctamd_planner.phase_plane import PhaseGrid, Problem

needs_numba = pytest.mark.skipif(not available(), reason='numba not installed')


def _shapes():
    s = SuiteParams()
    yield BernsteinShape(PhaseGrid(Problem(s, 6000.0)))
    yield BernsteinShape(PhaseGrid(Problem(s, 3000.0, direction='close')))
    yield BernsteinShape(PhaseGrid(Problem(s, 6000.0, valve_kind='exhaust', gas_force_peak=150.0)))


@needs_numba
@pytest.mark.parametrize('k', range(3))
def test_compiled_score_and_current_agree_with_numpy(k):
    shape = list(_shapes())[k]
    rng = np.random.default_rng(k)
    x0 = shape.initial()
    n_ok = 0
    for _ in range(40):
        x = x0 * rng.uniform(0.2, 1.8, x0.size)
        a, b = shape.score(x, compiled=False), shape.score(x, compiled=True)
        assert b == pytest.approx(a, rel=1e-12, abs=1e-12)
        ca, _, pa = shape.current(x, compiled=False)
        cb, _, pb = shape.current(x, compiled=True)
        assert np.allclose(cb, ca, rtol=1e-12, atol=1e-12 * np.max(np.abs(ca)))
        if pa is not None and not pa.stalled:
            n_ok += 1
            assert pb.loss == pytest.approx(pa.loss, rel=1e-12)
    assert n_ok > 5     # the test set has evaluated (not stalled) currents


def test_the_profile_scored_is_the_grid_evaluation_of_its_current():
    g = PhaseGrid(Problem(SuiteParams(), 6000.0))
    shape = BernsteinShape(g)
    cur, _, prof = shape.current(shape.initial())
    again = g.evaluate(cur)
    assert prof.loss == pytest.approx(again.loss, rel=1e-12)
    for name, v in prof.violations.items():
        assert v == pytest.approx(again.violations[name], abs=1e-12)


def test_braking_past_the_hump_crosses_it_faster():
    """The optimum of the new problem crosses the far hump above the minimum and brakes after
    it: current flows past the hump and the landing velocity sits on its limit."""
    g = PhaseGrid(Problem(SuiteParams(), 6000.0))
    r = nelder_mead(g, max_evaluations=20000)
    p = r.profile
    assert p.feasible, p.violations
    assert p.hump_velocity > 1.2 * g.prob.hump_velocity
    assert np.max(np.abs(p.current[g.i_far + 1:])) > 1.0
    assert p.current[-1] == 0.0
    assert p.landing_velocity == pytest.approx(g.landing_max, rel=2e-3)
