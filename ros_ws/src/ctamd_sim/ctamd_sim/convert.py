"""Messages ↔ sim state: the one place ctamd_sim turns Measurements into ROS messages and back.

ActuatorState, EngineState, /clock and JointState are preallocated and refilled
in place each step (the lock-step loop publishes them at the step rate).  Fault names
and diagnostic levels come from the generated message types.
"""
from __future__ import annotations

import array

import numpy as np
from builtin_interfaces.msg import Time
from ctamd_interfaces.msg import ActuatorState, EngineState
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ctamd_model import electrical_torque
from ctamd_runtime.cdr import (ACTUATOR_STATE_ARRAYS, actuator_command_layout, actuator_state_layout,
                               engine_state_layout)
from .faults import FAULT_NAMES  # noqa: F401 (the diagnostics' fault names)


def stamp(t_ns: int) -> Time:
    s, ns = divmod(t_ns, 1_000_000_000)
    return Time(sec=s, nanosec=ns)


def command_voltage(voltage) -> np.ndarray:
    """ActuatorCommand.voltage as a float64 array (no copy when rclpy hands over an array.array)."""
    if isinstance(voltage, array.array):
        return np.frombuffer(voltage, dtype=np.float64)
    return np.asarray(voltage, dtype=np.float64)


def _buffer(msg, field: str, typecode: str, n: int, dtype) -> np.ndarray:
    """A numpy view of ``msg.field``, set to an ``array.array`` of n zeros (refilled in place each step).

    The view is of the array the message holds: its setter stores a copy of what it is given."""
    setattr(msg, field, array.array(typecode, bytes(n * np.dtype(dtype).itemsize)))
    buf = getattr(msg, field)
    assert isinstance(buf, array.array) and buf.typecode == typecode, (field, type(buf))
    return np.frombuffer(buf, dtype=dtype)


class StateMessages:
    """The preallocated messages of one step k: header stamps and /clock are k·dt.

    Every array field is an ``array.array`` the message keeps (publishing
    reads its buffer): a step copies the Measurement's arrays into numpy views
    of them, with no list or new array per field.  The three messages share one stamp, set once per step.
    """

    def __init__(self, valve_names, dt_ns: int, actuator_params):
        self.dt_ns = dt_ns
        self.params = actuator_params          # for the joint_states effort (electrical torque)
        n = len(valve_names)
        self._k = None
        self._stamp = Time()
        self.actuator = st = ActuatorState()
        st.valve_names = list(valve_names)
        st.header.stamp = self._stamp
        self._views = []                       # (Measurement field, view) copied each step
        for field, code, dtype in (('theta_m', 'd', np.float64), ('omega_m', 'd', np.float64),
                                   ('current', 'd', np.float64), ('lift', 'd', np.float64),
                                   ('voltage', 'd', np.float64), ('fault', 'B', np.uint8),
                                   ('last_impact_velocity', 'd', np.float64), ('impact_count', 'I', np.uint32)):
            self._views.append((field, _buffer(st, field, code, n, dtype)))
        self._wire = actuator_state_layout(valve_names).writer()      # the same messages as CDR bytes
        self._engine_wire = engine_state_layout().writer()
        self.engine = EngineState()
        self.engine.header.stamp = self._stamp
        self.clock_msg = Clock(clock=self._stamp)
        self.joints = js = JointState()
        js.name = list(valve_names)
        js.header.stamp = self._stamp
        self._joint_views = [_buffer(js, f, 'd', n, np.float64) for f in ('position', 'velocity', 'effort')]

    def _stamp_of(self, k: int) -> Time:
        if k != self._k:
            self._k = k
            self._stamp.sec, self._stamp.nanosec = divmod(k * self.dt_ns, 1_000_000_000)
        return self._stamp

    def engine_state(self, m) -> EngineState:
        es = self.engine
        self._stamp_of(m.step)
        es.step = m.step
        es.speed_rpm = m.speed_rpm
        es.speed_command_rpm = m.speed_command_rpm
        es.crank_angle_deg = m.crank_angle_deg
        es.cycle = m.cycle
        return es

    def actuator_state(self, m, watchdog_tripped: bool) -> ActuatorState:
        st = self.actuator
        self._stamp_of(m.step)
        st.step = m.step
        for field, view in self._views:
            view[:] = getattr(m, field)
        st.seated = m.seated.tolist()           # bool[]: rclpy takes a sequence of bools only
        st.at_stop = m.at_stop.tolist()
        st.watchdog_tripped = watchdog_tripped
        return st

    def engine_state_cdr(self, m) -> bytes:
        """:meth:`engine_state` as its serialised bytes (what the node publishes)."""
        v = self._engine_wire.views
        v['sec'][0], v['nanosec'][0] = divmod(m.step * self.dt_ns, 1_000_000_000)
        v['step'][0], v['cycle'][0] = m.step, m.cycle
        v['speed_rpm'][0], v['speed_command_rpm'][0] = m.speed_rpm, m.speed_command_rpm
        v['crank_angle_deg'][0] = m.crank_angle_deg
        return self._engine_wire.bytes()

    def actuator_state_cdr(self, m, watchdog_tripped: bool) -> bytes:
        """:meth:`actuator_state` as its serialised bytes (ctamd_runtime.cdr), which the node publishes:
        rclpy's per-field conversion of the typed message was the larger half of the publish."""
        v = self._wire.views
        v['sec'][0], v['nanosec'][0] = divmod(m.step * self.dt_ns, 1_000_000_000)
        v['step'][0] = m.step
        for field, _ in ACTUATOR_STATE_ARRAYS:
            v[field][:] = getattr(m, field)
        v['watchdog_tripped'][0] = watchdog_tripped
        return self._wire.bytes()

    def clock(self, k: int) -> Clock:
        self._stamp_of(k)
        return self.clock_msg

    def joint_state(self, m) -> JointState:
        js = self.joints
        self._stamp_of(m.step)
        pos, vel, eff = self._joint_views
        pos[:] = m.theta_m
        vel[:] = m.omega_m
        eff[:] = electrical_torque(self.params, m.theta_m, m.current)
        return js


