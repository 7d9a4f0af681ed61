"""convert: message <-> core, both ways (generated message types, no node, no process)."""
import math

import numpy as np
import pytest

pytest.importorskip('ctamd_interfaces.msg')

from ctamd_interfaces.msg import ActuatorState, ControllerState, EngineState  # noqa: E402
from ctamd_interfaces.srv import PlanTrajectory  # noqa: E402
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402

from ctamd_driver import convert  # noqa: E402
from ctamd_driver.driver_core import DriverCore  # noqa: E402
from ctamd_driver.plan_client import PlanClient, PlanRequest  # noqa: E402

from conftest import quintic_plan  # noqa: E402
from test_plan_client import Log  # noqa: E402

NAMES = ['cyl1_intake_a', 'cyl1_exhaust_a']


def _state(step=7, t=1.25, **kw):
    m = ActuatorState(step=step, valve_names=NAMES, theta_m=[-0.1, 0.1], current=[0.5, -0.5], voltage=[1.0, 2.0],
                      seated=[True, False], at_stop=[False, True], **kw)
    m.header.stamp.sec, m.header.stamp.nanosec = int(t), int(round((t % 1) * 1e9))
    m.header.frame_id = 'engine'
    return m


def test_actuator_state_to_measurement_fills_the_optional_fields():
    m = convert.measurement(_state(), 2)
    assert m.step == 7 and m.time == pytest.approx(1.25)
    assert m.theta_m.tolist() == [-0.1, 0.1] and m.seated.dtype == bool and m.at_stop.tolist() == [False, True]
    assert m.fault.tolist() == [ActuatorState.FAULT_NONE] * 2 and np.isnan(m.last_impact_velocity).all()
    assert m.impact_count.tolist() == [0, 0]
    full = convert.measurement(_state(fault=[ActuatorState.FAULT_STUCK, 0], last_impact_velocity=[0.1, 0.2],
                                      impact_count=[3, 4]), 2)
    assert full.fault.tolist() == [ActuatorState.FAULT_STUCK, 0] and full.impact_count.tolist() == [3, 4]
    assert convert.state_sizes(_state()) == (2, 2, 2, 2, 2)


def test_engine_state_nan_or_negative_is_none():
    assert convert.engine_input(EngineState(step=3, crank_angle_deg=90.0, speed_rpm=6000.0, cycle=2)) == \
        convert.EngineInput(90.0, 6000.0, 2, 3)
    assert convert.engine_input(EngineState(crank_angle_deg=math.nan, speed_rpm=6000.0)) is None
    assert convert.engine_input(EngineState(crank_angle_deg=0.0, speed_rpm=-1.0)) is None


def test_command_answers_its_state():
    st = _state()
    cmd = convert.command(st.step, NAMES, np.array([1.5, -2.0]), st.header)
    assert cmd.step == 7 and list(cmd.valve_names) == NAMES and cmd.voltage.tolist() == [1.5, -2.0]
    assert cmd.header.stamp == st.header.stamp and cmd.header.frame_id == 'engine'
    assert convert.command(3, NAMES, np.zeros(2)).header.frame_id == ''


def test_stamp_round_trip():
    for t in (0.0, 1.25, 12.999999999, 3.00005):
        assert convert.seconds(convert.stamp(t)) == pytest.approx(t, abs=1e-9)
    assert convert.stamp(0.9999999999).nanosec <= 999_999_999


def test_controller_state_modes_are_the_message_constants():
    core = DriverCore(NAMES)
    core.step(convert.measurement(_state(), 2), convert.EngineInput(0.0, 6000.0, 0, 7))
    cs = convert.controller_state(core.controller_state(), _state().header.stamp, 7, NAMES)
    assert list(cs.mode) == [ControllerState.MODE_LATCHED_CLOSED, ControllerState.MODE_LATCHED_OPEN]
    assert len(cs.reference_lift) == 2 and cs.step == 7


