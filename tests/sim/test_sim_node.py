"""The sim node between real processes: lock-step determinism, /clock, watchdog, bad input, faults.

The sim runs as a subprocess (the installed executable, else ``python -m
ctamd_sim.sim_node``) in the test's own ROS domain on localhost; a node in the
pytest process plays the driver.
"""
from __future__ import annotations

import math
import time

import numpy as np
import pytest
import yaml

from ctamd_testing.process import NodeProcess, node_command, ros_env

pytest.importorskip('rclpy')
pytest.importorskip('ctamd_interfaces.msg')

from ctamd_testing.ros import RosHarness, spin_until  # noqa: E402

from ctamd_interfaces.msg import ActuatorCommand, ActuatorState, EngineCommand, EngineState  # noqa: E402
from ctamd_interfaces.srv import SetFault  # noqa: E402
from ctamd_sim import EngineSim  # noqa: E402
from ctamd_runtime.run import ENGINE_COMMAND_QOS  # noqa: E402
from ctamd_sim.sim_node import LOCKSTEP_QOS  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from ctamd_sim.clock import clock_every  # noqa: E402
from ctamd_sim.parameters import SCHEMA  # noqa: E402

STARTUP_TIMEOUT = 60.0     # s: the machine is shared; imports alone can take seconds

# A configuration that exercises the noisy, quantised, disturbed plant, so that
# "exactly equal" also covers the seeded RNG and the event integrator.
SIM_PARAMS = {
    'sensors': {'encoder_bits': 14, 'current_noise': 0.05, 'seed': 3},
    'friction': {'viscous': 1e-5, 'coulomb': 0.005},
    'gas': {'force_peak': 50.0, 'window_start_deg': 0.0, 'window_end_deg': 720.0},
    'mismatch': {'Kc': 0.95},
    'crank': {'initial_speed_rpm': 3000.0},
    'republish_period': 0.2,
    'watchdog_timeout': 60.0,      # wall s: far above a loaded host's stalls (the watchdog test sets its own)
}


def write_params(tmp_path, extra=None):
    """A params file shaped like ctamd_bringup's engine.yaml: a shared /** section
    (use_sim_time, control_rate_hz, an unknown 'model' mapping) plus the node's own."""
    params = dict(SIM_PARAMS)
    params.update(extra or {})
    shared = {'use_sim_time': True, 'control_rate_hz': 20000.0, 'model': {'drive': {'bus_voltage': 24.0}}}
    f = tmp_path / 'sim_params.yaml'
    f.write_text(yaml.safe_dump({'/**': {'ros__parameters': shared}, 'sim': {'ros__parameters': params}}))
    return f


def start_sim(tmp_path, domain, params_file):
    cmd = node_command('ctamd_sim', 'sim')
    return NodeProcess(cmd, ros_env(domain), tmp_path / 'sim.log', ['--params-file', str(params_file)]).start()


def voltage_profile(k, n):
    """Open the even valves with a −24 V pulse, catch them with a small brake, let the rest sit."""
    v = np.zeros(n)
    if k < 8:
        v[0::2] = -24.0
    elif 8 <= k < 60:
        v[0::2] = 0.0
    elif 60 <= k < 64:
        v[0::2] = 4.0
    v[1::2] = 0.3 * math.sin(k * 0.05)
    return v


class Driver:
    """The in-test stand-in for the driver: answers each state k with profile(k)."""

    def __init__(self, ctx, profile, n_steps, answer=True):
        self.ros = RosHarness('test_driver', context=ctx)
        self.ex = self.ros.executor
        self.profile = profile
        self.n_steps = n_steps
        self.answer = answer
        self.states: dict[int, ActuatorState] = {}
        self.state_log: list[ActuatorState] = []
        self.clocks: list[int] = []
        self.engine: dict[int, EngineState] = {}
        self.diags: list[DiagnosticArray] = []
        self.pub = self.ros.publisher(ActuatorCommand, 'actuator/command', LOCKSTEP_QOS)
        self.pub_engine = self.ros.publisher(EngineCommand, 'engine/command', ENGINE_COMMAND_QOS)
        self.ros.subscribe(ActuatorState, 'actuator/state', self.on_state, LOCKSTEP_QOS)
        self.ros.subscribe(Clock, '/clock', self.on_clock, LOCKSTEP_QOS)
        self.ros.subscribe(EngineState, 'engine/state', self.on_engine, LOCKSTEP_QOS)
        self.ros.subscribe(DiagnosticArray, '/diagnostics', self.diags.append, 10)
        self.fault_client = self.ros.client(SetFault, '/sim/set_fault')
        self.cmd = ActuatorCommand()

    def on_state(self, msg):
        self.state_log.append(msg)
        k = msg.step
        self.states.setdefault(k, msg)
        if self.answer and k < self.n_steps:
            self.send(k, self.profile(k, len(msg.valve_names)), msg.valve_names)

    def send(self, step, volts, names=()):
        c = self.cmd
        c.step = step
        c.valve_names = list(names)
        c.voltage = [float(x) for x in volts]
        self.pub.publish(c)

    def on_clock(self, msg):
        self.clocks.append(msg.clock.sec * 1_000_000_000 + msg.clock.nanosec)

    def on_engine(self, msg):
        self.engine.setdefault(msg.step, msg)

    def last_diag(self):
        if not self.diags:
            return {}
        return {kv.key: kv.value for kv in self.diags[-1].status[0].values}

    def call_fault(self, name, code, timeout=20.0):
        return self.ros.call(self.fault_client, SetFault.Request(valve_name=name, fault=code), timeout)

    def close(self):
        self.ros.close()


