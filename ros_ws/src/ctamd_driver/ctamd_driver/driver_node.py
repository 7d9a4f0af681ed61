"""The driver node: DriverCore, LockStepClient and PlanClient wired to ROS (``ros2 run ctamd_driver driver``).

Subscribes  engine/command (EngineCommand), engine/state (EngineState), actuator/state (ActuatorState)
Publishes   actuator/command (ActuatorCommand: the lock-step answer, sent from the state callback,
            never waiting on the planner), controller_state (every `controller_state_decimation`
            steps), valve_events (ValveEvent, one per transition), /diagnostics
Services    ~/reset_faults (std_srvs/Trigger), ~/enable (std_srvs/SetBool): /driver/...
Client      planner/plan_trajectory (PlanTrajectory; relative, so /planner/plan_trajectory at the root
            and it follows a namespace or remap), call_async from a wall-clock timer (PlanClient decides);
            an answer is checked (size cap, validation, resampling) on a worker thread, and the checked
            plan stored from the next plan tick, so a big answer never holds the lock-step callback

Wall-clock (steady) timers run the planner requests, the stale-state watchdog and the diagnostics,
so they keep running when simulated time stops.  Lock-step works from the step index and stamp of each
ActuatorState (the driver's time), never from /clock: the sim publishes /clock decimated (1 kHz), which
under ``use_sim_time`` only stamps /diagnostics.  engine/state and actuator/state are ``run_node``'s hot
subscriptions (ctamd_runtime.run.HotLane: taken without the executor, engine/state of a step first), and
engine/state and actuator/state are taken as raw CDR and read in place (convert.EngineReader, StateReader;
rclpy deserialises what does not match the driver's valve list), and the answer is one preallocated
ActuatorCommand's bytes refilled in place (convert.Commands; ctamd_runtime.cdr).  Parameters: ctamd_driver.parameters.SCHEMA.
"""
from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_srvs.srv import SetBool, Trigger

from ctamd_interfaces.msg import (ActuatorCommand, ActuatorState, ControllerState, EngineCommand, EngineState,
                                  ValveEvent)
from ctamd_interfaces.srv import PlanTrajectory
from ctamd_runtime.run import ENGINE_COMMAND_QOS, LOCKSTEP_QOS, declare_schema, run_node

from . import convert
from .config import DriverConfig
from .driver_core import DriverCore, EngineInput
from .lockstep import Action, LockStepClient, LoopTimer
from .parameters import SCHEMA, suite_of
from .answer_checks import AnswerChecks
from .plan_client import PlanClient

EVENTS_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=200,
                        durability=DurabilityPolicy.VOLATILE)
NO_ENGINE = EngineInput(0.0, 0.0, 0, None)


