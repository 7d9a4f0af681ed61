#!/usr/bin/env python3
"""Benchmark of the driver's control step (no DDS in the loop).

    python scripts/bench_driver.py [--valves 16] [--steps 4000] [--part all|core|node]

Prints, per step: DriverCore.step alone (in-process against ctamd_sim's
EngineSim, the plant's own time excluded), and the node's whole state
callback (ActuatorState message in → ActuatorCommand published).  Run it
after `source scripts/env.sh` (the core takes its constants from the built
ctamd_interfaces).  Plans are the planner's Nelder–Mead plans at 6000 rpm
(cached like the driver tests').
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
    from ctamd_interfaces.msg import ActuatorState, EngineState
    from ctamd_sim.engine_sim import EngineSim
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
            node._on_engine(e)
            s = ActuatorState()
            s.step = m.step
            s.header.stamp.sec, s.header.stamp.nanosec = int(m.time), int((m.time % 1) * 1e9)
            s.valve_names = list(sim.valve_names)
            s.theta_m, s.omega_m, s.current, s.lift, s.voltage = m.theta_m, m.omega_m, m.current, m.lift, m.voltage
            s.seated, s.at_stop = m.seated.tolist(), m.at_stop.tolist()
            s.fault = m.fault.astype(np.uint8).tolist()
            s.last_impact_velocity = m.last_impact_velocity
            s.impact_count = m.impact_count.astype(np.uint32).tolist()
            t0 = time.perf_counter()
            node._on_state(s)
            ts.append(time.perf_counter() - t0)
            m = sim.step(np.asarray(sent[-1].voltage))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return ts


def _report(what, ts):
    ts = np.asarray(ts[min(200, len(ts) // 5):]) * 1e6        # without the warm-up (JIT, first plans)
    print(f'{what}: mean {ts.mean():.0f} µs, median {np.median(ts):.0f} µs, p99 {np.percentile(ts, 99):.0f} µs, '
          f'max {ts.max():.0f} µs  ({1e6 / ts.mean():.0f} steps/s if it were alone)')


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--valves', type=int, default=16)
    ap.add_argument('--steps', type=int, default=4000, help='steps per part (a short run: 300)')
    ap.add_argument('--part', choices=('all', 'core', 'node'), default='all', help='which benchmark to run')
    a = ap.parse_args()
    if a.steps < 10:
        ap.error('--steps must be at least 10')
    if a.part != 'node':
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
    _report(f'DriverNode state callback, {len(names)} valves', bench_node(names, a.steps))


if __name__ == '__main__':
    main()
