"""ctamd_sim.convert: Measurement / EngineSim state -> messages, ActuatorCommand -> arrays."""
from __future__ import annotations

import array

import numpy as np
import pytest

pytest.importorskip('ctamd_interfaces.msg')

from ctamd_interfaces.msg import ActuatorState  # noqa: E402
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402

from ctamd_model import electrical_torque  # noqa: E402
from ctamd_sim import EngineSim, convert  # noqa: E402
from ctamd_sim.lockstep import LockStepServer, Outputs  # noqa: E402

VALVES = {'valves': {'names': ['cyl1_intake_a', 'cyl1_exhaust_a']}}


def test_fault_names_come_from_the_message_and_agree_with_the_sim():
    assert convert.FAULT_NAMES[ActuatorState.FAULT_OPEN_CIRCUIT] == 'open_circuit'


def test_command_voltage_takes_rclpy_arrays_without_a_copy_and_plain_lists():
    buf = array.array('d', [1.0, -2.5])
    v = convert.command_voltage(buf)
    assert v.dtype == np.float64 and v.tolist() == [1.0, -2.5]
    buf[0] = 7.0
    assert v[0] == 7.0                                     # a view of the message's buffer
    assert convert.command_voltage([3, 4]).tolist() == [3.0, 4.0]
    assert convert.command_voltage(array.array('d')).shape == (0,)


def test_state_messages_carry_the_measurement_and_stamp_k_dt():
    sim = EngineSim(VALVES)
    sim.step([-24.0, 0.0])
    m = sim.step([-24.0, 0.0])
    msgs = convert.StateMessages(sim.valve_names, 50_000, sim.params)
    st = msgs.actuator_state(m, True)
    assert st.step == 2 and list(st.valve_names) == list(sim.valve_names)
    assert (st.header.stamp.sec, st.header.stamp.nanosec) == (0, 100_000)
    for f in ('theta_m', 'omega_m', 'current', 'lift', 'voltage', 'last_impact_velocity'):
        assert np.array_equal(np.asarray(getattr(st, f)), getattr(m, f), equal_nan=True), f
    assert list(st.seated) == m.seated.tolist() and list(st.at_stop) == m.at_stop.tolist()
    assert list(st.fault) == m.fault.tolist() and list(st.impact_count) == m.impact_count.tolist()
    assert st.watchdog_tripped is True
    assert msgs.actuator_state(m, False) is st and not st.watchdog_tripped     # preallocated, refilled
    es = msgs.engine_state(m)
    assert (es.step, es.crank_angle_deg, es.speed_rpm, es.speed_command_rpm, es.cycle) == \
        (2, m.crank_angle_deg, m.speed_rpm, m.speed_command_rpm, m.cycle)
    assert msgs.clock(2).clock == st.header.stamp == es.header.stamp
    js = msgs.joint_state(m)
    assert list(js.name) == list(sim.valve_names) and js.position.tolist() == m.theta_m.tolist()
    assert js.effort.tolist() == electrical_torque(sim.params, m.theta_m, m.current).tolist()
    from rclpy.serialization import deserialize_message
    wire, st = deserialize_message(msgs.actuator_state_cdr(m, True), ActuatorState), msgs.actuator_state(m, True)
    for f in ActuatorState.get_fields_and_field_types():        # the bytes published are the typed message
        a, b = getattr(wire, f), getattr(st, f)
        assert a == b if f in ('header', 'step', 'valve_names', 'watchdog_tripped') else \
            np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True), f
    t = convert.stamp(3_000_000_001)
    assert (t.sec, t.nanosec) == (3, 1)


def _server(sim, **kw):
    out = Outputs(engine=lambda m: None, state=lambda m, wd: None, joints=lambda m: None)
    return LockStepServer(sim, out, clock=lambda: 0.0, **kw)


def _values(arr):
    (st,) = arr.status
    return st, {kv.key: kv.value for kv in st.values}


def test_diagnostics_report_counters_faults_energy_and_level():
    sim = EngineSim(VALVES)
    server = _server(sim)
    st, d = _values(convert.diagnostics(sim, server, 0.0, 50_000))
    assert (st.level, st.message) == (DiagnosticStatus.OK, 'waiting for the first actuator/command')
    server.on_command(0, np.zeros(2))
    server.on_command(7, np.zeros(2))
    sim.set_fault('cyl1_exhaust_a', ActuatorState.FAULT_STUCK)
    st, d = _values(convert.diagnostics(sim, server, 1234.5, 50_000))
    assert (st.level, st.message) == (DiagnosticStatus.WARN, '1 valve fault(s)')
    assert d['faults'] == 'cyl1_exhaust_a:stuck' and d['step'] == '1' and d['step_rate'] == '1234.5'
    assert d['rejected_commands'] == '1' and d['rejected_stale_step'] == '1' and d['commands_accepted'] == '1'
    assert d['real_time_factor'] == '0.0617' and d['backend'] == sim.backend
    assert len(d['supply_energy_J'].split()) == 2 and len(d['ohmic_energy_J'].split()) == 2
    assert list(d)[:3] == ['mode', 'step', 'sim_time'] and list(d)[-1] == 'backend'
    server.watchdog_tripped = True
    st, _ = _values(convert.diagnostics(sim, server, 0.0, 50_000))
    assert st.level == DiagnosticStatus.ERROR
    free = _server(EngineSim(VALVES), mode='free_run')
    st, d = _values(convert.diagnostics(free.sim, free, 99.6, 50_000))
    assert (st.level, st.message, d['mode']) == (DiagnosticStatus.OK, 'free_run at 100 steps/s', 'free_run')


def test_diagnostics_stamp_is_the_sim_time():
    s = EngineSim(VALVES)
    for _ in range(3):
        s.step([0.0, 0.0])
    arr = convert.diagnostics(s, _server(s), 0.0, 50_000)
    assert (arr.header.stamp.sec, arr.header.stamp.nanosec) == (0, 150_000)


def test_engine_bytes_and_command_reader():
    from rclpy.serialization import deserialize_message, serialize_message
    from ctamd_interfaces.msg import ActuatorCommand, EngineState
    sim = EngineSim(VALVES)
    m = sim.step([-24.0, 0.0])
    msgs = convert.StateMessages(sim.valve_names, 50_000, sim.params)
    assert deserialize_message(msgs.engine_state_cdr(m), EngineState) == msgs.engine_state(m)
    cmd = ActuatorCommand(step=4, voltage=[1.0, -3.0])
    step, v = convert.CommandReader(2).read(serialize_message(cmd))
    assert step == 4 and v.tolist() == [1.0, -3.0]
    cmd.valve_names = list(sim.valve_names)             # with names: rclpy's path, the server checks them
    assert convert.CommandReader(2).read(serialize_message(cmd)) is None
    assert convert.CommandReader(3).read(serialize_message(ActuatorCommand(step=4, voltage=[1.0, -3.0]))) is None
