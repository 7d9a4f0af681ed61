#!/usr/bin/env python3
"""Benchmark of the composed engine's step (no DDS in the loop), against the bare closed loop.

    python scripts/bench_composed.py [--rpm 6000] [--steps 2000] [--repeats 5]

Per step, CPU time (medians of ``--repeats`` runs of ``--steps`` steps, 16 valves, the
planner's Nelder–Mead plans at 6000 rpm, warm):

- bare loop: ``v = core.step(m); m = sim.step(v)`` (ctamd_driver DriverCore, ctamd_sim EngineSim);
- ComposedEngine.advance: the same loop as the lock-step pair computes it (the driver's view of
  each state, the engine state, the decimated outputs);
- the composed node's publishing of what advance returned (rclpy messages filled and
  published, nobody subscribed), at the default decimations (actuator topics every step);
- ComposedEngine.advance with engine/state and /clock every 20 steps and no actuator traces: the
  19 steps between run in the compiled loop (Python per event only).

Also the real-time factor each gives (simulated s per CPU s).  Run after
``source scripts/env.sh``.
"""
import argparse
import dataclasses
import os
import statistics
import time


def _pair(rpm):
    from ctamd_driver.driver_core import DriverConfig, DriverCore
    from ctamd_driver.plans import Plan
    from ctamd_model import SuiteParams
    from ctamd_sim import EngineSim
    from ctamd_testing.plans import plans_dir, solved_plan
    sim = EngineSim({'crank.initial_speed_rpm': rpm, 'sensors.encoder_bits': 14, 'sensors.measure_velocity': False})
    core = DriverCore(sim.valve_names, sim.suite, DriverConfig(dt=sim.dt))
    for d in ('open', 'close'):
        p = Plan.from_arrays(**solved_plan(SuiteParams(), 6000.0, d, 'intake', cache_dir=plans_dir()))
        core.add_plan(p)
        core.add_plan(dataclasses.replace(p, valve_kind='exhaust'))
    return core, sim


def _cpu(fn, steps):
    t = time.process_time()
    fn(steps)
    return (time.process_time() - t) / steps


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--rpm', type=float, default=6000.0)
    ap.add_argument('--steps', type=int, default=2000)
    ap.add_argument('--repeats', type=int, default=5)
    a = ap.parse_args()
    from ctamd_bringup.composed import ComposedEngine

    core, sim = _pair(a.rpm)
    state = {'m': sim.measurement}

    def bare(n):
        m = state['m']
        for _ in range(n):
            m = sim.step(core.step(m))
        state['m'] = m

    bare(400)
    t_bare = [_cpu(bare, a.steps) for _ in range(a.repeats)]

    eng = ComposedEngine(*_pair(a.rpm))
    eng.advance(400)
    t_adv = [_cpu(eng.advance, a.steps) for _ in range(a.repeats)]

    from ctamd_bringup.composed import Every
    fast = ComposedEngine(*_pair(a.rpm), every=Every(actuator=0, engine=20, joints=0, controller=0, clock=20))
    fast.advance(400)
    t_fast = [_cpu(fast.advance, a.steps) for _ in range(a.repeats)]

    import rclpy
    from ctamd_runtime.network import isolate
    isolate(os.environ)
    rclpy.init()
    from ctamd_bringup.composed_node import ComposedNode
    node = ComposedNode([])
    slices = [eng.advance(a.steps) for _ in range(a.repeats)]

    def publish(sl):
        t = time.process_time()
        for rec in sl.steps:
            node._publish(rec)
        return (time.process_time() - t) / a.steps
    t_pub = [publish(sl) for sl in slices]
    node.destroy_node()
    rclpy.shutdown()

    dt = sim.dt
    print(f'16 valves, {a.rpm:g} rpm, {a.steps} steps x {a.repeats} (medians, CPU time per step)')
    for name, ts in (('bare loop (core.step + sim.step)', t_bare), ('ComposedEngine.advance', t_adv),
                     ('node publishing (default decimations)', t_pub),
                     ('advance, engine/clock every 20, no traces', t_fast)):
        med = statistics.median(ts)
        print(f'  {name:<40} {med * 1e6:8.1f} us  ({dt / med:6.3f}x real time alone)')
    total = statistics.median(t_adv) + statistics.median(t_pub)
    print(f'  {"composed node (advance + publishing)":<40} {total * 1e6:8.1f} us  ({dt / total:6.3f}x real time)')
    print(f'  advance / bare loop: {statistics.median(t_adv) / statistics.median(t_bare):.3f}')


if __name__ == '__main__':
    main()
