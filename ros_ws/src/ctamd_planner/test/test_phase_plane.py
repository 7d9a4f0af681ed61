"""Phase-plane evaluation: energy, time, symmetry, gradients of the reference transcription."""
import numpy as np
import pytest

from ctamd_model import SuiteParams, mechanical_energy
from ctamd_planner.errors import Infeasible, InvalidRequest
from ctamd_planner.phase_plane import PhaseGrid, Problem
from ctamd_planner.reference import _Transcription


@pytest.fixture(scope='module')
def grid():
    return PhaseGrid(Problem(SuiteParams(), 6000.0))


def test_zero_current_does_not_leave_the_seat(grid):
    p = grid.evaluate(np.zeros_like(grid.theta))
    assert p.stalled


def test_energy_balance_and_hump_velocity(grid):
    # a constant push off the seat then nothing: energy at the far hump = work done
    cur = np.where(grid.s < 0.05, -8.0, 0.0)
    p = grid.evaluate(cur)
    a = grid.a
    e = mechanical_energy(a, grid.theta, p.omega)
    w = grid.cumwork(grid.kf * cur)
    assert np.allclose(e - e[0], w, atol=1e-9)
    assert not p.stalled and p.loss > 0


def test_closing_mirrors_opening():
    po = PhaseGrid(Problem(SuiteParams(), 6000.0, direction='open'))
    pc = PhaseGrid(Problem(SuiteParams(), 6000.0, direction='close'))
    assert np.allclose(po.theta, -pc.theta)
    cur = np.where(po.s < 0.1, -10.0, np.where((po.s > 0.8) & po.powered, -5.0, 0.0))
    a, b = po.evaluate(cur), pc.evaluate(cur)
    assert a.loss == pytest.approx(b.loss, rel=1e-12)
    assert a.t_5_95 == pytest.approx(b.t_5_95, rel=1e-12)
    assert np.allclose(a.voltage, b.voltage)


def test_reference_gradients_match_finite_differences(grid):
    tr = _Transcription(grid, 30)
    x = -np.linspace(50.0, 10.0, tr.nodes.size)
    x[tr.nodes.size // 2:] = -20.0
    for fun, jac in ((tr.f, tr.df), (tr.ineq, tr.dineq), (tr.eq, tr.deq)):
        G = np.atleast_2d(jac(x))
        E = np.eye(x.size) * 1e-5
        N = np.array([(np.atleast_1d(fun(x + e)) - np.atleast_1d(fun(x - e))) / 2e-5 for e in E]).T
        assert np.max(np.abs(G - N)) <= 1e-5 * max(1.0, np.max(np.abs(N)))


def test_bad_problems_are_rejected():
    with pytest.raises(InvalidRequest):
        Problem(SuiteParams(), float('nan'))
    with pytest.raises(InvalidRequest):
        Problem(SuiteParams(), 6000.0, direction='sideways')
    with pytest.raises(InvalidRequest):
        Problem(SuiteParams(), 6000.0, gas_force_peak=100.0)   # intake: no gas force
    s = SuiteParams.from_dict({'drive': {'topology': 'single_switch', 'current_sign': 1}})
    with pytest.raises(Infeasible) as e:
        Problem(s, 6000.0).check_drive()
    assert e.value.limit == 'current_sign'