class CommandReader:
    """ActuatorCommand bytes with no valve names and one voltage per valve, read in place: (step, voltage
    view), or None for any other layout (rclpy deserialises it and the server judges it as ever)."""

    def __init__(self, n_valves: int):
        self.layout = actuator_command_layout(n_valves)
        self._step, _, _ = self.layout.slots['step']
        self._v = self.layout.slots['voltage']

    def read(self, data):
        if not self.layout.matches(data):
            return None
        off, dtype, n = self._v
        return int.from_bytes(data[self._step:self._step + 8], 'little'), np.frombuffer(data, dtype, n, off)


def diagnostics(sim, server, rate: float, dt_ns: int) -> DiagnosticArray:
    """One DiagnosticStatus of the plant and the lock-step server: step rate, counters, faults, and
    the per-valve supply / clamp / ohmic energy (J, valve_names order), which ActuatorState has no field for."""
    faulty = [f'{nm}:{FAULT_NAMES[int(c)]}' for nm, c in zip(sim.valve_names, sim.fault_codes.tolist()) if c]
    st = DiagnosticStatus(name='ctamd_sim: plant', hardware_id='ctamd_sim')
    if server.watchdog_tripped:
        st.level, st.message = DiagnosticStatus.ERROR, 'watchdog tripped: no actuator/command, holding 0 V'
    elif faulty:
        st.level, st.message = DiagnosticStatus.WARN, f'{len(faulty)} valve fault(s)'
    elif not server.first_command and server.mode == 'lock_step':
        st.level, st.message = DiagnosticStatus.OK, 'waiting for the first actuator/command'
    else:
        st.level, st.message = DiagnosticStatus.OK, f'{server.mode} at {rate:.0f} steps/s'
    vals = dict(mode=server.mode, step=sim.step_index, sim_time=f'{sim.time:.6f}', step_rate=f'{rate:.1f}',
                real_time_factor=f'{rate * sim.dt:.4f}', watchdog_tripped=server.watchdog_tripped,
                faults=' '.join(faulty) or 'none', rejected_commands=server.rejected_commands,
                overcurrent_trips=sim.counters['overcurrent_trips'], impacts=sim.impact_total,
                crank_angle_deg=f'{sim.crank_angle_deg:.2f}', engine_speed_rpm=f'{sim.engine_speed_rpm:.1f}',
                **server.counters)
    e = sim.energy
    for key, x in (('supply_energy_J', e.supply), ('clamp_energy_J', e.clamp), ('ohmic_energy_J', e.ohmic)):
        vals[key] = ' '.join(f'{v:.6g}' for v in x.tolist())
    vals['backend'] = sim.backend
    st.values = [KeyValue(key=k, value=str(v)) for k, v in vals.items()]
    arr = DiagnosticArray(status=[st])
    arr.header.stamp = stamp(sim.step_index * dt_ns)
    return arr
