"""The composed engine node: ComposedEngine (DriverCore + EngineSim in one loop) wired to ROS
(``ros2 run ctamd_bringup composed --ros-args --params-file engine.yaml``, node name ``composed``).

Publishes   /clock (``sim.clock.rate_hz`` times per simulated second, the sim's rule), engine/state, joint_states (the sim's decimations),
            actuator/state and actuator/command (every ``actuator_every`` steps: the in-memory
            interface, for the bag), controller_state (the driver's decimation), valve_events,
            /diagnostics (the driver's and the plant's status) — the separate nodes' topics, types and QoS
Subscribes  engine/command (EngineCommand: the sim's crank and the driver, each with its own check)
Services    ~/reset_faults, ~/enable (the driver's), ~/set_fault (the sim's): /composed/...
Client      planner/plan_trajectory, as the driver node asks it (ctamd_driver's PlanClient: requests
            from a wall-clock timer, answers checked on a worker thread, accepted on the executor)

The loop runs in slices of ``slice_steps`` as fast as the machine allows: a guard condition
re-triggers itself after each slice, so speed commands, plans, service calls and timers are
taken between slices, on the one executor thread (no lock, no wait on DDS per step; after each
slice it waits until every subscriber has acknowledged the slice's messages, so a slower recorder
slows time down instead of losing messages).  Time
starts once ``wait_for_subscribers`` listen to each reliable output and the planner is there (or ``planner_wait_s`` has
passed); ``hold_for_plans`` says when it stands for a plan request in flight.

Parameters: :data:`ctamd_bringup.composed_params.COMPOSED`, the driver's and the sim's own under
``driver.`` and ``sim.``; the engine YAML's ``driver:`` and ``sim:`` sections apply as they do to
the separate nodes (a ``composed:`` section or ``-p driver.x:=...`` wins over them).
"""
from __future__ import annotations

import dataclasses
import sys
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from ctamd_driver import convert as drv
from ctamd_driver.config import DriverConfig
from ctamd_driver.driver_core import DriverCore
from ctamd_driver.driver_node import EVENTS_QOS
from ctamd_driver.parameters import suite_of
from ctamd_driver.answer_checks import AnswerChecks
from ctamd_driver.plan_client import PlanClient
from ctamd_interfaces.msg import ActuatorCommand, ActuatorState, ControllerState, EngineCommand, EngineState, ValveEvent
from ctamd_interfaces.srv import PlanTrajectory, SetFault
from ctamd_model import ParameterError
from ctamd_runtime.run import ENGINE_COMMAND_QOS, LOCKSTEP_QOS, declare_schema, run_node, watch_schema
from ctamd_sim import config as simcfg
from ctamd_sim.clock import clock_every
from ctamd_sim import convert as simc
from ctamd_sim.engine_sim import EngineSim
from ctamd_sim.sim_node import VIEWER_QOS

from .composed import ComposedEngine, Every

ACK_TIMEOUT = Duration(seconds=2.0)     # per slice, for a subscriber's acknowledgement
from .composed_params import COMPOSED, COMPOSED_LIVE, DRIVER, SIM, from_params_files, params_files, sub_config


