#!/usr/bin/env python3
"""Benchmark of the in-process closed loop: 16 valves at 20 kHz, driver + plant, CPU time.

    source scripts/env.sh
    python scripts/bench_closed_loop.py                  # 6000 and 1500 rpm, 3 repeats, medians
    python scripts/bench_closed_loop.py --seconds 0.5 --repeats 5 --rpm 6000 3000 1500

Per speed, the same run three ways:

- **plain loop** ``v = core.step(m); m = sim.step(v)`` (DriverCore.step and EngineSim.step per step;
  both run their compiled kernels, plus the Python of one call each);
- **composed loop** ``ComposedLoop.advance`` (ctamd_bringup.composed_loop), stopping after every
  step that finishes a transition (as a node publishing each valve event would), and once more
  without stopping (``--no-stop``);

and the breakdown of the composed loop's CPU time per step: the plant kernel alone (the recorded
voltages replayed through ctamd_sim._kernel.sim_step in a compiled loop), the driver kernel (the
compiled loop minus the plant) and the Python per event (advance's time outside the compiled loop:
EventMetrics, labels, impact log, Measurement).  The real-time factor is engine seconds per CPU
second.  Plans: the planner's Nelder–Mead plans at 6000 rpm (cached like the driver tests'); they
cover every lower speed.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np


from bench_driver import _plans  # noqa: E402 - the same 6000 rpm planner plans (scripts/ is on sys.path)


def _make(rpm, plans):
    from ctamd_driver.driver_core import DriverConfig, DriverCore
    from ctamd_sim.engine_sim import EngineSim
    sim = EngineSim({'sensors.encoder_bits': 14, 'sensors.current_noise': 0.1, 'sensors.measure_velocity': False,
                     'crank.initial_speed_rpm': rpm})
    core = DriverCore(sim.valve_names, sim.suite, DriverConfig())
    for p in plans:
        core.add_plan(p)
    return sim, core


def plain(rpm, plans, steps):
    sim, core = _make(rpm, plans)
    m = sim.measurement
    c0 = time.process_time()
    for _ in range(steps):
        m = sim.step(core.step(m))
        core.pop_events()
    return time.process_time() - c0, core.counters['events']


def composed(rpm, plans, steps, stop):
    """(CPU s total, CPU s inside the compiled loop, events, voltages recorded, compiled steps)."""
    from ctamd_bringup import composed_loop as cl
    sim, core = _make(rpm, plans)
    loop = cl.ComposedLoop(core, sim)
    inner = [0.0]
    run = cl._run

    def timed(*a):
        t = time.process_time()
        r = run(*a)
        inner[0] += time.process_time() - t
        return r
    cl._run = timed
    try:
        c0 = time.process_time()
        done = 0
        while done < steps:
            done += loop.advance(steps - done, stop_on_events=stop)
            core.pop_events()
        total = time.process_time() - c0
    finally:
        cl._run = run
    return total, inner[0], core.counters['events'], loop.compiled_steps


def plant_only(rpm, plans, steps):
    """CPU s of the plant kernel alone over the run's voltages (replayed in a compiled loop)."""
    from ctamd_model.jit import njit
    from ctamd_sim import _kernel as sk
    sim, core = _make(rpm, plans)
    # record the run's commands with the plain loop's driver
    m, vs = sim.measurement, np.zeros((steps, sim.n_valves))
    for k in range(steps):
        vs[k] = core.step(m)
        m = sim.step(vs[k])
        core.pop_events()
    sim.reset()
    replay = _replay(njit, sk.sim_step)
    sim.compiled_begin()
    fs = sim._fast
    replay(vs[:1].copy(), sim.compiled_args(), fs.n_ilog, fs.n_rlog)     # compile
    sim.reset()
    sim.compiled_begin()
    fs = sim._fast
    se = sim.sensors
    se.noise = se.rng.standard_normal((steps + 1, sim.n_valves))    # (no refill inside the replay)
    args = sim.compiled_args()
    c0 = time.process_time()
    replay(vs, args, fs.n_ilog, fs.n_rlog)
    return time.process_time() - c0


_REPLAY = {}


def _replay(njit, sim_step):
    if 'f' not in _REPLAY:
        @njit
        def replay(vs, sargs, n_ilog, n_rlog):
            for k in range(vs.shape[0]):
                n_ilog[0] = 0          # (the log is not read here)
                n_rlog[0] = 0
                sim_step(vs[k], *sargs)
        _REPLAY['f'] = replay
    return _REPLAY['f']


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--rpm', type=float, nargs='+', default=[6000.0, 1500.0])
    ap.add_argument('--seconds', type=float, default=0.4, help='engine time per run')
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--plain-steps', type=int, default=2000, help='steps of the (slower) plain loop per run')
    a = ap.parse_args()
    plans = _plans()
    dt = 50e-6
    steps = int(round(a.seconds / dt))
    print(f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; 16 valves, 20 kHz; '
          f'{a.seconds:g} s of engine time per run, median of {a.repeats}')
    composed(6000.0, plans, 50, True)      # compile / load the kernels outside the timing
    for rpm in a.rpm:
        pl = [plain(rpm, plans, a.plain_steps) for _ in range(a.repeats)]
        cs = [composed(rpm, plans, steps, True) for _ in range(a.repeats)]
        cn = [composed(rpm, plans, steps, False) for _ in range(a.repeats)]
        pk = [plant_only(rpm, plans, steps) for _ in range(a.repeats)]
        med = statistics.median
        us = lambda s, n=steps: s / n * 1e6   # noqa: E731
        p_us = med(us(t, a.plain_steps) for t, _ in pl)
        c_us = med(us(r[0]) for r in cs)
        n_us = med(us(r[0]) for r in cn)
        inner_us = med(us(r[1]) for r in cs)
        plant_us = med(us(t) for t in pk)
        events = cs[0][2]
        print(f'\n{rpm:.0f} rpm ({events} events in {a.seconds:g} s):')
        print(f'  plain loop (DriverCore.step + EngineSim.step): {p_us:7.1f} µs/step -> real-time factor '
              f'{dt * 1e6 / p_us:6.2f} (CPU)')
        print(f'  composed loop, stopping at each event:         {c_us:7.2f} µs/step -> real-time factor '
              f'{dt * 1e6 / c_us:6.2f} (CPU; target >= 20)')
        print(f'  composed loop, not stopping:                   {n_us:7.2f} µs/step -> real-time factor '
              f'{dt * 1e6 / n_us:6.2f} (CPU)')
        print(f'  per step: plant kernel {plant_us:.2f} µs + driver kernel {max(inner_us - plant_us, 0):.2f} µs '
              f'+ Python per event {c_us - inner_us:.2f} µs ({(c_us - inner_us) * steps / max(events, 1):.0f} µs '
              f'per event) = {c_us:.2f} µs; compiled steps {cs[0][3]} of {steps}')


if __name__ == '__main__':
    main()