def test_lockstep_matches_in_process_engine_sim_exactly(tmp_path, ros_domain, rclpy_context):
    """N lock-step steps over ROS equal EngineSim in-process bit for bit; the stamps advance by exactly
    one control step per step, /clock by clock_every steps; engine/state pairs with every step."""
    N = 300
    pf = write_params(tmp_path)
    sim = start_sim(tmp_path, ros_domain, pf)
    drv = Driver(rclpy_context, voltage_profile, N)
    try:
        ok = spin_until(drv.ex, lambda: N in drv.states or not sim.alive(), STARTUP_TIMEOUT + 60)
        assert ok and sim.alive(), sim.log()[-3000:]
        # the last step's engine/state and /clock may arrive after its actuator/state
        t_n = drv.states[N].header.stamp.sec * 1_000_000_000 + drv.states[N].header.stamp.nanosec
        spin_until(drv.ex, lambda: N in drv.engine and bool(drv.clocks) and drv.clocks[-1] >= t_n, 5.0)
    finally:
        drv.close()
        rc = sim.stop()
    assert rc == 0, sim.log()[-3000:]                # clean Ctrl-C

    ref = EngineSim.from_yaml(pf)
    dt_ns = int(round(ref.dt * 1e9))
    m = ref.measurement
    impacts = 0
    for k in range(N + 1):
        st = drv.states[k]
        assert st.step == k
        assert st.header.stamp.sec * 1_000_000_000 + st.header.stamp.nanosec == k * dt_ns
        assert list(st.valve_names) == list(ref.valve_names)
        for f in ('theta_m', 'omega_m', 'current', 'lift', 'voltage', 'last_impact_velocity'):
            got, want = np.asarray(getattr(st, f)), getattr(m, f)
            assert np.array_equal(got, want, equal_nan=True), (k, f, got - want)
        for f in ('seated', 'at_stop'):
            assert list(getattr(st, f)) == getattr(m, f).tolist(), (k, f)
        assert list(st.fault) == m.fault.tolist()
        assert list(st.impact_count) == m.impact_count.tolist()
        assert not st.watchdog_tripped
        es = drv.engine[k]
        assert (es.crank_angle_deg, es.speed_rpm, es.cycle) == (m.crank_angle_deg, m.speed_rpm, m.cycle)
        impacts = int(m.impact_count.sum())
        if k < N:
            m = ref.step(voltage_profile(k, ref.n_valves))
    assert impacts >= 4        # the profile really lands valves (on the stop, with bounces)

    # /clock: decimated to clock.rate_hz (1 kHz: every 20th step), strictly on that grid once running;
    # before the first command the sim may re-publish step 0 (a late subscriber).
    every = clock_every(ref.dt, SCHEMA.defaults()['clock.rate_hz'])
    assert every == 20 and N % every == 0
    distinct = [c for i, c in enumerate(drv.clocks) if i == 0 or c != drv.clocks[i - 1]]
    assert distinct[0] == 0
    assert np.all(np.diff(distinct) == every * dt_ns), np.unique(np.diff(distinct))
    assert distinct[-1] == N * dt_ns


def test_watchdog_trips_when_commands_stop_and_clears_when_they_return(tmp_path, ros_domain, rclpy_context):
    # 3 s: long enough that a loaded host does not trip it while the driver still answers
    pf = write_params(tmp_path, {'watchdog_timeout': 3.0, 'watchdog_step_period': 0.05})
    sim = start_sim(tmp_path, ros_domain, pf)
    drv = Driver(rclpy_context, lambda k, n: np.full(n, -5.0), 20)
    try:
        assert spin_until(drv.ex, lambda: 20 in drv.states, STARTUP_TIMEOUT), sim.log()[-3000:]
        assert not drv.states[20].watchdog_tripped
        t_stop = time.monotonic()
        # the driver goes silent at step 20: after 3 s the sim holds 0 V and creeps on
        assert spin_until(drv.ex, lambda: any(s.watchdog_tripped for s in drv.state_log), 60.0)
        assert time.monotonic() - t_stop >= 2.95
        assert spin_until(drv.ex, lambda: max(drv.states) >= 24, 60.0)
        tripped = [s for s in drv.state_log if s.watchdog_tripped]
        assert all(s.step > 20 for s in tripped)
        assert all(v == 0.0 for s in tripped for v in s.voltage)     # zero volts held
        # the driver comes back: it answers the newest state and the watchdog clears
        drv.answer, drv.n_steps = True, 10 ** 9
        k = max(drv.states)
        drv.send(k, np.zeros(len(drv.states[k].valve_names)))
        assert spin_until(drv.ex, lambda: not drv.state_log[-1].watchdog_tripped, 60.0)
        assert spin_until(drv.ex, lambda: max(drv.states) > k + 20, 60.0)
    finally:
        drv.close()
        assert sim.stop() == 0, sim.log()[-3000:]


