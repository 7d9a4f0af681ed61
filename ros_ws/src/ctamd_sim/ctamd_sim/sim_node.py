"""The sim node (``ros2 run ctamd_sim sim``, node name ``sim``): the ROS 2 wiring of :class:`ctamd_sim.EngineSim`.

The lock-step protocol is :class:`ctamd_sim.lockstep.LockStepServer`, the messages
are built by :mod:`ctamd_sim.convert`; this node declares the parameters, creates
the endpoints and forwards to them.

QoS: actuator/state, actuator/command, engine/state and /clock are reliable and
volatile (LOCKSTEP_QOS): a lost lock-step message would stall the loop until
the re-publish, and a late joiner must not receive stale steps.  /clock goes
out every ``clock_every`` steps (``clock.rate_hz``, :mod:`ctamd_sim.clock`).
In lock_step mode engine/command and actuator/command are hot subscriptions of
``run_node`` (taken without the executor, in that order, ctamd_runtime.run.HotLane;
free_run keeps the executor for its fast timer).  The step-rate messages go out and come
in as CDR bytes refilled or read in place (ctamd_runtime.cdr: rclpy's
per-field conversion was most of the node's own time per step); a command of
another layout (with valve names, another size) is deserialised by rclpy.  joint_states
is best effort (viewers only); /diagnostics the default (reliable, depth 10).
Timers use a steady clock, so ``use_sim_time`` set on this node (e.g. by a
shared ``/**`` params file) cannot stall its own watchdog.
"""
from __future__ import annotations

import sys
import time

from ctamd_interfaces.msg import ActuatorCommand, ActuatorState, EngineCommand, EngineState
from ctamd_interfaces.srv import SetFault
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from ctamd_model import ParameterError, SuiteParams
from ctamd_runtime.run import ENGINE_COMMAND_QOS, LOCKSTEP_QOS, declare_schema, run_node, watch_schema
from ctamd_runtime.schema import model_overrides

from . import config as simcfg
from . import convert
from .clock import clock_every
from .engine_sim import EngineSim, load_suite
from .lockstep import SERVER_PARAMS, LockStepServer, Outputs
from .parameters import LIVE_ATTRIBUTES, NODE, SCHEMA

VIEWER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)


# ---- parameters: ctamd_sim.parameters.SCHEMA, declared and read in this one block --------------
def declare_parameters(node) -> tuple[dict, dict, SuiteParams]:
    """Declare every parameter; return (this node's own settings, the EngineSim config, the model)."""
    p = declare_schema(node, SCHEMA)
    own = {q.name: p[q.name] for q in NODE}
    own['clock.rate_hz'] = p['clock.rate_hz']
    return own, {k: p[k] for k in simcfg.BY_NAME}, load_suite(p['model_file'], model_overrides(p))


def watch_parameters(node):
    """The live ones (publishing decimations) go straight to the server."""
    watch_schema(node, SCHEMA, lambda name, value: setattr(node.server, LIVE_ATTRIBUTES[name], value))
