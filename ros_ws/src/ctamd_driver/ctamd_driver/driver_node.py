"""The driver node: wires DriverCore to topics, services and parameters (thin).

    ros2 run ctamd_driver driver_node --ros-args --params-file engine.yaml

Subscribes  engine/command (EngineCommand), engine/state (EngineState),
            actuator/state (ActuatorState)
Publishes   actuator/command (ActuatorCommand — the lock-step answer, sent from
            inside the state callback, never waiting on the planner),
            controller_state (ControllerState, every `controller_state_decimation`
            steps), valve_events (ValveEvent, one per transition),
            /diagnostics (loop rate, lock-step gaps, fault status, counters)
Services    reset_faults (std_srvs/Trigger), enable (std_srvs/SetBool)
Client      plan_trajectory (PlanTrajectory), asynchronous: call_async + done
            callback from a wall-clock timer; re-requested on engine-speed
            changes beyond the deadband; retried with backoff when the planner
            errs or is away, and resumed when it comes back.

Wall-clock (steady) timers run the planner requests, the stale-state watchdog
and the diagnostics, so they keep running when simulated time stops.
Parameters: ctamd_driver.parameters.SCHEMA, declared with descriptors (type,
range, read-only); the model comes from ``model_file`` (a ctamd_model YAML or a
ROS params file with a ``/**`` ``model`` section; '' = ctamd_model defaults)
with the ``model.*`` overrides.
"""
from __future__ import annotations

import array
import dataclasses
import math
import time
from types import SimpleNamespace

import numpy as np
import sys

from builtin_interfaces.msg import Time as TimeMsg
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import SetBool, Trigger

from ctamd_interfaces.msg import (ActuatorCommand, ActuatorState, ControllerState, EngineCommand, EngineState,
                                  ValveEvent)
from ctamd_interfaces.srv import PlanTrajectory
from ctamd_runtime.run import declare_schema, run_node

from .config import DriverConfig
from .driver_core import DriverCore, EngineInput
from .parameters import SCHEMA, suite_of
from .plans import Plan, PlanError

# One command is in flight at a time, but a recorder may lag: a reliable
# writer drops what its history no longer holds, so keep 2000 steps.
LOCKSTEP_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=2000,
                          durability=DurabilityPolicy.VOLATILE)
EVENTS_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=200,
                        durability=DurabilityPolicy.VOLATILE)

def _stamp(t: float) -> TimeMsg:
    sec = int(math.floor(t))
    return TimeMsg(sec=sec, nanosec=min(int(round((t - sec) * 1e9)), 999_999_999))