def test_plan_request_and_answer_round_trip():
    r = PlanRequest('exhaust', 'open', 6000.0, 'nelder_mead', 20000.0, 150.0, 3e-4)
    req = convert.plan_request(r)
    assert (req.valve_kind, req.direction, req.engine_speed_rpm, req.method, req.sample_rate_hz,
            req.gas_force_peak, req.gas_force_decay) == ('exhaust', 'open', 6000.0, 'nelder_mead', 20000.0, 150.0, 3e-4)
    p = quintic_plan('exhaust', 'open', 6000.0)
    resp = PlanTrajectory.Response(code=PlanTrajectory.Response.SUCCESS, from_cache=True)
    tr = resp.trajectory
    for k in ('time', 'theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage'):
        setattr(tr, k, getattr(p, k).tolist())
    tr.params_digest = p.params_digest           # the planner's model digest: required by the driver
    tr.metrics.ohmic_loss = 0.25                 # kind/direction/speed left empty: the request's
    a = convert.plan_answer(resp, r)
    assert a.ok and a.from_cache and a.plan['valve_kind'] == 'exhaust' and a.plan['ohmic_loss'] == 0.25
    client = PlanClient(Log())
    client.attach(DriverCore(NAMES))
    plan = client.answered(r, a, 0.0)
    assert plan is not None and plan.engine_speed_rpm == 6000.0 and client.core.store.plans('exhaust', 'open')
    bad = convert.plan_answer(PlanTrajectory.Response(code=PlanTrajectory.Response.INFEASIBLE, message='no'), r)
    assert not bad.ok and bad.code == PlanTrajectory.Response.INFEASIBLE and bad.message == 'no'
    assert convert.plan_answer(None, r).code is None
    tr.metrics.ohmic_loss = math.nan
    assert math.isnan(convert.plan_answer(resp, r).plan['ohmic_loss'])


def test_diagnostics_levels_and_values():
    arr = convert.diagnostics(convert.stamp(1.0), 'driver', None, {}, False, {})
    assert arr.status[0].level == DiagnosticStatus.WARN and 'waiting' in arr.status[0].message
    core = DriverCore(NAMES)
    core.step(convert.measurement(_state(), 2), convert.EngineInput(0.0, 6000.0, 0, 7))
    loop = {'loop_rate_hz': '1.0', 'max_callback_ms': '0.1', 'mean_callback_ms': '0.1'}
    st = convert.diagnostics(convert.stamp(1.0), 'driver', core, loop, True, {'states': 1}).status[0]
    vals = {kv.key: kv.value for kv in st.values}
    assert st.name == 'driver: valve driver' and st.level == DiagnosticStatus.WARN
    assert st.message == 'no covering plan: valves held closed'
    assert vals['planner_available'] == 'True' and vals['states'] == '1' and vals['faults'] == 'OK'
    assert eval(vals['plans'], {}) == {f'{k}/{d}': [] for k in ('intake', 'exhaust') for d in ('open', 'close')}
    assert list(vals)[:3] == list(loop) and 'core.steps' in vals
    core.supervisor.report_missed_landing(np.array([True, False]))
    st = convert.diagnostics(convert.stamp(1.0), 'driver', core, loop, True, {}).status[0]
    vals = {kv.key: kv.value for kv in st.values}
    assert st.level == DiagnosticStatus.ERROR and st.message == 'faults: MISSED_LANDING'
    assert vals['valve.cyl1_intake_a'].startswith('MISSED_LANDING')


def test_state_reader_reads_the_serialised_state_as_its_measurement():
    from rclpy.serialization import serialize_message
    st = _state(fault=[ActuatorState.FAULT_STUCK, 0], last_impact_velocity=[0.1, float('nan')], impact_count=[3, 4],
                omega_m=[1.0, 2.0], lift=[0.0, 0.008])
    st.header.frame_id = ''
    reader = convert.StateReader(NAMES)
    w = reader.read(serialize_message(st))
    assert w is not None and w.step == 7 and w.header.stamp == st.header.stamp and w.valve_names == NAMES
    a, b = convert.measurement(w, 2), convert.measurement(st, 2)
    for f in vars(b):
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f
    assert convert.state_sizes(w) == convert.state_sizes(st)
    w.theta_m[0] = 5.0                                   # its own copy of the bytes: writable
    assert reader.read(serialize_message(_state())) is None          # frame_id 'engine': rclpy's turn
    other = _state()
    other.header.frame_id, other.valve_names = '', NAMES[::-1]
    assert reader.read(serialize_message(other)) is None


def test_commands_are_the_bytes_of_the_answer_and_engine_bytes_read_back():
    from rclpy.serialization import deserialize_message, serialize_message
    from ctamd_interfaces.msg import ActuatorCommand
    st = _state()
    st.header.frame_id = ''
    data = convert.Commands(NAMES).answer(7, st.header, np.array([1.5, -2.0]))
    cmd = deserialize_message(data, ActuatorCommand)
    assert (cmd.step, cmd.voltage.tolist(), list(cmd.valve_names)) == (7, [1.5, -2.0], [])
    assert cmd.header.stamp == st.header.stamp
    typed = convert.Commands(NAMES).answer(7, _state().header, np.zeros(2))          # a frame id: typed
    assert typed.header.frame_id == 'engine' and list(typed.valve_names) == []
    es = EngineState(step=3, crank_angle_deg=90.0, speed_rpm=6000.0, cycle=2)
    assert convert.engine_input(convert.EngineReader().read(serialize_message(es))) == convert.EngineInput(90.0, 6000.0, 2, 3)
    es.header.frame_id = 'x'
    assert convert.EngineReader().read(serialize_message(es)) is None
