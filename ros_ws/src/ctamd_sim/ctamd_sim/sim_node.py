"""sim_node: the ROS 2 wiring of :class:`ctamd_sim.EngineSim`.

The lock-step protocol is :class:`ctamd_sim.lockstep.LockStepServer`, the messages
are built by :mod:`ctamd_sim.convert`; this node declares the parameters, creates
the endpoints and forwards to them.

QoS: actuator/state, actuator/command, engine/state and /clock are reliable and
volatile (LOCKSTEP_QOS): a lost lock-step message would stall the loop until
the re-publish, and a late joiner must not receive stale steps.  joint_states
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
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from ctamd_model import ParameterError
from ctamd_runtime.run import run_node

from . import config as simcfg
from . import convert
from .engine_sim import EngineSim
from .lockstep import SERVER_PARAMS, LockStepServer, Outputs

# Lock-step needs only one message in flight, but a recorder may lag: a
# reliable writer drops what its history no longer holds, so keep 2000 steps
# (0.1 s simulated, seconds of wall time) for a slow reader to catch up.
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
VIEWER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)

# ---- parameters: declared and read in this one block (NODE_PARAMS .. declare_parameters) -------
# Node-level parameters: (name, default, description, lo, hi)
NODE_PARAMS = (
    ('mode', 'lock_step', 'lock_step (wait for each command) | free_run (wall timer, hold last command)',
     None, None),
    ('watchdog_timeout', 1.0, 'wall s without a command before the sim holds 0 V and flags watchdog_tripped',
     1e-3, 3600.0),
    ('watchdog_step_period', 0.1, 'wall s per step while the watchdog holds (lock_step)', 1e-3, 60.0),
    ('republish_period', 0.25, 'wall s between re-publications of the state a command is awaited for',
     1e-3, 60.0),
    ('free_run_real_time_factor', 0.05, 'free_run: simulated s per wall s', 1e-6, 100.0),
    ('free_run_tick', 0.01, 'free_run: wall timer period, s', 1e-4, 10.0),
    ('joint_states_every', 10, 'publish joint_states every N steps (0 = never)', 0, 10 ** 9),
    ('engine_state_every', 1, 'publish engine/state every N steps (0 = never)', 0, 10 ** 9),
    ('diagnostics_period', 1.0, 'wall s between /diagnostics messages', 1e-2, 3600.0),
    ('wait_for_subscribers', 1, 'lock_step: publish the first state only once actuator/state has this many '
     'subscribers (the driver, plus a recorder that must not miss a step)', 0, 64),
    ('parameter_services', True, 'offer the ROS parameter services (ros2 param); false takes 6 services out '
     "of the executor's wait set, for speed (read at start-up from the command line / params file)",
     None, None),
)


def _descriptor(name, default, description, lo, hi, choices=()):
    d = ParameterDescriptor(name=name, description=description + (f' (one of {list(choices)})' if choices else ''))
    if isinstance(default, bool):
        d.type = ParameterType.PARAMETER_BOOL
    elif isinstance(default, int):
        d.type = ParameterType.PARAMETER_INTEGER
        if lo is not None:
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    elif isinstance(default, float):
        d.type = ParameterType.PARAMETER_DOUBLE
        if lo is not None:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    elif isinstance(default, str):
        d.type = ParameterType.PARAMETER_STRING
    elif isinstance(default, list):
        d.type = (ParameterType.PARAMETER_INTEGER_ARRAY if isinstance(default[0], int)
                  else ParameterType.PARAMETER_STRING_ARRAY)
    return d


def declare_parameters(node) -> tuple[dict, dict]:
    """Declare every parameter; return (this node's own settings, the EngineSim config), flat."""
    for name, default, desc, lo, hi in NODE_PARAMS:
        node.declare_parameter(name, default, _descriptor(name, default, desc, lo, hi))
    for k in simcfg.SCHEMA:
        node.declare_parameter(k.name, k.default, _descriptor(k.name, k.default, k.description, k.lo, k.hi,
                                                              k.choices))
    own = {name: node.get_parameter(name).value for name, *_ in NODE_PARAMS}
    if own['mode'] not in ('lock_step', 'free_run'):
        raise ParameterError(f"parameter mode must be 'lock_step' or 'free_run', got {own['mode']!r}")
    sim_cfg = {}
    for k in simcfg.SCHEMA:
        v = node.get_parameter(k.name).value
        sim_cfg[k.name] = list(v) if isinstance(k.default, list) else v
    return own, sim_cfg
# ---- end of the parameter block -----------------------------------------------------------------


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__('sim_node', **kwargs)
        # The sim *is* the clock: with use_sim_time (e.g. from a shared /** section) rclpy would
        # subscribe this node to its own /clock at the step rate.  Its timers are steady anyway.
        if self.get_parameter('use_sim_time').value:
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
            self.get_logger().info('use_sim_time ignored: the sim publishes /clock itself')
        own, sim_cfg = declare_parameters(self)
        self.sim = sim = EngineSim(sim_cfg)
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
            sim, Outputs(self._pub_engine, self._pub_state, self._pub_joints),
            **{name: own[name] for name in SERVER_PARAMS},
            subscriber_count=self.pub_state.get_subscription_count, clock=time.monotonic, log=self.get_logger())
        self.create_subscription(ActuatorCommand, 'actuator/command', self._on_command, LOCKSTEP_QOS)
        self.create_subscription(EngineCommand, 'engine/command', self._on_engine_command, LOCKSTEP_QOS)
        self.create_service(SetFault, 'set_fault', self._on_set_fault)

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(self.server.timer_period, self.server.on_timer, clock=steady)
        self.create_timer(own['diagnostics_period'], self._on_diagnostics, clock=steady)
        self.server.start()
        self.get_logger().info(
            f'{self.server.mode}: {sim.n_valves} valves, dt {sim.dt * 1e6:g} µs × {sim.substeps} RK4 sub-steps, '
            f'drive {sim.drive_params.topology} {sim.drive_params.bus_voltage:g} V; '
            f'waiting for actuator/command step 0')

    # outputs: LockStepServer decides what is published and when
    def _pub_engine(self, m):
        self.pub_engine.publish(self.msgs.engine_state(m))

    def _pub_state(self, m, watchdog_tripped):
        st = self.msgs.actuator_state(m, watchdog_tripped)
        self.pub_clock.publish(self.msgs.clock(m.step))
        self.pub_state.publish(st)

    def _pub_joints(self, m):
        self.pub_joint.publish(self.msgs.joint_state(m))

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
    """parameter_services:=false on the command line, or in a --params-file (sim_node, sim or /**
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
            except (OSError, ValueError):
                return False
            if any(((doc.get(sect) or {}).get('ros__parameters') or {}).get('parameter_services') is False
                   for sect in ('/**', 'sim_node', '/sim_node', 'sim', '/sim')):
                return True
    return False


def _final_counters(node: SimNode):
    # the last /diagnostics may be up to a period old
    print(f'[sim_node] final: {node.server.summary()}', flush=True)


def main(args=None):
    lean = _lean_requested(sys.argv if args is None else args)
    return run_node(lambda: SimNode(start_parameter_services=not lean), name='sim', args=args,
                    config_errors=(ParameterError,), on_exit=_final_counters)


if __name__ == '__main__':
    sys.exit(main())