class DriverNode(Node):
    def __init__(self, **kw):
        super().__init__('driver', **kw)
        g = declare_schema(self, SCHEMA)
        self.suite = suite_of(g)
        self.cfg = DriverConfig.from_params(g)
        self.decim = g['controller_state_decimation']
        self.lockstep = LockStepClient(g['valve_names'], g['wait_for_subscribers'])
        self.plans = PlanClient(self.get_logger(), g['plan_method'], g['control_rate_hz'],
                                g['exhaust_gas_force_peak'], g['exhaust_gas_force_decay'], g['plans.max_samples'])
        self.checks = AnswerChecks(self.plans, convert.plan_answer)     # taken at the plan tick
        self.core: DriverCore | None = None
        self.wire: convert.StateReader | None = None
        if g['valve_names']:
            self._make_core(g['valve_names'])
        self.engine: EngineInput | None = None
        self.loop = LoopTimer(time.monotonic())
        self.events_out = dict(events=0, events_out_of_limits=0)
        self._stale_timeout = g['supervisor.stale_timeout_s']
        self._last_state_at: float | None = None        # monotonic time of the last actuator state

        self.pub_cmd = self.create_publisher(ActuatorCommand, 'actuator/command', LOCKSTEP_QOS)
        self.pub_cs = self.create_publisher(ControllerState, 'controller_state', LOCKSTEP_QOS)
        self.pub_ev = self.create_publisher(ValveEvent, 'valve_events', EVENTS_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.sub_state = self.create_subscription(ActuatorState, 'actuator/state', self._on_state_cdr, LOCKSTEP_QOS,
                                                  raw=True)
        self.engine_wire = convert.EngineReader()
        self.sub_engine = self.create_subscription(EngineState, 'engine/state', self._on_engine_cdr, LOCKSTEP_QOS,
                                                   raw=True)
        self.create_subscription(EngineCommand, 'engine/command', self._on_command, ENGINE_COMMAND_QOS)
        self.create_service(Trigger, '~/reset_faults', self._on_reset)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self.planner = self.create_client(PlanTrajectory, 'planner/plan_trajectory')
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(g['plan_request_period'], self._plan_tick, clock=steady)
        self.create_timer(g['stale_check_period'], self._stale_tick, clock=steady)
        self.create_timer(g['diagnostics_period'], self._diag_tick, clock=steady)
        n = len(g['valve_names'])
        self.get_logger().info(f'driver up: {g["control_rate_hz"]:g} Hz, model digest {self.suite.digest()}, learning '
                               f'{"on" if self.cfg.learning else "off"}, '
                               + (f'{n} valves' if n else 'valves from the first actuator state'))

    @property
    def stats(self) -> dict:
        return {**self.lockstep.stats, **self.events_out, **self.plans.stats}

    def _make_core(self, names):
        self.core = DriverCore(names, self.suite, self.cfg)
        self.commands = convert.Commands(names)
        self.wire = convert.StateReader(names)
        self.plans.attach(self.core)

    def _drain_log(self):
        if self.core is not None:
            for line in self.core.log:
                self.get_logger().warning(line)
            self.core.log.clear()
            self.core.supervisor.log.clear()

    # -- lock-step -----------------------------------------------------------------
    def _on_state_cdr(self, data: bytes):
        msg = self.wire.read(data) if self.wire is not None else None
        self._on_state(msg if msg is not None else deserialize_message(data, ActuatorState))

    def _on_state(self, msg: ActuatorState):
        t_cb, now = time.perf_counter(), time.monotonic()
        # The hot lane hands over states that waited while the process was stopped before the
        # stale timer's turn: a gap longer than its timeout is checked first, as the timer would.
        if self._last_state_at is not None and now - self._last_state_at > self._stale_timeout:
            self._stale_tick()
        self._last_state_at = now
        ls = self.lockstep
        act = ls.on_state(msg.step, msg.valve_names, convert.state_sizes(msg), self.pub_cmd.get_subscription_count)
        if self.core is None and ls.valve_names:
            self._make_core(ls.valve_names)
        if act is Action.REJECT:
            self.get_logger().error(f'actuator state {msg.step} rejected: valve list/array sizes do not match '
                                    f'the {self.core.n} valves; answering 0 V', throttle_duration_sec=2.0)
            # with its valve names: a sim with other valves refuses it (an empty list would be its own order)
            self._send(cmd := convert.command(msg.step, ls.valve_names, np.zeros(self.core.n), msg.header))
            ls.answered(cmd)
        elif act is Action.RESEND:
            self._send(ls.last_command)
        elif act is Action.STEP:
            core = self.core
            v = core.step(convert.measurement(msg, core.n), self.engine or NO_ENGINE, now=now)
            self._answer(msg, v)
            for e in core.pop_events():        # after the answer: events, controller state, logs
                self._publish_event(e)
            if self.decim > 0 and msg.step % self.decim == 0 and core.state:
                self.pub_cs.publish(convert.controller_state(core.controller_state(), msg.header.stamp, msg.step,
                                                             ls.valve_names))
            if core.log:
                self._drain_log()
            self.loop.add(time.perf_counter() - t_cb)

    def _send(self, cmd):
        self.lockstep.published()
        self.pub_cmd.publish(cmd)

    def _answer(self, state_msg, v):
        self._send(cmd := self.commands.answer(state_msg.step, state_msg.header, v))
        self.lockstep.answered(cmd)

    def _publish_event(self, e):
        self.pub_ev.publish(convert.valve_event(e))
        self.events_out['events'] += 1
        if not e.within_limits:           # logged by the core, throttled
            self.events_out['events_out_of_limits'] += 1

    def _on_engine_cdr(self, data: bytes):
        msg = self.engine_wire.read(data)
        self._on_engine(msg if msg is not None else deserialize_message(data, EngineState))

    def _on_engine(self, msg: EngineState):
        eng = convert.engine_input(msg)
        if eng is None:
            self.get_logger().warning(f'engine state {msg.step} with NaN/negative fields ignored',
                                      throttle_duration_sec=2.0)
        else:
            self.engine = eng

    def _on_command(self, msg: EngineCommand):
        if not self.plans.command_speed(msg.speed_rpm):
            self._drain_log()

    # -- services --------------------------------------------------------------------
    def _on_reset(self, req, resp):
        if self.core is None:
            resp.success, resp.message = True, 'no valves yet'
        else:
            ok, resp.message = self.core.reset_faults()
            resp.success = bool(ok)
            self.get_logger().info(f'reset_faults: {resp.message}')
        return resp

    def _on_enable(self, req, resp):
        if self.core is None:         # the core, made with the first valves, starts so
            self.cfg = dataclasses.replace(self.cfg, start_enabled=bool(req.data))
            resp.success, resp.message = True, f'{"enabled" if req.data else "disabled"} (no valves yet)'
        else:
            resp.success, resp.message = True, self.core.set_enabled(bool(req.data))
            self.get_logger().info(f'enable {req.data}: {resp.message}')
        return resp

    # -- planner, watchdog, diagnostics (wall clock) -----------------------------------------
    def _plan_tick(self):
        self.checks.accept_ready(after=self._drain_log)
        for r in self.plans.tick(time.monotonic(), self.planner.service_is_ready()):
            fut = self.planner.call_async(convert.plan_request(r))
            fut.add_done_callback(lambda f, r=r: self.checks.on_done(f, r))

    def _stale_tick(self):
        if self.core is not None and self.core.check_stale(time.monotonic()):
            self._drain_log()
            # best effort for a free-running plant: a zero command on the last step seen
            self._send(convert.command(self.lockstep.stale_step, self.lockstep.valve_names,
                                       self.core.zero_command()))

    def _diag_tick(self):
        loop = self.loop.period(time.monotonic())
        self.pub_diag.publish(convert.diagnostics(self.get_clock().now().to_msg(), self.get_name(), self.core, loop,
                                                  self.plans.planner_available, self.stats))


def _on_stop(node: DriverNode):
    # no new plan checks; one running finishes on its own (it only reads the answer)
    node.checks.shutdown()


def _final_counters(node: DriverNode):
    if node.core is not None:           # the summaries of throttled lines still pending
        node.core.flush_log()
        node._drain_log()
    # the last /diagnostics may be up to a period old
    print('[driver] final: ' + ' '.join(f'{k}={v}' for k, v in node.stats.items()), flush=True)


def main(args=None):
    return run_node(DriverNode, name='driver', args=args, config_errors=(ValueError,), on_stop=_on_stop,
                    on_exit=_final_counters, hot=lambda node: [node.sub_engine, node.sub_state])


if __name__ == '__main__':
    sys.exit(main())
