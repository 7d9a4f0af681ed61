"""Closing from opening by mirror symmetry where the model is symmetric; a separate solve where not."""
import numpy as np
import pytest

from ctamd_model import SuiteParams
from ctamd_model.loader import load_suite
from ctamd_planner.cache import PlanCache
from ctamd_planner.phase_plane import PhaseGrid, Problem, mirror_opening
from ctamd_planner.service import PlannerService, PlanRequest, ServiceConfig


def _asymmetric():
    """A cogging table with a small even part: its potential is no longer even about mid-stroke."""
    ang = np.arange(-180.0, 180.0, 5.0)
    x = np.radians(ang)
    val = -np.sin(2 * x) + 0.08 * np.cos(x)
    return load_suite('', {'actuator': {'cogging_shape': {'kind': 'table', 'angle_e_deg': ang.tolist(),
                                                          'value': val.tolist()}}})


def _svc(tmp_path, suite):
    log = []
    svc = PlannerService(suite, PlanCache(str(tmp_path)), ServiceConfig(max_evaluations=1500,
                                                                       reference_time_limit=2.0),
                         log=log.append)
    return svc, log


def test_the_default_model_is_mirror_symmetric():
    s = SuiteParams()
    for rpm in (1500.0, 6000.0):
        close = Problem(s, rpm, direction='close')
        op = mirror_opening(close)
        assert op is not None and op.direction == 'open'
        go, gc = PhaseGrid(op), PhaseGrid(close)
        cur = np.where(go.s < 0.1, -10.0, np.where((go.s > 0.8) & go.powered, -4.0, 0.0))
        a, b = go.evaluate(cur), gc.evaluate(cur)
        assert b.loss == pytest.approx(a.loss, rel=1e-9)
        assert b.t_5_95 == pytest.approx(a.t_5_95, rel=1e-9)
    assert mirror_opening(Problem(s, 6000.0)) is None                 # an opening is no mirror


def test_an_asymmetric_model_is_not():
    s = _asymmetric()
    assert mirror_opening(Problem(s, 3000.0, direction='close')) is None


def test_symmetric_closing_is_the_mirrored_opening_plan(tmp_path):
    svc, log = _svc(tmp_path, SuiteParams())
    c = svc.plan(PlanRequest(4000.0, 'intake', 'close'))
    assert any('the opening plan mirrored' in m for m in log)
    solves = [m for m in log if m.startswith('nelder_mead ') and 'evaluations' in m]
    assert len(solves) == 1 and solves[0].startswith('nelder_mead open')        # one solve: the opening
    o = svc.plan(PlanRequest(4000.0, 'intake', 'open'))
    assert o.from_cache
    assert c.metrics['ohmic_loss'] == pytest.approx(o.metrics['ohmic_loss'], rel=1e-9)
    for k in ('duration', 't_5_95', 'landing_velocity', 'peak_current'):
        assert c.metrics[k] == pytest.approx(o.metrics[k], rel=1e-9), k


def test_asymmetric_closing_is_solved_separately(tmp_path):
    svc, log = _svc(tmp_path, _asymmetric())
    svc.plan(PlanRequest(3000.0, 'intake', 'close'))
    assert not any('mirrored' in m for m in log)
    assert any(m.startswith('nelder_mead close') and 'evaluations' in m for m in log)
