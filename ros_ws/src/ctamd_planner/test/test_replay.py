"""A plan replayed open loop in the sim's plant lands where the plan says (issue 10, honest metrics).

The served voltage samples are held per 50 µs control step and integrated by the
sim's RK4 plant (4 sub-steps).  Tolerances: landing velocity within 0.02 m/s,
5–95 % time and duration within 1 %.  The valve swings between two unstable
humps, which amplifies any plan/plant mismatch: the old samples (a smoothed node
voltage interpolated in time) landed at 0.169 m/s and 6.42 ms at 6000 rpm.
"""
import numpy as np
import pytest

from ctamd_model import SuiteParams, t_5_95
from ctamd_planner.optimiser import nelder_mead
from ctamd_planner.phase_plane import PhaseGrid, Problem
from ctamd_planner.plan import plan_from_profile

from sim import replay_in_plant

RATE = 20000.0


@pytest.fixture(scope='module', params=[(6000.0, 'open'), (3000.0, 'open'), (6000.0, 'close')],
                ids=lambda p: f'{p[0]:g}-{p[1]}')
def planned(request):
    rpm, direction = request.param
    prob = Problem(SuiteParams(), rpm, direction)
    g = PhaseGrid(prob)
    nm = nelder_mead(g, max_evaluations=6000)
    assert nm.profile.feasible
    return prob, plan_from_profile('nelder_mead', g, nm.profile)


def test_open_loop_replay_lands_where_the_plan_says(planned):
    prob, plan = planned
    a = prob.suite.actuator
    m = plan.metrics()
    opening = prob.direction == 'open'
    t_land, v_land, ts, lifts = replay_in_plant(a, plan.sample(RATE), opening=opening)
    assert v_land == pytest.approx(m['landing_velocity'], abs=0.02)
    assert t_land == pytest.approx(m['duration'], rel=0.01)
    assert float(t_5_95(ts, lifts, a.full_lift, opening)) == pytest.approx(m['t_5_95'], rel=0.01)


def test_peak_voltage_is_what_the_samples_need(planned):
    """The reported peak covers the served samples and the grid's one-sided voltages."""
    prob, plan = planned
    s = plan.sample(RATE)
    assert plan.metrics()['peak_voltage'] >= float(np.max(np.abs(s['voltage']))) - 0.02 * prob.suite.drive.bus_voltage
    assert plan.metrics()['peak_voltage'] == pytest.approx(plan.peak_voltage)
