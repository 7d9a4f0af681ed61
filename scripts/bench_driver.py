#!/usr/bin/env python3
"""Benchmark of the driver's control step, and of the driver and the sim in lock-step over DDS.

    python scripts/bench_driver.py [--valves 16] [--steps 4000] [--part all|core|node|callback|lockstep]
                                   [--repeats 3] [--seconds 6] [--rpm 6000] [--clock-rate 1000]

Prints, per step: DriverCore.step alone (in-process against ctamd_sim's
EngineSim, the plant's own time excluded), and the node's whole state
callback (ActuatorState bytes in → ActuatorCommand published).  Run it
after `source scripts/env.sh` (the core takes its constants from the built
ctamd_interfaces).  Plans are the planner's Nelder–Mead plans at 6000 rpm
(cached like the driver tests').

Lock-step (part ``lockstep``; ``node`` is the callback and the lock-step): the
real sim and driver nodes as two processes in a free ROS domain on localhost,
the engine held at ``--rpm`` (no planner: the valves stay latched, so this is
the messages' and the executors' cost around the per-step control work).
Steps/s come from the sim's /diagnostics step counter over a ``--seconds``
wall window after a warm-up, with each process's CPU time per step
(/proc); medians of ``--repeats``.
"""
import argparse
import os
import time

import numpy as np


def _plans():
    """Real planner plans at 6000 rpm (solved once, in the tests' plan cache)."""
    from ctamd_driver.plans import Plan
    from ctamd_model import SuiteParams
    from ctamd_testing.plans import plans_dir, solved_plan
    out = []
    for d in ('open', 'close'):
        for k in ('intake', 'exhaust'):
            p = Plan.from_arrays(**solved_plan(SuiteParams(), 6000.0, d, 'intake', cache_dir=plans_dir()))
            p.valve_kind = k
            out.append(p)
    return out


def bench_core_names(n_valves):
    """The valves of an ``n_valves`` run (None: the sim's 16)."""
    return None if n_valves >= 16 else [f'cyl{c}_{k}_a' for c in (1, 3, 4, 2) for k in ('intake', 'exhaust')][:n_valves]


def bench_core(n_valves, steps):
    from ctamd_sim.engine_sim import EngineSim
    from ctamd_driver.driver_core import DriverCore
    names = bench_core_names(n_valves)
    cfg = {'sensors.encoder_bits': 14, 'sensors.measure_velocity': False}
    if names:
        cfg['valves.names'] = names
    sim = EngineSim(cfg)
    core = DriverCore(sim.valve_names, sim.suite)
    for p in _plans():
        core.add_plan(p)
    m = sim.measurement
    ts = []
    for _ in range(steps):
        t0 = time.perf_counter()
        v = core.step(m)
        ts.append(time.perf_counter() - t0)
        m = sim.step(v)
    return sim, ts


def bench_node(sim_names, steps):
    import rclpy
    from ctamd_interfaces.msg import ActuatorCommand, ActuatorState, EngineState
    from ctamd_sim.engine_sim import EngineSim
    from rclpy.serialization import deserialize_message, serialize_message
    from ctamd_runtime.network import isolate
    from ctamd_testing.domain import free_domain
    isolate(os.environ)
    os.environ.setdefault('ROS_DOMAIN_ID', str(free_domain()))
    rclpy.init()
    from rclpy.parameter import Parameter

    from ctamd_driver.driver_node import DriverNode
    # no subscriber on actuator/command here: do not wait for one before answering
    node = DriverNode(parameter_overrides=[Parameter('wait_for_subscribers', value=0)])
    sim = EngineSim({'sensors.encoder_bits': 14, 'sensors.measure_velocity': False,
                     'valves.names': list(sim_names)})
    ts = []
    try:
        node._make_core(list(sim.valve_names))
        node.lockstep.wait_for_subscribers = 0  # no sim subscribes here: answer from the first state
        for p in _plans():
            node.core.add_plan(p)
        sent = []
        node.pub_cmd.publish = lambda msg: sent.append(msg)     # capture instead of DDS
        m = sim.measurement
        for _ in range(steps):
            e = EngineState(step=m.step, speed_rpm=m.speed_rpm, crank_angle_deg=m.crank_angle_deg, cycle=m.cycle)
            node._on_engine_cdr(serialize_message(e))
            s = ActuatorState()
            s.step = m.step
            s.header.stamp.sec, s.header.stamp.nanosec = int(m.time), int((m.time % 1) * 1e9)
            s.valve_names = list(sim.valve_names)
            s.theta_m, s.omega_m, s.current, s.lift, s.voltage = m.theta_m, m.omega_m, m.current, m.lift, m.voltage
            s.seated, s.at_stop = m.seated.tolist(), m.at_stop.tolist()
            s.fault = m.fault.astype(np.uint8).tolist()
            s.last_impact_velocity = m.last_impact_velocity
            s.impact_count = m.impact_count.astype(np.uint32).tolist()
            data = serialize_message(s)              # the bytes DDS hands over (the driver reads them in place)
            t0 = time.perf_counter()
            node._on_state_cdr(data)
            ts.append(time.perf_counter() - t0)
            cmd = sent[-1] if not isinstance(sent[-1], bytes) else deserialize_message(sent[-1], ActuatorCommand)
            m = sim.step(np.asarray(cmd.voltage))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return ts


