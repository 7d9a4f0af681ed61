"""ctamd_runtime.cdr: the fixed-layout ActuatorState against rclpy's own serialisation, both ways."""
import numpy as np
import pytest

pytest.importorskip('rclpy')

from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402
from ctamd_interfaces.msg import ActuatorState  # noqa: E402

from ctamd_runtime.cdr import ACTUATOR_STATE_ARRAYS, actuator_state_layout  # noqa: E402

NAMES = ['cyl1_intake_a', 'cyl1_exhaust_b', 'x']      # lengths that leave padding after each string


def _message(rng, names):
    n = len(names)
    st = ActuatorState(valve_names=list(names), step=2 ** 40 + 3, watchdog_tripped=True)
    st.header.stamp.sec, st.header.stamp.nanosec = 7, 999_950_000
    for f in ('theta_m', 'omega_m', 'current', 'lift', 'voltage', 'last_impact_velocity'):
        setattr(st, f, rng.normal(size=n).tolist())
    st.seated, st.at_stop = [True, False, True][:n], [False, True, True][:n]
    st.fault, st.impact_count = bytes([0, 4, 1][:n]), [0, 2 ** 32 - 1, 5][:n]
    return st


def test_written_bytes_are_read_by_rclpy_as_the_same_message():
    st = _message(np.random.default_rng(0), NAMES)
    w = actuator_state_layout(NAMES).writer()
    v = w.views
    v['sec'][0], v['nanosec'][0], v['step'][0], v['watchdog_tripped'][0] = 7, 999_950_000, st.step, True
    for name, _ in ACTUATOR_STATE_ARRAYS:
        v[name][:] = np.asarray(getattr(st, name) if name != 'fault' else list(st.fault))
    assert deserialize_message(w.bytes(), ActuatorState) == st


def test_rclpy_bytes_match_the_layout_and_read_back_exactly():
    st = _message(np.random.default_rng(1), NAMES)
    layout = actuator_state_layout(NAMES)
    data = serialize_message(st)
    assert layout.matches(data)
    got = layout.read(data)
    assert (got['sec'][0], got['nanosec'][0], got['step'][0]) == (7, 999_950_000, st.step)
    for name, _ in ACTUATOR_STATE_ARRAYS:
        ref = list(st.fault) if name == 'fault' else list(getattr(st, name))
        assert got[name].tolist() == ref, name
    assert bool(got['watchdog_tripped'][0])


@pytest.mark.parametrize('names', [['cyl1_intake_a', 'cyl1_exhaust_c', 'x'], NAMES[:2], NAMES + ['y']])
def test_another_valve_list_or_count_does_not_match(names):
    assert not actuator_state_layout(NAMES).matches(serialize_message(_message(np.random.default_rng(2), names)))


def test_other_frame_ids_and_short_arrays_do_not_match():
    st = _message(np.random.default_rng(3), NAMES)
    st.header.frame_id = 'e'
    assert not actuator_state_layout(NAMES).matches(serialize_message(st))
    assert actuator_state_layout(NAMES, 'e').matches(serialize_message(st))
    st.header.frame_id, st.current = '', [1.0, 2.0]
    assert not actuator_state_layout(NAMES).matches(serialize_message(st))


def test_command_and_engine_state_layouts_against_rclpy():
    from ctamd_interfaces.msg import ActuatorCommand, EngineState
    from ctamd_runtime.cdr import actuator_command_layout, engine_state_layout
    cmd = ActuatorCommand(step=9, voltage=[1.5, -24.0, 0.25])
    cmd.header.stamp.sec, cmd.header.stamp.nanosec = 1, 2
    lay = actuator_command_layout(3)
    assert lay.matches(serialize_message(cmd)) and lay.read(serialize_message(cmd))['voltage'].tolist() == [1.5, -24.0, 0.25]
    w = lay.writer()
    w.views['sec'][0], w.views['nanosec'][0], w.views['step'][0], w.views['voltage'][:] = 1, 2, 9, [1.5, -24.0, 0.25]
    assert deserialize_message(w.bytes(), ActuatorCommand) == cmd
    cmd.valve_names = ['a', 'b', 'c']
    assert not lay.matches(serialize_message(cmd)) and actuator_command_layout(3, ['a', 'b', 'c']).matches(
        serialize_message(cmd))
    es = EngineState(step=5, speed_rpm=6000.0, speed_command_rpm=5999.5, crank_angle_deg=719.9, cycle=2 ** 33)
    es.header.stamp.sec, es.header.stamp.nanosec = 3, 4
    lay = engine_state_layout()
    got = lay.read(serialize_message(es))
    assert lay.matches(serialize_message(es))
    assert [got[k][0] for k in ('step', 'speed_rpm', 'speed_command_rpm', 'crank_angle_deg', 'cycle')] == \
        [5, 6000.0, 5999.5, 719.9, 2 ** 33]
    w = lay.writer()
    for k in ('step', 'speed_rpm', 'speed_command_rpm', 'crank_angle_deg', 'cycle'):
        w.views[k][0] = getattr(es, k)
    w.views['sec'][0], w.views['nanosec'][0] = 3, 4
    assert deserialize_message(w.bytes(), EngineState) == es
