"""sim_node: thin ROS 2 wiring around :class:`ctamd_sim.EngineSim`.

Lock-step protocol (docs/design.md §2.4), mode ``lock_step`` (default):

1. the sim publishes ``actuator/state`` (ActuatorState, ``step`` = k,
   ``header.stamp`` = k·dt) and ``/clock`` for step k (and ``engine/state``
   for step k *before* the actuator state, so a driver that needs the crank
   angle of step k can pair them by ``step``);
2. it waits for ``actuator/command`` with ``step`` == k;
3. on that command it integrates k → k+1 with the command's voltages held
   over the step and publishes step k+1 — the loop is driven from the
   command callback, there is no timer in the fast path.

A command whose ``step`` is not k (stale or future), whose ``voltage`` length
is not the valve count, or whose ``valve_names`` is neither empty nor equal to
the sim's, is rejected (throttled warning + counter in /diagnostics).  An empty
``valve_names`` is accepted (saves the sender 16 strings per step).  NaN → 0 V,
±inf and over-range voltages are clipped to the drive's range and counted.

Until the first accepted command the sim re-publishes state 0 every
``republish_period`` s (a late subscriber, or a lost message, never blocks the
loop).  Later, while waiting for command k it re-publishes state k at the same
period.  Watchdog: after the first command, if none arrives for
``watchdog_timeout`` s (wall), the sim sets ``watchdog_tripped``, holds 0 V and
advances one step every ``watchdog_step_period`` s (wall), so a driver sees
time move and the valves fall back to their latch under the cogging; a valid
command for the current step clears it.

Mode ``free_run``: a wall timer every ``free_run_tick`` s advances
``free_run_real_time_factor·tick/dt`` steps holding the last command (any step
index accepted) and publishes the last state of each tick.

QoS: actuator/state, actuator/command, engine/state and /clock are reliable,
keep-last 10, volatile — a lost lock-step message would stall the loop until
the re-publish, so reliability is worth its cost; volatile because a late
joiner must not receive stale steps.  joint_states is best effort (viewers
only).  /diagnostics uses the default (reliable, depth 10).

/diagnostics (every ``diagnostics_period`` s): step rate, real-time factor,
counters of accepted/rejected/clamped commands, watchdog, faults, impacts,
and per-valve supply / clamp / ohmic energy (J, in valve_names order,
space-separated) — ActuatorState has no field for them.

Wall-clock timers use a steady clock, so ``use_sim_time`` set on this node
(e.g. by a shared ``/**`` params file) cannot stall its own watchdog.
"""
from __future__ import annotations

import array
import math
import sys
import time

import numpy as np
from builtin_interfaces.msg import Time
from ctamd_interfaces.msg import ActuatorCommand, ActuatorState, EngineCommand, EngineState
from ctamd_interfaces.srv import SetFault
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from ctamd_model import ParameterError, electrical_torque
from ctamd_runtime.run import run_node

from . import config as simcfg
from .engine_sim import EngineSim
from .faults import FAULT_NAMES, FAULT_NONE

# Lock-step needs only one message in flight, but a recorder may lag: a
# reliable writer drops what its history no longer holds, so keep 2000 steps
# (0.1 s simulated, seconds of wall time) for a slow reader to catch up.
LOCKSTEP_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2000, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
VIEWER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)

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