class ComposedNode(Node):
    def __init__(self, argv=None):
        super().__init__('composed')
        if self.get_parameter('use_sim_time').value:      # it is the clock (as the sim node)
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
            self.get_logger().info('use_sim_time ignored: the composed engine publishes /clock itself')
        # the engine YAML's driver: and sim: sections, below what rcl gives this node itself
        for name, value in from_params_files(params_files(argv)).items():
            self._parameter_overrides.setdefault(name, Parameter(name, value=value))
        g = self.cfg = declare_schema(self, COMPOSED)
        d, s = sub_config(g, DRIVER, 'driver'), sub_config(g, SIM, 'sim')
        sim = EngineSim({k: s[k] for k in simcfg.BY_NAME}, suite_of(g))
        core = DriverCore(sim.valve_names, sim.suite, DriverConfig.from_params(d))
        every = Every(actuator=g['actuator_every'], engine=s['engine_state_every'], joints=s['joint_states_every'],
                      controller=d['controller_state_decimation'], clock=clock_every(sim.dt, s['clock.rate_hz']))
        self.engine = eng = ComposedEngine(core, sim, every, max_speed_rpm=s['max_speed_rpm'],
                                           compiled=g['compiled_loop'])
        self.names = list(sim.valve_names)
        self.plans = PlanClient(self.get_logger(), d['plan_method'], d['control_rate_hz'],
                                d['exhaust_gas_force_peak'], d['exhaust_gas_force_decay'], d['plans.max_samples'])
        self.plans.attach(core)
        self.checks = AnswerChecks(self.plans, drv.plan_answer, wake=lambda: self._accept.trigger())
        self.sim_msgs = simc.StateMessages(sim.valve_names, eng.dt_ns, sim.params)
        self.started = self._waiting = False
        self.t_up = time.monotonic()
        self._rate = (time.monotonic(), 0)

        self.pub_clock = self.create_publisher(ClockMsg, '/clock', LOCKSTEP_QOS)
        self.pub_engine = self.create_publisher(EngineState, 'engine/state', LOCKSTEP_QOS)
        self.pub_state = self.create_publisher(ActuatorState, 'actuator/state', LOCKSTEP_QOS)
        self.pub_cmd = self.create_publisher(ActuatorCommand, 'actuator/command', LOCKSTEP_QOS)
        self.pub_cs = self.create_publisher(ControllerState, 'controller_state', LOCKSTEP_QOS)
        self.pub_ev = self.create_publisher(ValveEvent, 'valve_events', EVENTS_QOS)
        self.pub_joint = self.create_publisher(JointState, 'joint_states', VIEWER_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._recorded = [self.pub_engine, self.pub_ev] + ([self.pub_state, self.pub_cmd] if every.actuator else []) \
            + ([self.pub_cs] if every.controller else [])
        self.create_subscription(EngineCommand, 'engine/command', self._on_command, ENGINE_COMMAND_QOS)
        self.create_service(Trigger, '~/reset_faults', self._on_reset)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self.create_service(SetFault, '~/set_fault', self._on_set_fault)
        self.planner = self.create_client(PlanTrajectory, 'planner/plan_trajectory')
        watch_schema(self, COMPOSED, self._on_live)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(d['plan_request_period'], self._plan_tick, clock=steady)
        self.create_timer(d['diagnostics_period'], self._diag_tick, clock=steady)
        self._starter = self.create_timer(0.01, self._start_tick, clock=steady)
        self._loop = self.create_guard_condition(self._slice)
        self._accept = self.create_guard_condition(self._accept_checked)    # a checked plan, from the worker
        self.get_logger().info(f'composed engine: {sim.n_valves} valves, dt {sim.dt * 1e6:g} µs, model digest '
                               f'{sim.suite.digest()}; waiting for {g["wait_for_subscribers"]} subscriber(s) and '
                               'the planner')

    # -- the loop ---------------------------------------------------------------------
    def _start_tick(self):
        g = self.cfg
        # every reliable output: a recorder matches its topics one by one, and none may miss step 0
        if min(p.get_subscription_count() for p in self._recorded) < g['wait_for_subscribers']:
            return
        if not self.planner.service_is_ready() and time.monotonic() - self.t_up < g['planner_wait_s']:
            return
        self.started = True
        self._starter.cancel()
        self.get_logger().info('time runs')
        self._loop.trigger()

    def _slice(self):
        eng, g = self.engine, self.cfg
        if eng.step_index == 1:          # the first plan requests, made as the driver makes them after step 0
            self._plan_tick()
        if eng.waiting_for_plans(bool(self.planner.service_is_ready()), g['hold_for_plans']):
            self._waiting = True         # the accepted plan (or the plan tick) triggers the loop again
            return
        n = 1 if eng.step_index == 0 else g['slice_steps']
        sl = eng.advance(n, now=time.monotonic())
        for rec in sl.steps:
            self._publish(rec)
        for line in sl.log:
            self.get_logger().warning(line)
        self._acked()
        self._loop.trigger()

    def _acked(self):
        # Once per slice (not per step): every subscriber has this slice, so a slower reader (the
        # recorder) makes time wait instead of the writers' 2000-message history overwriting what it has
        # not received yet.
        for p in self._recorded:
            if not p.wait_for_all_acked(ACK_TIMEOUT):
                self.get_logger().warning(f'{p.topic_name}: a subscriber has not acknowledged the last slice '
                                          f'within {ACK_TIMEOUT.nanoseconds * 1e-9:g} s; going on',
                                          throttle_duration_sec=10.0)

    def _publish(self, rec):
        m, k, msgs = rec.measurement, rec.step, self.sim_msgs
        if rec.engine:
            self.pub_engine.publish(msgs.engine_state(m))
        if rec.clock:
            self.pub_clock.publish(msgs.clock(k))
        if rec.actuator:
            st = msgs.actuator_state(m, False)
            self.pub_state.publish(st)
            self.pub_cmd.publish(drv.command(k, self.names, rec.voltage, st.header))
        for e in rec.events:
            self.pub_ev.publish(drv.valve_event(e))
        if rec.controller is not None:
            self.pub_cs.publish(drv.controller_state(rec.controller, simc.stamp(k * self.engine.dt_ns), k,
                                                     self.names))
        if rec.joints:
            self.pub_joint.publish(msgs.joint_state(m))

    def _on_live(self, name, value):
        self.engine.every = dataclasses.replace(self.engine.every, **{COMPOSED_LIVE[name]: value})

    # -- the slower interfaces ----------------------------------------------------------
    def _on_command(self, msg: EngineCommand):
        why = self.engine.command_speed(msg.speed_rpm)
        if why:
            self.get_logger().warning(f'rejected engine/command: {why}', throttle_duration_sec=2.0)
        self.plans.command_speed(msg.speed_rpm)
        self._drain_log()
        if self.started and self.engine.step_index > 0:
            self._plan_tick()            # ask for the new speed's plans now, not up to a tick later

    def _drain_log(self):
        core = self.engine.driver
        for line in core.log:
            self.get_logger().warning(line)
        core.log.clear()
        core.supervisor.log.clear()

    def _on_reset(self, req, resp):
        ok, resp.message = self.engine.driver.reset_faults()
        resp.success = bool(ok)
        self.get_logger().info(f'reset_faults: {resp.message}')
        return resp

    def _on_enable(self, req, resp):
        resp.success, resp.message = True, self.engine.driver.set_enabled(bool(req.data))
        self.get_logger().info(f'enable {req.data}: {resp.message}')
        return resp

    def _on_set_fault(self, req, resp):
        resp.success, resp.message = self.engine.set_fault(req.valve_name, req.fault)
        self.get_logger().info(f'set_fault: {resp.message} at step {self.engine.step_index}')
        return resp

    # -- planner (as the driver node), diagnostics (wall clock) -------------------------------
    def _plan_tick(self):
        self._accept_checked()
        for r in self.plans.tick(time.monotonic(), self.planner.service_is_ready()):
            fut = self.planner.call_async(drv.plan_request(r))
            fut.add_done_callback(lambda f, r=r: self.checks.on_done(f, r))
        self._resume()

    def _accept_checked(self):
        self.checks.accept_ready(after=self._drain_log)
        self._resume()

    def _resume(self):
        if self._waiting:
            self._waiting = False
            self._loop.trigger()


    def _diag_tick(self):
        eng = self.engine
        now, k = time.monotonic(), eng.step_index
        t0, k0 = self._rate
        rate = (k - k0) / max(now - t0, 1e-9)
        self._rate = (now, k)
        loop = {'loop_rate_hz': f'{rate:.1f}', 'real_time_factor': f'{rate * eng.sim.dt:.4f}'}
        a = drv.diagnostics(self.get_clock().now().to_msg(), self.get_name(), eng.driver, loop,
                            self.plans.planner_available, {**eng.counters, **self.plans.stats})
        b = simc.diagnostics(eng.sim, eng, rate, eng.dt_ns)
        self.pub_diag.publish(DiagnosticArray(header=b.header, status=list(a.status) + list(b.status)))


def _on_stop(node: ComposedNode):
    node.checks.shutdown()


def _final_counters(node: ComposedNode):
    node.engine.driver.flush_log()
    node._drain_log()
    print(f'[composed] final: {node.engine.summary()} '
          + ' '.join(f'{k}={v}' for k, v in node.plans.stats.items()), flush=True)


def main(args=None):
    argv = sys.argv if args is None else args
    return run_node(lambda: ComposedNode(argv), name='composed', args=args, config_errors=(ParameterError,),
                    on_stop=_on_stop, on_exit=_final_counters)


if __name__ == '__main__':
    sys.exit(main())
