"""Message <-> core conversions of the driver node (the one place that knows both)."""
from __future__ import annotations

import array
import math
import struct
from types import SimpleNamespace

import numpy as np

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Header

from ctamd_interfaces.msg import ActuatorCommand, ActuatorState, ControllerState, EngineState, ValveEvent
from ctamd_interfaces.srv import PlanTrajectory
from ctamd_runtime.cdr import actuator_command_layout, actuator_state_layout, engine_state_layout

from .driver_core import EngineInput
from .events import EventMetrics
from .plan_client import PlanAnswer, PlanRequest

LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN, 'ERROR': DiagnosticStatus.ERROR}
CONTROLLER_STATE_ARRAYS = ('reference_lift', 'feedback_lift', 'error_lift', 'reference_velocity',
                           'feedback_velocity', 'reference_current', 'feedback_current', 'output_voltage')


def stamp(t: float) -> TimeMsg:
    sec = int(math.floor(t))
    return TimeMsg(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


def seconds(st) -> float:
    return st.sec + st.nanosec * 1e-9


def _doubles(v) -> array.array:
    return array.array('d', np.ascontiguousarray(v, dtype=float).tobytes())


def _per_valve(a, n, dtype, fill):
    """An optional per-valve field: as an array if it has n entries, else n × fill."""
    return np.asarray(a, dtype=dtype) if len(a) == n else np.full(n, fill, dtype=dtype)


def state_sizes(msg) -> tuple[int, ...]:
    """Lengths of the ActuatorState arrays that must have one entry per valve."""
    return len(msg.theta_m), len(msg.current), len(msg.voltage), len(msg.seated), len(msg.at_stop)


def measurement(msg, n: int) -> SimpleNamespace:
    """ActuatorState -> the DriverCore's measurement (optional per-valve fields filled)."""
    return SimpleNamespace(step=int(msg.step), time=seconds(msg.header.stamp),
                           theta_m=np.asarray(msg.theta_m, dtype=float), current=np.asarray(msg.current, dtype=float),
                           voltage=np.asarray(msg.voltage, dtype=float),
                           seated=np.asarray(msg.seated, dtype=bool), at_stop=np.asarray(msg.at_stop, dtype=bool),
                           fault=_per_valve(msg.fault, n, int, ActuatorState.FAULT_NONE),
                           last_impact_velocity=_per_valve(msg.last_impact_velocity, n, float, np.nan),
                           impact_count=_per_valve(msg.impact_count, n, np.int64, 0))


class WireState:
    """An ActuatorState read straight from its CDR bytes (:class:`StateReader`): the fields the driver uses."""
    __slots__ = ('header', 'step', 'valve_names', 'theta_m', 'omega_m', 'current', 'lift', 'voltage', 'seated',
                 'at_stop', 'fault', 'last_impact_velocity', 'impact_count', 'watchdog_tripped')


class StateReader:
    """Reads ActuatorState bytes of the driver's valve list without rclpy's per-field conversion.

    ``read(data)`` is None for bytes of another layout (another valve list, a
    frame id, other array sizes): the node then lets rclpy deserialise them, and
    the lock-step client judges them as before.  The arrays are views of a
    private copy of the bytes (writable, owned by the one state).
    """

    FIELDS = ('theta_m', 'omega_m', 'current', 'lift', 'voltage', 'seated', 'at_stop', 'fault',
              'last_impact_velocity', 'impact_count')

    def __init__(self, names):
        self.names = list(names)
        self.layout = actuator_state_layout(self.names)
        self._slots = [(f, *self.layout.slots[f]) for f in self.FIELDS]
        self._sec, self._nsec, self._step, self._wd = (self.layout.slots[f][0] for f in
                                                       ('sec', 'nanosec', 'step', 'watchdog_tripped'))

    def read(self, data) -> WireState | None:
        if not self.layout.matches(data):
            return None
        buf = bytearray(data)
        s = WireState()
        s.header = Header(stamp=TimeMsg(sec=int.from_bytes(buf[self._sec:self._sec + 4], 'little', signed=True),
                                        nanosec=int.from_bytes(buf[self._nsec:self._nsec + 4], 'little')))
        s.step = int.from_bytes(buf[self._step:self._step + 8], 'little')
        s.watchdog_tripped = bool(buf[self._wd])
        s.valve_names = self.names
        for f, off, dtype, n in self._slots:
            setattr(s, f, np.frombuffer(buf, dtype, n, off))
        return s


def engine_input(msg: EngineState) -> EngineInput | None:
    """EngineState -> EngineInput; None for NaN or negative fields."""
    if not (math.isfinite(msg.crank_angle_deg) and math.isfinite(msg.speed_rpm)) or msg.speed_rpm < 0:
        return None
    return EngineInput(float(msg.crank_angle_deg), float(msg.speed_rpm), int(msg.cycle), int(msg.step))


def command(step: int, names, voltage, header=None) -> ActuatorCommand:
    """The ActuatorCommand answering step ``step`` (header copied from its state, if given)."""
    cmd = ActuatorCommand()
    if header is not None:
        cmd.header.stamp = header.stamp
        cmd.header.frame_id = header.frame_id
    cmd.step = int(step)
    cmd.valve_names = names
    cmd.voltage = _doubles(voltage)
    return cmd


class Commands:
    """The one preallocated ActuatorCommand the lock-step answers are written into.

    Its voltage is an ``array.array`` refilled in place through a numpy view
    (publishing reads its buffer); the last answer stays in it for a re-send
    until the next answer overwrites it.  Its ``valve_names`` are empty (the
    sim's rule, ctamd_sim.lockstep: empty means its own order): the answer is in the
    order of a state whose names the driver has just checked against its own,
    and 16 strings per step were the larger part of the command's bytes.
    """

    def __init__(self, names):
        self._wire = actuator_command_layout(len(names)).writer()
        self._v = self._wire.views

    def answer(self, step: int, header, voltage):
        """The command answering state ``step`` (its header's stamp and frame copied), as CDR bytes
        (ctamd_runtime.cdr: rclpy's per-field conversion was half the publish); a typed message
        for a state with a frame id."""
        if header.frame_id:
            return command(step, [], voltage, header)
        v = self._v
        v['sec'][0], v['nanosec'][0] = header.stamp.sec, header.stamp.nanosec
        v['step'][0] = step
        v['voltage'][:] = voltage
        return self._wire.bytes()


class WireEngine:
    """An EngineState read from its CDR bytes (:class:`EngineReader`): the fields the driver uses."""
    __slots__ = ('step', 'speed_rpm', 'speed_command_rpm', 'crank_angle_deg', 'cycle')


class EngineReader:
    """EngineState bytes read in place (None for another layout: rclpy's turn)."""

    def __init__(self):
        self.layout = engine_state_layout()
        slots = self.layout.slots
        self._at = slots['step'][0]
        # step, speed, speed command, crank angle, cycle: contiguous, 8-aligned, in this order
        assert [slots[f][0] - self._at for f in WireEngine.__slots__] == [0, 8, 16, 24, 32], slots
        self._unpack = struct.Struct('<Q3dQ').unpack_from

    def read(self, data) -> WireEngine | None:
        if not self.layout.matches(data):
            return None
        e = WireEngine()
        e.step, e.speed_rpm, e.speed_command_rpm, e.crank_angle_deg, e.cycle = self._unpack(data, self._at)
        return e


def controller_state(s: dict, header_stamp, step: int, names) -> ControllerState:
    """DriverCore.controller_state() -> ControllerState."""
    cs = ControllerState()
    cs.header.stamp = header_stamp
    cs.step = step
    cs.valve_names = names
    for k in CONTROLLER_STATE_ARRAYS:
        setattr(cs, k, _doubles(s[k]))
    cs.mode = array.array('B', s['mode'].astype(np.uint8).tobytes())
    return cs


def valve_event(e: EventMetrics) -> ValveEvent:
    ev = ValveEvent()
    ev.header.stamp = stamp(e.t_end)
    ev.start = stamp(e.t_start)
    ev.valve_name, ev.valve_kind, ev.direction = e.valve_name, e.valve_kind, e.direction
    ev.method = e.method
    ev.engine_cycle = int(e.engine_cycle)
    for k in ('engine_speed_rpm', 'crank_angle_start_deg', 't_5_95', 't_5_95_limit', 'landing_velocity',
              'landing_velocity_limit', 'ohmic_loss', 'planned_ohmic_loss', 'supply_energy', 'max_tracking_error'):
        setattr(ev, k, float(getattr(e, k)))
    ev.t_5_95_ok, ev.landing_ok, ev.within_limits = bool(e.t_5_95_ok), bool(e.landing_ok), bool(e.within_limits)
    return ev


def plan_request(r: PlanRequest) -> PlanTrajectory.Request:
    req = PlanTrajectory.Request()
    req.engine_speed_rpm = r.engine_speed_rpm
    req.valve_kind, req.direction = r.valve_kind, r.direction
    req.method = r.method
    req.sample_rate_hz = r.sample_rate_hz
    req.gas_force_peak, req.gas_force_decay = r.gas_force_peak, r.gas_force_decay
    return req


def plan_answer(resp, r: PlanRequest) -> PlanAnswer:
    """PlanTrajectory.Response (or None) -> PlanAnswer; trajectory fields left empty mean the request's."""
    if resp is None:
        return PlanAnswer(False)
    if resp.code != PlanTrajectory.Response.SUCCESS:
        return PlanAnswer(False, int(resp.code), resp.message)
    tr = resp.trajectory
    loss = tr.metrics.ohmic_loss
    plan = dict(valve_kind=tr.valve_kind or r.valve_kind, direction=tr.direction or r.direction,
                engine_speed_rpm=tr.engine_speed_rpm or r.engine_speed_rpm, time=tr.time, theta_m=tr.theta_m,
                omega_m=tr.omega_m, alpha_m=tr.alpha_m, lift=tr.lift, current=tr.current, voltage=tr.voltage,
                method=tr.method, topology=tr.topology, params_digest=tr.params_digest,
                ohmic_loss=float(loss) if math.isfinite(loss) and loss > 0 else float('nan'))
    return PlanAnswer(True, int(resp.code), resp.message, bool(resp.from_cache), plan,
                      bool(getattr(resp, 'provisional', False)))


def diagnostics(now_stamp, name: str, core, loop: dict, planner_available: bool, stats: dict) -> DiagnosticArray:
    """/diagnostics of the driver: level and message from the core's health; the loop figures, the
    node's counters, the core's counters and the faulted valves as values."""
    st = DiagnosticStatus(name=f'{name}: valve driver', hardware_id='ctamd')
    if core is None:
        st.level, st.message = DiagnosticStatus.WARN, 'waiting for the first actuator state'
    else:
        level, st.message = core.health()
        st.level = LEVELS[level]
        status = core.status()
        vals = {**loop, 'faults': status['faults'], 'enabled': str(core.enabled),
                'planner_available': str(bool(planner_available)), 'plans': str(status['plans'])}
        vals.update({k: str(v) for k, v in stats.items()})
        vals.update({f'core.{k}': str(v) for k, v in core.counters.items()})
        for valve, info in status['per_valve'].items():
            vals[f'valve.{valve}'] = f"{','.join(info['faults'])} ({info['position']})"
        st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
    return DiagnosticArray(header=Header(stamp=now_stamp), status=[st])