def _t(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def _arr(v) -> array.array:
    return array.array('d', np.ascontiguousarray(v, dtype=float).tobytes())


def _per_valve(a, n, dtype, fill):
    """An optional per-valve field: as an array if it has n entries, else n × fill."""
    return np.asarray(a, dtype=dtype) if len(a) == n else np.full(n, fill, dtype=dtype)


class DriverNode(Node):
    def __init__(self, **kw):
        super().__init__('driver', **kw)
        if 'use_sim_time' not in getattr(self, '_parameter_overrides', {}):
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, True)])
        g = declare_schema(self, SCHEMA)
        self.suite = suite_of(g)
        self.cfg = DriverConfig.from_params(g)
        rate = g['control_rate_hz']
        self.rate = rate
        self.plan_method = g['plan_method']
        self.wait_subs = g['wait_for_subscribers']
        self.gas_peak = g['exhaust_gas_force_peak']
        self.gas_decay = g['exhaust_gas_force_decay']
        self.decim = g['controller_state_decimation']
        names = g['valve_names']
        self.core: DriverCore | None = None
        if names:
            self._make_core(names)
        self.engine: EngineInput | None = None
        self._pending_cmd = None
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.stats = dict(commands_published=0, states=0, rejected_states=0, step_gaps=0, duplicate_states=0, old_states=0, commands=0,
                          events=0, events_out_of_limits=0, plan_requests=0, plans_accepted=0, plan_errors=0)
        self._last_cmd = None
        self.last_step = None
        self._rate_t0, self._rate_n, self.loop_rate = time.monotonic(), 0, 0.0
        self._cb_time_max = 0.0
        self._cb_time_sum = 0.0

        self.pub_cmd = self.create_publisher(ActuatorCommand, 'actuator/command', LOCKSTEP_QOS)
        self.pub_cs = self.create_publisher(ControllerState, 'controller_state', LOCKSTEP_QOS)
        self.pub_ev = self.create_publisher(ValveEvent, 'valve_events', EVENTS_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(ActuatorState, 'actuator/state', self._on_state, LOCKSTEP_QOS)
        self.create_subscription(EngineState, 'engine/state', self._on_engine, LOCKSTEP_QOS)
        self.create_subscription(EngineCommand, 'engine/command', self._on_command, 10)
        self.create_service(Trigger, 'reset_faults', self._on_reset)
        self.create_service(SetBool, 'enable', self._on_enable)
        self.planner = self.create_client(PlanTrajectory, 'plan_trajectory')
        self.create_timer(g['plan_request_period'], self._plan_tick, clock=self.steady)
        self.create_timer(g['stale_check_period'], self._stale_tick, clock=self.steady)
        self.create_timer(g['diagnostics_period'], self._diag_tick, clock=self.steady)
        self._planner_was_ready = None
        self.get_logger().info(f'driver up: {rate:g} Hz, model digest {self.suite.digest()}, '
                               f'learning {"on" if self.cfg.learning else "off"}'
                               + (f', {len(names)} valves' if names else ', valves from the first actuator state'))

    def _make_core(self, names):
        self.core = DriverCore(names, self.suite, self.cfg)
        self.names = list(names)

    def _drain_log(self):
        core = self.core
        if core is None:
            return
        for line in core.log:
            self.get_logger().warning(line)
        core.log.clear()
        core.supervisor.log.clear()

    # -- lock-step -----------------------------------------------------------------
    def _on_state(self, msg: ActuatorState):
        t_cb = time.perf_counter()
        now = time.monotonic()
        self.stats['states'] += 1
        n = len(msg.valve_names)
        if self.core is None:
            if n == 0:
                self.stats['rejected_states'] += 1
                return
            self._make_core(list(msg.valve_names))
        core = self.core
        arrays = (msg.theta_m, msg.current, msg.voltage, msg.seated, msg.at_stop)
        if list(msg.valve_names) != self.names or any(len(a) != core.n for a in arrays):
            self.stats['rejected_states'] += 1
            self.get_logger().error(f'actuator state {msg.step} rejected: valve list/array sizes do not match '
                                    f'the {core.n} valves; answering 0 V', throttle_duration_sec=2.0)
            self._publish_cmd(msg, np.zeros(core.n))
            return
        if self.last_step is None and self.pub_cmd.get_subscription_count() < self.wait_subs:
            return  # not yet: the sim re-publishes this state until it is answered
        if self.last_step is not None and msg.step <= self.last_step:
            # a re-published state (the sim re-sends state k while it waits for command k): answer it
            # again with the command already computed for k — never run the control step twice
            if msg.step == self.last_step and self._last_cmd is not None:
                self.stats['duplicate_states'] += 1
                self._send(self._last_cmd)
            else:
                self.stats['old_states'] += 1
            return
        if self.last_step is not None and msg.step != self.last_step + 1:
            self.stats['step_gaps'] += 1
        self.last_step = msg.step
        nv = core.n
        m = SimpleNamespace(step=int(msg.step), time=_t(msg.header.stamp),
                            theta_m=np.asarray(msg.theta_m, dtype=float), current=np.asarray(msg.current, dtype=float),
                            voltage=np.asarray(msg.voltage, dtype=float),
                            seated=np.asarray(msg.seated, dtype=bool), at_stop=np.asarray(msg.at_stop, dtype=bool),
                            fault=_per_valve(msg.fault, nv, int, 0),
                            last_impact_velocity=_per_valve(msg.last_impact_velocity, nv, float, np.nan),
                            impact_count=_per_valve(msg.impact_count, nv, np.int64, 0))
        eng = self.engine if self.engine is not None else EngineInput(0.0, 0.0, 0, None)
        v = core.step(m, eng, now=now)
        self._publish_cmd(msg, v)
        # after the answer: events, controller state, logs
        for e in core.pop_events():
            self._publish_event(e)
        if self.decim > 0 and msg.step % self.decim == 0:
            self._publish_cs(msg)
        if core.log:
            self._drain_log()
        self._rate_n += 1
        dt_cb = time.perf_counter() - t_cb
        self._cb_time_max = max(self._cb_time_max, dt_cb)
        self._cb_time_sum += dt_cb

    def _send(self, cmd):
        self.stats['commands_published'] += 1
        self.pub_cmd.publish(cmd)

    def _publish_cmd(self, state_msg, v):
        cmd = ActuatorCommand()
        cmd.header.stamp = state_msg.header.stamp
        cmd.header.frame_id = state_msg.header.frame_id
        cmd.step = state_msg.step
        cmd.valve_names = self.names
        cmd.voltage = _arr(v)
        self._send(cmd)
        self._last_cmd = cmd
        self.stats['commands'] += 1

    def _publish_event(self, e):
        ev = ValveEvent()
        ev.header.stamp = _stamp(e.t_end)
        ev.start = _stamp(e.t_start)
        ev.valve_name, ev.valve_kind, ev.direction = e.valve_name, e.valve_kind, e.direction
        ev.method = e.method
        ev.engine_cycle = int(e.engine_cycle)
        ev.engine_speed_rpm = float(e.engine_speed_rpm)
        ev.crank_angle_start_deg = float(e.crank_angle_start_deg)
        ev.t_5_95 = float(e.t_5_95)
        ev.t_5_95_limit = float(e.t_5_95_limit)
        ev.landing_velocity = float(e.landing_velocity)
        ev.landing_velocity_limit = float(e.landing_velocity_limit)
        ev.ohmic_loss = float(e.ohmic_loss)
        ev.planned_ohmic_loss = float(e.planned_ohmic_loss)
        ev.supply_energy = float(e.supply_energy)
        ev.max_tracking_error = float(e.max_tracking_error)
        ev.t_5_95_ok, ev.landing_ok, ev.within_limits = bool(e.t_5_95_ok), bool(e.landing_ok), bool(e.within_limits)
        self.pub_ev.publish(ev)
        self.stats['events'] += 1
        if not e.within_limits:
            self.stats['events_out_of_limits'] += 1
            self.get_logger().warning(f'{e.valve_name} {e.direction}: outside the limits (5-95 {e.t_5_95 * 1e3:.3f} '
                                      f'ms, landing {e.landing_velocity:.3f} m/s) {e.note}')

    def _publish_cs(self, state_msg):
        s = self.core.controller_state()
        if not s:
            return
        cs = ControllerState()
        cs.header.stamp = state_msg.header.stamp
        cs.step = state_msg.step
        cs.valve_names = self.names
        for k in ('reference_lift', 'feedback_lift', 'error_lift', 'reference_velocity', 'feedback_velocity',
                  'reference_current', 'feedback_current', 'output_voltage'):
            setattr(cs, k, _arr(s[k]))
        cs.mode = array.array('B', s['mode'].astype(np.uint8).tobytes())
        self.pub_cs.publish(cs)

    def _on_engine(self, msg: EngineState):
        if not (math.isfinite(msg.crank_angle_deg) and math.isfinite(msg.speed_rpm)) or msg.speed_rpm < 0:
            self.get_logger().warning(f'engine state {msg.step} with NaN/negative fields ignored',
                                      throttle_duration_sec=2.0)
            return
        self.engine = EngineInput(float(msg.crank_angle_deg), float(msg.speed_rpm), int(msg.cycle), int(msg.step))

    def _on_command(self, msg: EngineCommand):
        if self.core is None:
            self._pending_cmd = msg.speed_rpm     # applied once the valves are known
            return
        if not self.core.set_speed_command(msg.speed_rpm):
            self._drain_log()

    # -- services --------------------------------------------------------------------
    def _on_reset(self, req, resp):
        if self.core is None:
            resp.success, resp.message = True, 'no valves yet'
            return resp
        ok, msg = self.core.reset_faults()
        resp.success, resp.message = bool(ok), msg
        self.get_logger().info(f'reset_faults: {msg}')
        return resp

    def _on_enable(self, req, resp):
        if self.core is None:
            self.cfg = dataclasses.replace(self.cfg, start_enabled=bool(req.data))
            resp.success, resp.message = True, f'{"enabled" if req.data else "disabled"} (no valves yet)'
            return resp
        resp.message = self.core.set_enabled(bool(req.data))
        resp.success = True
        self.get_logger().info(f'enable {req.data}: {resp.message}')
        return resp

    # -- planner ---------------------------------------------------------------------
    def _plan_tick(self):
        core = self.core
        if core is None:
            return
        pend = self._pending_cmd
        if pend is not None:
            self._pending_cmd = None
            core.set_speed_command(pend)
        ready = self.planner.service_is_ready()
        if ready != self._planner_was_ready:
            self.get_logger().info('planner available' if ready else 'planner not available: keeping cached plans')
            self._planner_was_ready = ready
        for kind, direction, rpm in core.plan_requests(time.monotonic(), ready):
            req = PlanTrajectory.Request()
            req.engine_speed_rpm = float(rpm)
            req.valve_kind, req.direction = kind, direction
            req.method = self.plan_method
            req.sample_rate_hz = float(self.rate)
            if kind == 'exhaust' and direction == 'open' and self.gas_peak > 0:
                req.gas_force_peak = self.gas_peak
                req.gas_force_decay = self.gas_decay
            fut = self.planner.call_async(req)
            fut.add_done_callback(lambda f, k=kind, d=direction, r=rpm: self._on_plan(f, k, d, r))
            self.stats['plan_requests'] += 1

    def _on_plan(self, fut, kind, direction, rpm):
        core = self.core
        now = time.monotonic()
        try:
            resp = fut.result()
        except Exception as e:  # noqa: BLE001 - a failed call must never take the node down
            self.stats['plan_errors'] += 1
            core.policy.answered(kind, direction, rpm, False, now)
            self.get_logger().error(f'plan request {kind}/{direction} @ {rpm:g} rpm failed: {e}')
            return
        if resp is None or resp.code != PlanTrajectory.Response.SUCCESS:
            self.stats['plan_errors'] += 1
            core.policy.answered(kind, direction, rpm, False, now)
            code = None if resp is None else resp.code
            self.get_logger().error(f'planner answered {kind}/{direction} @ {rpm:g} rpm with code {code}: '
                                    f'{"" if resp is None else resp.message}', throttle_duration_sec=5.0)
            return
        tr = resp.trajectory
        try:
            plan = Plan.from_arrays(tr.valve_kind or kind, tr.direction or direction, tr.engine_speed_rpm or rpm,
                                    tr.time, tr.theta_m, tr.omega_m, tr.alpha_m, tr.lift, tr.current, tr.voltage,
                                    method=tr.method, topology=tr.topology, params_digest=tr.params_digest,
                                    ohmic_loss=float(tr.metrics.ohmic_loss) if math.isfinite(tr.metrics.ohmic_loss)
                                    and tr.metrics.ohmic_loss > 0 else float('nan'))
            if (plan.valve_kind, plan.direction) != (kind, direction):
                raise PlanError(f'asked for {kind}/{direction}, got {plan.valve_kind}/{plan.direction}')
            core.add_plan(plan)
        except (PlanError, ValueError) as e:
            self.stats['plan_errors'] += 1
            core.policy.answered(kind, direction, rpm, False, now)
            self.get_logger().error(f'plan {kind}/{direction} @ {rpm:g} rpm rejected: {e}')
            self._drain_log()
            return
        core.policy.answered(kind, direction, rpm, True, now)
        self.stats['plans_accepted'] += 1
        self.get_logger().info(f'plan {kind}/{direction} @ {plan.engine_speed_rpm:g} rpm accepted: 5-95 '
                               f'{plan.t_5_95 * 1e3:.3f} ms, loss {plan.ohmic_loss:.3f} J'
                               f'{" (cached)" if resp.from_cache else ""}')

    # -- watchdog, diagnostics -------------------------------------------------------
    def _stale_tick(self):
        core = self.core
        if core is None:
            return
        if core.check_stale(time.monotonic()):
            self._drain_log()
            # best effort for a free-running plant: a zero command on the last step seen
            cmd = ActuatorCommand()
            cmd.step = int(self.last_step or 0)
            cmd.valve_names = self.names
            cmd.voltage = _arr(core.zero_command())
            self._send(cmd)

    def _diag_tick(self):
        now = time.monotonic()
        dt = now - self._rate_t0
        self.loop_rate = self._rate_n / dt if dt > 0 else 0.0
        self._rate_t0, self._rate_n = now, 0
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus()
        st.name = f'{self.get_name()}: valve driver'
        st.hardware_id = 'ctamd'
        core = self.core
        if core is None:
            st.level, st.message = DiagnosticStatus.WARN, 'waiting for the first actuator state'
        else:
            summary = core.supervisor.summary()
            faulted = bool(core.supervisor.faulted().any())
            st.level = DiagnosticStatus.ERROR if faulted else DiagnosticStatus.OK
            st.message = f'faults: {summary}' if faulted else 'OK'
            if not faulted and core.counters['no_covering_plan_steps'] and not any(
                    core.store.can_open(k, core._engine.speed_rpm if core._engine else 0.0) for k in set(core.kinds)):
                st.level, st.message = DiagnosticStatus.WARN, 'no covering plan: valves held closed'
            status = core.status()
            n_cb = max(int(round(self.loop_rate * dt)), 1)
            vals = {'loop_rate_hz': f'{self.loop_rate:.1f}', 'max_callback_ms': f'{self._cb_time_max * 1e3:.3f}',
                    'mean_callback_ms': f'{self._cb_time_sum / n_cb * 1e3:.3f}',
                    'faults': summary, 'enabled': str(core.enabled),
                    'planner_available': str(bool(self._planner_was_ready)),
                    'plans': str(status['plans'])}
            vals.update({k: str(v) for k, v in self.stats.items()})
            vals.update({f'core.{k}': str(v) for k, v in core.counters.items()})
            for name, info in status['per_valve'].items():
                vals[f'valve.{name}'] = f"{','.join(info['faults'])} ({info['position']})"
            st.values = [KeyValue(key=k, value=v) for k, v in vals.items()]
        self._cb_time_max = 0.0
        self._cb_time_sum = 0.0
        arr.status = [st]
        self.pub_diag.publish(arr)


def _final_counters(node: DriverNode):
    # the last /diagnostics may be up to a period old
    print('[driver_node] final: ' + ' '.join(f'{k}={v}' for k, v in node.stats.items()), flush=True)


def main(args=None):
    return run_node(DriverNode, name='driver', args=args, config_errors=(ValueError,), on_exit=_final_counters)

if __name__ == '__main__':
    sys.exit(main())