def bench_lockstep(n_valves, seconds, repeats, rpm, clock_rate):
    """Steps/s and CPU µs per step of each side: sim and driver processes in lock-step over DDS."""
    from pathlib import Path
    import tempfile

    import yaml
    from ctamd_runtime.network import isolate
    from ctamd_testing.domain import free_domain, release
    from ctamd_testing.process import NodeProcess, node_command, ros_env
    from ctamd_testing.ros import RosHarness
    isolate(os.environ)
    names = bench_core_names(n_valves)
    rows = []
    for rep in range(repeats):
        domain = free_domain()
        tmp = Path(tempfile.mkdtemp(prefix=f'bench_lockstep_{rep}_'))
        sim_p = {'watchdog_timeout': 30.0, 'diagnostics_period': 0.5, 'crank': {'initial_speed_rpm': float(rpm)},
                 'sensors': {'encoder_bits': 14, 'measure_velocity': False}}
        if clock_rate:
            sim_p['clock'] = {'rate_hz': float(clock_rate)}
        if names:
            sim_p['valves'] = {'names': names}
        (tmp / 'params.yaml').write_text(yaml.safe_dump({
            'sim': {'ros__parameters': sim_p},
            'driver': {'ros__parameters': {'plans': {'prefetch_rpm': [float(rpm)]}}}}))
        pf = ['--params-file', str(tmp / 'params.yaml')]
        env = ros_env(domain)
        sim = NodeProcess(node_command('ctamd_sim', 'sim'), env, tmp / 'sim.log', pf).start()
        drv = NodeProcess(node_command('ctamd_driver', 'driver'), env, tmp / 'driver.log', pf).start()
        ros = RosHarness('bench_lockstep', domain, start_parameter_services=False)
        diag = ros.diagnostics()
        try:
            def step():
                d = diag.get('ctamd_sim: plant')
                return int(d['step']) if d else -1
            if not ros.spin_until(lambda: step() > 2000, 180, alive=[sim, drv]):
                raise RuntimeError(f'no lock-step: sim {sim.tail()}\ndriver {drv.tail()}')
            k0, w0 = step(), time.perf_counter()
            c0 = _proc_cpu(sim.pid), _proc_cpu(drv.pid)
            ros.spin_until(lambda: time.perf_counter() - w0 >= seconds, seconds + 30, alive=[sim, drv])
            k_now = step()
            ros.spin_until(lambda: step() != k_now, 5, alive=[sim, drv])     # the first report after the window
            k1, w1 = step(), time.perf_counter()
            c1 = _proc_cpu(sim.pid), _proc_cpu(drv.pid)
            n = max(k1 - k0, 1)
            rows.append(dict(rate=n / (w1 - w0), sim_us=(c1[0] - c0[0]) / n * 1e6, drv_us=(c1[1] - c0[1]) / n * 1e6))
            print(f'  repeat {rep + 1}: {rows[-1]["rate"]:.0f} steps/s, CPU per step sim {rows[-1]["sim_us"]:.0f} µs, '
                  f'driver {rows[-1]["drv_us"]:.0f} µs', flush=True)
        finally:
            ros.close()
            drv.stop()
            sim.stop()
            release(domain)
    return rows


def _proc_cpu(pid):
    """CPU seconds (user + system) of a process, from /proc."""
    from pathlib import Path
    f = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')


def _report(what, ts):
    ts = np.asarray(ts[min(200, len(ts) // 5):]) * 1e6        # without the warm-up (JIT, first plans)
    print(f'{what}: mean {ts.mean():.0f} µs, median {np.median(ts):.0f} µs, p99 {np.percentile(ts, 99):.0f} µs, '
          f'max {ts.max():.0f} µs  ({1e6 / ts.mean():.0f} steps/s if it were alone)')


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--valves', type=int, default=16)
    ap.add_argument('--steps', type=int, default=4000, help='steps per part (a short run: 300)')
    ap.add_argument('--part', choices=('all', 'core', 'node', 'callback', 'lockstep'), default='all',
                    help='which benchmark to run (node = callback + lockstep)')
    ap.add_argument('--repeats', type=int, default=3, help='lock-step: repeats (medians)')
    ap.add_argument('--seconds', type=float, default=6.0, help='lock-step: wall window per repeat')
    ap.add_argument('--rpm', type=float, default=6000.0, help='lock-step: engine speed held')
    ap.add_argument('--clock-rate', type=float, default=0.0, help="lock-step: the sim's clock.rate_hz (0 = its default)")
    a = ap.parse_args()
    if a.steps < 10:
        ap.error('--steps must be at least 10')
    if a.part in ('all', 'core'):
        sim, ts = bench_core(a.valves, a.steps)
        _report(f'DriverCore.step, {sim.n_valves} valves', ts)
        if a.part == 'core':
            return
        names = sim.valve_names
    else:
        from ctamd_sim.engine_sim import EngineSim
        names = bench_core_names(a.valves) or EngineSim().valve_names
    try:
        import rclpy  # noqa: F401
        import ctamd_interfaces.msg  # noqa: F401
    except ImportError:
        print('node callback: skipped (no rclpy / ctamd_interfaces; source scripts/env.sh)')
        return
    if a.part != 'lockstep':
        _report(f'DriverNode state callback, {len(names)} valves', bench_node(names, a.steps))
    if a.part in ('all', 'node', 'lockstep'):
        print(f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores', flush=True)
        rows = bench_lockstep(a.valves, a.seconds, a.repeats, a.rpm, a.clock_rate)
        med = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
        print(f'lock-step over DDS (sim + driver nodes), {len(names)} valves at {a.rpm:g} rpm: {med["rate"]:.0f} '
              f'steps/s ({med["rate"] * 50e-6:.3f}x real time at 20 kHz; median of {len(rows)}: '
              f'{", ".join(f"{r["rate"]:.0f}" for r in rows)}); CPU per step sim {med["sim_us"]:.0f} µs + driver '
              f'{med["drv_us"]:.0f} µs (the round trip is sequential: <= {1e6 / (med["sim_us"] + med["drv_us"]):.0f} '
              f'steps/s at this CPU cost, without the DDS latency)')


if __name__ == '__main__':
    main()