def _stamp(t_ns: int) -> Time:
    s, ns = divmod(t_ns, 1_000_000_000)
    return Time(sec=s, nanosec=ns)


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__('sim_node', **kwargs)
        # The sim *is* the clock: with use_sim_time (e.g. from a shared /** section) rclpy would
        # subscribe this node to its own /clock at the step rate.  Its timers are steady anyway.
        if self.get_parameter('use_sim_time').value:
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
            self.get_logger().info('use_sim_time ignored: the sim publishes /clock itself')
        self._declare()
        gp = self.get_parameter
        self.mode = gp('mode').value
        if self.mode not in ('lock_step', 'free_run'):
            raise ParameterError(f"parameter mode must be 'lock_step' or 'free_run', got {self.mode!r}")
        cfg = {}
        for k in simcfg.SCHEMA:
            v = gp(k.name).value
            cfg[k.name] = list(v) if isinstance(k.default, list) else v
        self.sim = EngineSim(cfg)
        sim = self.sim
        self.n = sim.n_valves
        self.names = list(sim.valve_names)
        self.dt_ns = int(round(sim.dt * 1e9))
        if abs(self.dt_ns - sim.dt * 1e9) > 1e-6 * sim.dt * 1e9:
            raise ParameterError(f'control_dt {sim.dt} s is not a whole number of nanoseconds')
        self.watchdog_timeout = gp('watchdog_timeout').value
        self.watchdog_step_period = gp('watchdog_step_period').value
        self.republish_period = gp('republish_period').value
        self.js_every = gp('joint_states_every').value
        self.es_every = gp('engine_state_every').value

        # counters (also in /diagnostics)
        self.c = dict(states_published=0, commands_accepted=0, duplicate_commands=0, rejected_stale_step=0, rejected_bad_shape=0, rejected_bad_names=0,
                      clamped_voltages=0, rejected_engine_commands=0, watchdog_trips=0, republished=0)
        self.watchdog_tripped = False
        self._first_command = False
        self._last_cmd_wall = time.monotonic()
        self._last_pub_wall = 0.0
        self._last_wd_step_wall = 0.0
        self._hold = np.zeros(self.n)
        self._zeros = np.zeros(self.n)

        # preallocated messages
        self._st = ActuatorState()
        self._st.valve_names = list(self.names)
        self._clk = ClockMsg()
        self._es = EngineState()
        self._js = JointState()
        self._js.name = list(self.names)

        self.pub_state = self.create_publisher(ActuatorState, 'actuator/state', LOCKSTEP_QOS)
        self.pub_clock = self.create_publisher(ClockMsg, '/clock', LOCKSTEP_QOS)
        self.pub_engine = self.create_publisher(EngineState, 'engine/state', LOCKSTEP_QOS)
        self.pub_joint = self.create_publisher(JointState, 'joint_states', VIEWER_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(ActuatorCommand, 'actuator/command', self._on_command, LOCKSTEP_QOS)
        self.create_subscription(EngineCommand, 'engine/command', self._on_engine_command, LOCKSTEP_QOS)
        self.create_service(SetFault, 'set_fault', self._on_set_fault)

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self.mode == 'lock_step':
            period = min(self.republish_period, self.watchdog_step_period, self.watchdog_timeout) / 2.0
            self.create_timer(max(period, 1e-3), self._on_lockstep_timer, clock=steady)
        else:
            tick = gp('free_run_tick').value
            self._free_steps = max(1, int(round(gp('free_run_real_time_factor').value * tick / sim.dt)))
            self.create_timer(tick, self._on_free_run_tick, clock=steady)
        self._diag_period = gp('diagnostics_period').value
        self._diag_wall = time.monotonic()
        self._diag_step = 0
        self.create_timer(self._diag_period, self._on_diagnostics, clock=steady)

        self.wait_subs = gp('wait_for_subscribers').value if self.mode == 'lock_step' else 0
        if self._subscribers_ready():
            self._publish(sim.measurement)
        self.get_logger().info(
            f'{self.mode}: {self.n} valves, dt {sim.dt * 1e6:g} µs × {sim.substeps} RK4 sub-steps, '
            f'drive {sim.drive_params.topology} {sim.drive_params.bus_voltage:g} V; '
            f'waiting for actuator/command step 0')

    # -- parameters --------------------------------------------------------
    def _declare(self):
        for name, default, desc, lo, hi in NODE_PARAMS:
            self.declare_parameter(name, default, _descriptor(name, default, desc, lo, hi))
        for k in simcfg.SCHEMA:
            self.declare_parameter(k.name, k.default, _descriptor(k.name, k.default, k.description, k.lo, k.hi,
                                                                  k.choices))

    # -- publishing --------------------------------------------------------
    def _publish(self, m):
        k = m.step
        stamp = _stamp(k * self.dt_ns)
        if self.es_every and k % self.es_every == 0:
            es = self._es
            es.header.stamp = stamp
            es.step = k
            es.speed_rpm = m.speed_rpm
            es.speed_command_rpm = m.speed_command_rpm
            es.crank_angle_deg = m.crank_angle_deg
            es.cycle = m.cycle
            self.pub_engine.publish(es)
        st = self._st
        st.header.stamp = stamp
        st.step = k
        st.theta_m = m.theta_m.tolist()
        st.omega_m = m.omega_m.tolist()
        st.current = m.current.tolist()
        st.lift = m.lift.tolist()
        st.voltage = m.voltage.tolist()
        st.seated = m.seated.tolist()
        st.at_stop = m.at_stop.tolist()
        st.fault = m.fault.tobytes()
        st.last_impact_velocity = m.last_impact_velocity.tolist()
        st.impact_count = m.impact_count.tolist()
        st.watchdog_tripped = self.watchdog_tripped
        self._clk.clock = stamp
        self.pub_clock.publish(self._clk)
        self.pub_state.publish(st)
        self.c['states_published'] += 1
        if self.js_every and k % self.js_every == 0:
            js = self._js
            js.header.stamp = stamp
            js.position = st.theta_m
            js.velocity = st.omega_m
            js.effort = electrical_torque(self.sim.params, m.theta_m, m.current).tolist()
            self.pub_joint.publish(js)
        self._last_pub_wall = time.monotonic()

    def _advance(self, voltage):
        sim = self.sim
        before = sim.counters['clamped_commands']
        m = sim.step(voltage)         # NaN → 0, ±inf / over-range clipped (and counted) by EngineSim
        nclamp = sim.counters['clamped_commands'] - before
        if nclamp:
            self.c['clamped_voltages'] += nclamp
            self.get_logger().warning(f'clamped {nclamp} NaN/inf/over-range voltage(s) at step {m.step - 1} '
                                      f'(clamped_voltages = {self.c["clamped_voltages"]})',
                                      throttle_duration_sec=2.0)
        self._publish(m)

    # -- callbacks ---------------------------------------------------------
    def _reject(self, key, text):
        self.c[key] += 1
        self.get_logger().warning(f'rejected actuator/command: {text} ({key} = {self.c[key]})',
                                  throttle_duration_sec=2.0)

    def _validate(self, msg):
        volts = msg.voltage
        if len(volts) != self.n:
            self._reject('rejected_bad_shape', f'{len(volts)} voltages for {self.n} valves')
            return None
        names = msg.valve_names
        if names and list(names) != self.names:
            self._reject('rejected_bad_names', 'valve_names differ from actuator/state valve_names')
            return None
        if isinstance(volts, array.array):
            return np.frombuffer(volts, dtype=np.float64)
        return np.asarray(volts, dtype=np.float64)

    def _on_command(self, msg):
        if self.mode == 'lock_step':
            k = self.sim.step_index
            if msg.step == k - 1 and k > 0:
                # the answer to a state we re-published while the first answer was
                # on its way: already applied, so a duplicate, not bad input
                self.c['duplicate_commands'] += 1
                return
            if msg.step != k:
                self._reject('rejected_stale_step', f'step {msg.step}, expected {k}')
                return
            v = self._validate(msg)
            if v is None:
                return
            self._accepted()
            self._advance(v)
        else:
            v = self._validate(msg)
            if v is None:
                return
            self._accepted()
            self._hold = v

    def _accepted(self):
        self.c['commands_accepted'] += 1
        self._first_command = True
        self._last_cmd_wall = time.monotonic()
        if self.watchdog_tripped:
            self.watchdog_tripped = False
            self.get_logger().info(f'commands are back at step {self.sim.step_index}; watchdog cleared')

    def _check_watchdog(self, now):
        if self._first_command and not self.watchdog_tripped and now - self._last_cmd_wall > self.watchdog_timeout:
            self.watchdog_tripped = True
            self.c['watchdog_trips'] += 1
            self._hold = self._zeros
            self.get_logger().warning(f'no actuator/command for {self.watchdog_timeout:g} s at step '
                                      f'{self.sim.step_index}: holding 0 V (watchdog_tripped)')
        return self.watchdog_tripped

    def _on_lockstep_timer(self):
        now = time.monotonic()
        if self._check_watchdog(now):
            if now - self._last_wd_step_wall >= self.watchdog_step_period:
                self._last_wd_step_wall = now
                self._advance(self._zeros)
        elif now - self._last_pub_wall >= self.republish_period and self._subscribers_ready():
            self.c['republished'] += 1
            self._publish(self.sim.measurement)

    def _subscribers_ready(self) -> bool:
        """Before the first command, hold the first state until every expected subscriber matched."""
        return self._first_command or self.pub_state.get_subscription_count() >= self.wait_subs

    def _on_free_run_tick(self):
        v = self._zeros if self._check_watchdog(time.monotonic()) else self._hold
        sim = self.sim
        before = sim.counters['clamped_commands']
        for _ in range(self._free_steps - 1):
            sim.step(v)
        self.c['clamped_voltages'] += sim.counters['clamped_commands'] - before
        self._advance(v)

    def _on_engine_command(self, msg):
        rpm = msg.speed_rpm
        if not (math.isfinite(rpm) and rpm > 0):
            self.c['rejected_engine_commands'] += 1
            self.get_logger().warning(f'rejected engine/command speed_rpm={rpm!r}: must be finite and > 0',
                                      throttle_duration_sec=2.0)
            return
        self.sim.set_speed_command(rpm)

    def _on_set_fault(self, req, resp):
        try:
            self.sim.set_fault(req.valve_name or None, req.fault)
        except (KeyError, ValueError) as e:
            resp.success = False
            resp.message = str(e)
            return resp
        resp.success = True
        what = req.valve_name or 'every valve'
        resp.message = (f'cleared faults of {what}' if req.fault == FAULT_NONE
                        else f'{FAULT_NAMES[req.fault]} on {what}')
        self.get_logger().info(f'set_fault: {resp.message} at step {self.sim.step_index}')
        return resp

    def _on_diagnostics(self):
        now = time.monotonic()
        sim = self.sim
        rate = (sim.step_index - self._diag_step) / max(now - self._diag_wall, 1e-9)
        self._diag_wall, self._diag_step = now, sim.step_index
        codes = sim.fault_codes
        faulty = [f'{nm}:{FAULT_NAMES[int(c)]}' for nm, c in zip(self.names, codes.tolist()) if c]
        st = DiagnosticStatus(name='ctamd_sim: plant', hardware_id='ctamd_sim')
        bad_in = self.c['rejected_stale_step'] + self.c['rejected_bad_shape'] + self.c['rejected_bad_names']
        if self.watchdog_tripped:
            st.level, st.message = DiagnosticStatus.ERROR, 'watchdog tripped: no actuator/command, holding 0 V'
        elif faulty:
            st.level, st.message = DiagnosticStatus.WARN, f'{len(faulty)} valve fault(s)'
        elif not self._first_command and self.mode == 'lock_step':
            st.level, st.message = DiagnosticStatus.OK, 'waiting for the first actuator/command'
        else:
            st.level, st.message = DiagnosticStatus.OK, f'{self.mode} at {rate:.0f} steps/s'
        vals = dict(mode=self.mode, step=sim.step_index, sim_time=f'{sim.time:.6f}', step_rate=f'{rate:.1f}',
                    real_time_factor=f'{rate * sim.dt:.4f}', watchdog_tripped=self.watchdog_tripped,
                    faults=' '.join(faulty) or 'none', rejected_commands=bad_in,
                    overcurrent_trips=sim.counters['overcurrent_trips'], impacts=sim.impact_total,
                    crank_angle_deg=f'{sim.crank_angle_deg:.2f}', engine_speed_rpm=f'{sim.engine_speed_rpm:.1f}',
                    **self.c)
        e = sim.energy     # per valve, J since start (no ActuatorState field carries these)
        vals['supply_energy_J'] = ' '.join(f'{x:.6g}' for x in e.supply.tolist())
        vals['clamp_energy_J'] = ' '.join(f'{x:.6g}' for x in e.clamp.tolist())
        vals['ohmic_energy_J'] = ' '.join(f'{x:.6g}' for x in e.ohmic.tolist())
        vals['backend'] = sim.backend
        st.values = [KeyValue(key=k, value=str(v)) for k, v in vals.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = _stamp(sim.step_index * self.dt_ns)
        self.pub_diag.publish(arr)


def _params_file_says_lean(argv) -> bool:
    """parameter_services: false in a --params-file (sim_node, sim or /** section)."""
    argv = list(argv or [])
    for i, a in enumerate(argv[:-1]):
        if a == '--params-file':
            try:
                import yaml
                with open(argv[i + 1]) as fh:
                    doc = yaml.safe_load(fh) or {}
            except (OSError, ValueError):
                return False
            for sect in ('/**', 'sim_node', '/sim_node', 'sim', '/sim'):
                p = ((doc.get(sect) or {}).get('ros__parameters') or {})
                if p.get('parameter_services') is False:
                    return True
    return False


def _lean_requested(argv) -> bool:
    """parameter_services:=false on the command line, or in a --params-file.  Read before the
    node exists: rclpy starts the parameter services in the Node constructor."""
    argv = list(argv or [])
    return (any(a.replace(' ', '').lower() == 'parameter_services:=false' for a in argv)
            or _params_file_says_lean(argv))


def _final_counters(node: SimNode):
    # the last /diagnostics may be up to a period old
    print(f'[sim_node] final: step {node.sim.step_index} ' + ' '.join(f'{k}={v}' for k, v in node.c.items()),
          flush=True)


def main(args=None):
    lean = _lean_requested(sys.argv if args is None else args)
    return run_node(lambda: SimNode(start_parameter_services=not lean), name='sim', args=args,
                    config_errors=(ParameterError,), on_exit=_final_counters)

if __name__ == '__main__':
    sys.exit(main())