def test_bad_commands_are_rejected_or_clamped_and_counted(tmp_path, ros_domain, rclpy_context):
    """Stale step, wrong length and wrong names are rejected; NaN/inf/over-range are clamped;
    all are counted in /diagnostics; the state never holds a NaN; set_fault works."""
    pf = write_params(tmp_path, {'diagnostics_period': 0.2})
    sim = start_sim(tmp_path, ros_domain, pf)
    drv = Driver(rclpy_context, None, 0, answer=False)
    try:
        assert spin_until(drv.ex, lambda: 0 in drv.states, STARTUP_TIMEOUT), sim.log()[-3000:]
        n = len(drv.states[0].valve_names)
        names = list(drv.states[0].valve_names)
        drv.send(5, np.zeros(n))                          # future / stale step
        drv.send(0, np.zeros(n - 1))                      # wrong length
        drv.send(0, np.zeros(n), names[::-1])             # wrong names
        spin_until(drv.ex, lambda: False, 0.5)
        assert max(drv.states) == 0                       # none of them advanced the sim
        bad = np.zeros(n)
        bad[0], bad[1], bad[2] = np.nan, np.inf, -1e6
        drv.send(0, bad)                                  # accepted, clamped
        assert spin_until(drv.ex, lambda: 1 in drv.states, 10.0)
        s1 = drv.states[1]
        assert np.all(np.isfinite(s1.theta_m)) and np.all(np.isfinite(s1.current))
        assert s1.voltage[0] == 0.0 and s1.voltage[1] == 24.0 and s1.voltage[2] == -24.0

        r = drv.call_fault('cyl1_intake_b', 1)            # FAULT_STUCK
        assert r.success, r.message
        r = drv.call_fault('no_such_valve', 1)
        assert not r.success and 'unknown valve' in r.message
        drv.send(1, np.zeros(n))
        assert spin_until(drv.ex, lambda: 2 in drv.states, 10.0)
        assert drv.states[2].fault[1] == 1

        drv.pub_engine.publish(EngineCommand(speed_rpm=float('nan')))
        drv.pub_engine.publish(EngineCommand(speed_rpm=4000.0))

        def counted():
            d = drv.last_diag()
            return (d.get('rejected_stale_step') == '1' and d.get('rejected_bad_shape') == '1'
                    and d.get('rejected_bad_names') == '1' and d.get('clamped_voltages') == '3'
                    and d.get('rejected_engine_commands') == '1')
        assert spin_until(drv.ex, counted, 10.0), drv.last_diag()
        assert 'cyl1_intake_b:stuck' in drv.last_diag()['faults']
        supply = [float(x) for x in drv.last_diag()['supply_energy_J'].split()]
        assert len(supply) == n and all(math.isfinite(x) for x in supply)
        drv.send(2, np.zeros(n))
        assert spin_until(drv.ex, lambda: 3 in drv.engine, 10.0)
        assert drv.engine[3].speed_command_rpm == 4000.0
    finally:
        drv.close()
        assert sim.stop() == 0, sim.log()[-3000:]


def test_free_run_holds_the_last_command(tmp_path, ros_domain, rclpy_context):
    """free_run: the sim advances on its own wall timer, any step index is accepted, the last
    command is held (the applied voltage shows it)."""
    pf = write_params(tmp_path, {'mode': 'free_run', 'free_run_tick': 0.02, 'free_run_real_time_factor': 0.01,
                                 'valves': {'names': ['cyl1_intake_a', 'cyl1_exhaust_a']}})
    sim = start_sim(tmp_path, ros_domain, pf)
    drv = Driver(rclpy_context, None, 0, answer=False)
    try:
        assert spin_until(drv.ex, lambda: len(drv.states) >= 3, STARTUP_TIMEOUT), sim.log()[-3000:]
        steps = sorted(drv.states)
        assert all(k % 4 == 0 for k in steps), steps                # 0.01·0.02 s / 50 µs = 4 steps per tick
        drv.send(123456, [1.5, -2.0])                              # any step index is fine here
        assert spin_until(drv.ex, lambda: list(drv.state_log[-1].voltage) == [1.5, -2.0], 60.0)
        k = drv.state_log[-1].step
        assert spin_until(drv.ex, lambda: drv.state_log[-1].step >= k + 8, 60.0)
        assert list(drv.state_log[-1].voltage) == [1.5, -2.0]     # still held
    finally:
        drv.close()
        assert sim.stop() == 0, sim.log()[-3000:]
