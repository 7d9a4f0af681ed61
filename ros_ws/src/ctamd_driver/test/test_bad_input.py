"""Bad input never moves a valve: rejected with a log line and a counter."""
import numpy as np
import pytest

from ctamd_interfaces.msg import ControllerState

from ctamd_driver.driver_core import DriverConfig, DriverCore, EngineInput
from ctamd_driver.plans import PlanError

from conftest import quintic_plan

NAMES = ['cyl1_intake_a', 'cyl1_exhaust_a']


class M:
    """A minimal ActuatorState-like measurement: both valves latched closed."""
    def __init__(self, step, p, theta=None, current=None):
        self.step = step
        self.time = step * 50e-6
        self.theta_m = np.full(2, p.theta_m_seat) if theta is None else np.asarray(theta, float)
        self.current = np.zeros(2) if current is None else np.asarray(current, float)
        self.lift = p.r * (self.theta_m - p.theta_m_seat)
        self.voltage = np.zeros(2)
        self.seated = np.ones(2, bool)
        self.at_stop = np.zeros(2, bool)
        self.fault = np.zeros(2, np.uint8)
        self.last_impact_velocity = np.full(2, np.nan)
        self.impact_count = np.zeros(2, np.uint32)


@pytest.mark.parametrize('rpm', [float('nan'), float('inf'), -100.0, 0.0, 1e9, True, 'fast', None])
def test_bad_speed_commands_are_rejected(actuator, rpm):
    core = DriverCore(NAMES)
    assert core.set_speed_command(6000.0)
    assert not core.set_speed_command(rpm)
    assert core.speed_command == 6000.0
    assert core.counters['rejected_speed_commands'] == 1
    assert 'rejected' in core.log[-1]


def test_bad_plans_are_rejected_and_do_not_start_valves(actuator):
    core = DriverCore(NAMES)
    bad = quintic_plan('intake', 'open')
    bad.voltage[4] = np.nan
    with pytest.raises(PlanError):
        core.add_plan(bad)
    slow = quintic_plan('intake', 'close', T=9e-3)         # 5-95 % too long for 6000 rpm
    with pytest.raises(PlanError):
        core.add_plan(slow)
    assert core.counters['rejected_plans'] == 2
    # run a full engine cycle at 6000 rpm: nothing has a valid plan, so nothing moves
    p = actuator
    for k in range(800):
        v = core.step(M(k, p), EngineInput((k * 1.8) % 720, 6000.0, 0, k))
        assert np.all(v == 0.0)
    assert not (core.phase != 0).any()
    assert core.counters['missed_openings'] >= 1
    assert any('no covering plan' in line for line in core.log)


def test_nan_state_of_latched_valves_keeps_them_still(actuator):
    core = DriverCore(NAMES, config=DriverConfig(start_enabled=False))
    p = actuator
    for k in range(10):
        v = core.step(M(k, p, theta=[np.nan, p.theta_m_seat], current=[0.0, np.inf]),
                      EngineInput(0.0, 6000.0, 0, k))
        assert np.all(v == 0.0) and np.all(np.isfinite(v))
    assert core.counters['nan_states'] == 10
    # a short gap is predicted through; only a persistent one is a sensor fault
    assert not core.supervisor.faulted().any()
    for k in range(10, 30):
        core.step(M(k, p, theta=[np.nan, p.theta_m_seat]), EngineInput(0.0, 6000.0, 0, k))
    assert core.supervisor.faulted()[0]


def test_nan_engine_state_is_ignored(actuator):
    core = DriverCore(NAMES)
    p = actuator
    core.step(M(0, p), EngineInput(10.0, 6000.0, 0, 0))
    v = core.step(M(1, p), EngineInput(float('nan'), float('nan'), 0, 1))
    assert np.all(v == 0.0)
    assert core.scheduler.unwrapped == pytest.approx(10.0)


def test_disable_stops_openings_enable_resumes(actuator):
    core = DriverCore(NAMES)
    for d in ('open', 'close'):
        for kind in ('intake', 'exhaust'):
            core.add_plan(quintic_plan(kind, d))
    assert 'disabled' in core.set_enabled(False)
    p = actuator
    for k in range(800):
        v = core.step(M(k, p), EngineInput((k * 1.8) % 720, 6000.0, 0, k))
        assert np.all(v == 0.0)
    assert core.controller_state()['mode'].tolist() == [ControllerState.MODE_DISABLED] * 2
    core.set_enabled(True)
    started = False
    for k in range(800, 1600):
        core.step(M(k, p), EngineInput((k * 1.8) % 720, 6000.0, 0, k))
        started |= bool((core.phase != 0).any())
    assert started


def test_a_plan_arriving_late_does_not_move_a_pending_event_into_the_past(actuator):
    """The pending event keeps the plan it was armed with; a new (slower, longer-lead) plan
    is used from the next event on, so the switch never skips an opening."""
    core = DriverCore(['cyl1_intake_a'])
    for d in ('open', 'close'):
        core.add_plan(quintic_plan('intake', d, rpm=6000.0, T=4.5e-3))
    p = actuator
    rpm, dt = 3000.0, 50e-6
    step_deg = 6 * rpm * dt
    started = []
    k = 0
    crank = 0.0
    while k < 4000 and not started:
        m = M(k, p)
        m.theta_m, m.seated = m.theta_m[:1], m.seated[:1]
        for f in ('current', 'lift', 'voltage', 'at_stop', 'fault', 'last_impact_velocity', 'impact_count'):
            setattr(m, f, getattr(m, f)[:1])
        if k == 200:   # the 3000 rpm plan arrives once the opening (at 330°) is armed with the 6000 one
            for d in ('open', 'close'):
                core.add_plan(quintic_plan('intake', d, rpm=3000.0, T=11e-3))
        core.step(m, EngineInput(crank % 720, rpm, 0, k))
        if core.phase[0] != 0:
            started.append(core.plan[0].engine_speed_rpm)
        k += 1
        crank += step_deg
    assert started == [6000.0]
    assert core.counters['missed_openings'] == 0
    core.step(m, EngineInput(crank % 720, rpm, 0, k))
    assert core._lock[0] is not None and core._lock[0].engine_speed_rpm == 3000.0   # the next event