# ---- end of the parameter block -----------------------------------------------------------------


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__('sim', **kwargs)
        # The sim *is* the clock: with use_sim_time (e.g. from a shared /** section) rclpy would
        # subscribe this node to its own /clock at the step rate.  Its timers are steady anyway.
        if self.get_parameter('use_sim_time').value:
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
            self.get_logger().info('use_sim_time ignored: the sim publishes /clock itself')
        own, sim_cfg, suite = declare_parameters(self)
        self.sim = sim = EngineSim(sim_cfg, suite)
        self.dt_ns = int(round(sim.dt * 1e9))
        if abs(self.dt_ns - sim.dt * 1e9) > 1e-6 * sim.dt * 1e9:
            raise ParameterError(f'control_dt {sim.dt} s is not a whole number of nanoseconds')
        self.msgs = convert.StateMessages(sim.valve_names, self.dt_ns, sim.params)
        self.pub_state = self.create_publisher(ActuatorState, 'actuator/state', LOCKSTEP_QOS)
        self.pub_clock = self.create_publisher(ClockMsg, '/clock', LOCKSTEP_QOS)
        self.pub_engine = self.create_publisher(EngineState, 'engine/state', LOCKSTEP_QOS)
        self.pub_joint = self.create_publisher(JointState, 'joint_states', VIEWER_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.server = LockStepServer(
            sim, Outputs(self._pub_engine, self._pub_state, self._pub_joints, self._pub_clock),
            **{name: own[name] for name in SERVER_PARAMS}, clock_every=clock_every(sim.dt, own['clock.rate_hz']),
            subscriber_count=self.pub_state.get_subscription_count, clock=time.monotonic, log=self.get_logger())
        watch_parameters(self)
        self.cmd_wire = convert.CommandReader(sim.n_valves)
        self.sub_cmd = self.create_subscription(ActuatorCommand, 'actuator/command', self._on_command_cdr,
                                                LOCKSTEP_QOS, raw=True)
        self.sub_engine_cmd = self.create_subscription(EngineCommand, 'engine/command', self._on_engine_command,
                                                       ENGINE_COMMAND_QOS)
        self.create_service(SetFault, '~/set_fault', self._on_set_fault)

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.server.timer_period, self.server.on_timer, clock=steady)
        self.create_timer(own['diagnostics_period'], self._on_diagnostics, clock=steady)
        self.server.start()
        self.get_logger().info(
            f'{self.server.mode}: {sim.n_valves} valves, dt {sim.dt * 1e6:g} µs × {sim.substeps} RK4 sub-steps, '
            f'drive {sim.drive_params.topology} {sim.drive_params.bus_voltage:g} V; /clock every '
            f'{self.server.clock_every} steps; '
            f'waiting for actuator/command step 0')

    # outputs: LockStepServer decides what is published and when
    def _pub_engine(self, m):
        self.pub_engine.publish(self.msgs.engine_state_cdr(m))

    def _pub_state(self, m, watchdog_tripped):
        self.pub_state.publish(self.msgs.actuator_state_cdr(m, watchdog_tripped))

    def _pub_clock(self, k):
        self.pub_clock.publish(self.msgs.clock(k))

    def _pub_joints(self, m):
        self.pub_joint.publish(self.msgs.joint_state(m))

    def _on_command_cdr(self, data: bytes):
        got = self.cmd_wire.read(data)
        if got is None:
            self._on_command(deserialize_message(data, ActuatorCommand))
        else:
            self.server.on_command(*got)

    def _on_command(self, msg):
        self.server.on_command(msg.step, convert.command_voltage(msg.voltage), msg.valve_names)

    def _on_engine_command(self, msg):
        self.server.on_engine_command(msg.speed_rpm)

    def _on_set_fault(self, req, resp):
        resp.success, resp.message = self.server.set_fault(req.valve_name, req.fault)
        return resp

    def _on_diagnostics(self):
        self.pub_diag.publish(convert.diagnostics(self.sim, self.server, self.server.step_rate(), self.dt_ns))


def _lean_requested(argv) -> bool:
    """parameter_services:=false on the command line, or in a --params-file (sim or /**
    section).  Read before the node exists: rclpy starts the parameter services in the Node constructor."""
    argv = list(argv or [])
    if any(a.replace(' ', '').lower() == 'parameter_services:=false' for a in argv):
        return True
    for flag, path in zip(argv, argv[1:]):
        if flag == '--params-file':
            try:
                import yaml
                with open(path) as fh:
                    doc = yaml.safe_load(fh) or {}
            except (OSError, ValueError, yaml.YAMLError):
                return False      # rclpy reports an unreadable params file itself
            if any(((doc.get(sect) or {}).get('ros__parameters') or {}).get('parameter_services') is False
                   for sect in ('/**', 'sim', '/sim')):
                return True
    return False


def _final_counters(node: SimNode):
    # the last /diagnostics may be up to a period old
    print(f'[sim] final: {node.server.summary()}', flush=True)


def _hot(node: SimNode):
    # engine/command first: a speed command that came before a step's command applies from that step,
    # as with the executor.  free_run steps on its own fast timer (free_run_tick): the executor alone.
    return [node.sub_engine_cmd, node.sub_cmd] if node.server.mode == 'lock_step' else []


def main(args=None):
    lean = _lean_requested(sys.argv if args is None else args)
    return run_node(lambda: SimNode(start_parameter_services=not lean), name='sim', args=args,
                    config_errors=(ParameterError,), on_exit=_final_counters, hot=_hot)


if __name__ == '__main__':
    sys.exit(main())
