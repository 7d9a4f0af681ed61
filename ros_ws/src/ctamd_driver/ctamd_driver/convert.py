"""Message <-> core conversions of the driver node (the one place that knows both)."""
from __future__ import annotations

import array
import math
from types import SimpleNamespace

import numpy as np

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from std_msgs.msg import Header

from ctamd_interfaces.msg import ActuatorCommand, ActuatorState, ControllerState, EngineState, ValveEvent
from ctamd_interfaces.srv import PlanTrajectory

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
