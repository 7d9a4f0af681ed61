#!/usr/bin/env python3
"""Benchmark ctamd_sim: lock-step steps/s over ROS (1 and 16 valves) and the
in-process real-time factor (16 valves, 20 kHz, RK4 sub-steps).

    source scripts/env.sh
    python scripts/bench_sim.py                  # everything, 3 repeats, medians
    python scripts/bench_sim.py --only inproc    # no ROS needed
    python scripts/bench_sim.py --repeats 5 --seconds 5 --json out.json

Lock-step over ROS: the sim runs as a subprocess (installed sim, else
``python -m ctamd_sim.sim_node``) in a free ROS domain on localhost; a minimal
driver node in this process answers each ActuatorState k with the command of
step k at once (preallocated message, a fixed voltage).  Steps/s = steps
advanced in a wall window after a warm-up.  Reported with the sim's and the
driver's CPU share, so it is visible which side bounds the loop.

In-process: EngineSim.step on a profile that keeps valves moving (each valve
pulled off its contact once per simulated 20 ms), wall and CPU time; the
real-time factor is simulated seconds per wall second.  On a shared machine
wall time includes waiting for a core: CPU time is the cleaner figure.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np


def moving_profile(sim, k):
    """Pull every valve off its contact once per 400 steps (staggered), otherwise float."""
    n = sim.n_valves
    s = sim.drive_params.current_sign
    v = np.full(n, -s * sim.drive_params.bus_voltage)     # one-sign: demagnetise/float; H-bridge: brake
    phase = (k + 25 * np.arange(n)) % 400
    v[phase < 8] = s * sim.drive_params.bus_voltage
    return v


def bench_inproc(n_steps, repeats, cfg):
    from ctamd_sim import EngineSim
    out = []
    EngineSim(cfg).step(np.zeros(16))      # compile / load the numba cache outside the timing
    for _ in range(repeats):
        sim = EngineSim(cfg)
        volts = [moving_profile(sim, k) for k in range(n_steps)]
        w0, c0 = time.perf_counter(), time.process_time()
        for v in volts:
            sim.step(v)
        w, c = time.perf_counter() - w0, time.process_time() - c0
        row = dict(wall_us_per_step=w / n_steps * 1e6, cpu_us_per_step=c / n_steps * 1e6,
                   rtf_wall=n_steps * sim.dt / w, rtf_cpu=n_steps * sim.dt / c, impacts=sim.impact_total)
        if sim.backend == 'numba' and not sim.drive.pwm:
            # the integrator alone (drive + RK4 sub-steps + located events), without the
            # Measurement / sensors / bookkeeping of EngineSim.step
            sim.reset()
            inner = sim.stepper.step
            spent = [0.0]

            def timed(*a, **k):
                t = time.process_time()
                r = inner(*a, **k)
                spent[0] += time.process_time() - t
                return r
            sim.stepper.step = timed
            for v in volts:
                sim.step(v)
            row['integrator_cpu_us_per_step'] = spent[0] / n_steps * 1e6
            row['integrator_rtf_cpu'] = n_steps * sim.dt / spent[0]
        out.append(row)
    return out


def bench_ros(n_valves, seconds, repeats, substeps, backend='auto', lean=False):
    import yaml
    from ctamd_interfaces.msg import ActuatorCommand, ActuatorState
    from rclpy.parameter import Parameter

    from ctamd_sim.sim_node import LOCKSTEP_QOS
    from ctamd_runtime.network import isolate
    from ctamd_testing.domain import free_domain, release
    from ctamd_testing.process import NodeProcess, node_command, ros_env
    from ctamd_testing.ros import RosHarness

    results = []
    for rep in range(repeats):
        domain = free_domain()
        isolate(os.environ)
        params = {'substeps': substeps, 'watchdog_timeout': 30.0, 'backend': backend}
        if lean:
            params.update(parameter_services=False, start_type_description_service=False)
        if n_valves == 1:
            params['valves'] = {'names': ['cyl1_intake_a']}
        tmp = Path(os.environ.get('TMPDIR', '/tmp')) / f'bench_sim_{os.getpid()}_{n_valves}_{rep}'
        tmp.mkdir(parents=True, exist_ok=True)
        pf = tmp / 'params.yaml'
        pf.write_text(yaml.safe_dump({'sim': {'ros__parameters': params}}))
        proc = NodeProcess(node_command('ctamd_sim', 'sim'), ros_env(domain),
                           tmp / 'sim.log', ['--params-file', str(pf)]).start()
        # a lean stand-in driver: no parameter / type-description services in its wait set
        ros = RosHarness('bench_driver', domain, start_parameter_services=False,
                         parameter_overrides=[Parameter('start_type_description_service', value=False)])
        ex = ros.executor
        cmd = ActuatorCommand()
        cmd.voltage = [0.0] * n_valves
        pub = ros.publisher(ActuatorCommand, 'actuator/command', LOCKSTEP_QOS)
        last = [-1]

        def on_state(msg):
            cmd.step = msg.step
            pub.publish(cmd)
            last[0] = msg.step

        ros.subscribe(ActuatorState, 'actuator/state', on_state, LOCKSTEP_QOS)
        try:
            deadline = time.monotonic() + 90
            while last[0] < 200 and time.monotonic() < deadline and proc.alive():
                ex.spin_once(timeout_sec=0.1)
            if last[0] < 200:
                raise RuntimeError(f'sim did not start lock-step: {proc.log()[-2000:]}')
            k0, w0, c0 = last[0], time.perf_counter(), time.process_time()
            sim_cpu0 = _proc_cpu(proc.proc.pid)
            t_end = w0 + seconds
            while time.perf_counter() < t_end:
                ex.spin_once(timeout_sec=0.1)
            k1, w1, c1 = last[0], time.perf_counter(), time.process_time()
            sim_cpu1 = _proc_cpu(proc.proc.pid)
            rate = (k1 - k0) / (w1 - w0)
            steps = max(k1 - k0, 1)
            results.append(dict(steps_per_s=rate, driver_cpu_share=(c1 - c0) / (w1 - w0),
                                sim_cpu_share=(sim_cpu1 - sim_cpu0) / (w1 - w0),
                                sim_cpu_us_per_step=(sim_cpu1 - sim_cpu0) / steps * 1e6,
                                driver_cpu_us_per_step=(c1 - c0) / steps * 1e6))
        finally:
            ros.close()
            proc.stop()
            release(domain)
    return results


def _proc_cpu(pid):
    """CPU seconds (user+sys) of a process, from /proc."""
    try:
        f = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')
    except (OSError, IndexError, ValueError):
        return float('nan')


def median_of(rows, key):
    return statistics.median(r[key] for r in rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--only', choices=('ros', 'inproc'), help='run one part only')
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--seconds', type=float, default=4.0, help='wall window per ROS measurement')
    ap.add_argument('--steps', type=int, default=4000, help='in-process steps per repeat')
    ap.add_argument('--substeps', type=int, default=4)
    ap.add_argument('--backend', default='both', choices=('numpy', 'numba', 'both'),
                    help="integrator backend(s) to measure ('both' skips numba when it is not installed)")
    ap.add_argument('--json', help='also write the results here')
    a = ap.parse_args(argv)
    res = {'load_average': os.getloadavg(), 'cpus': os.cpu_count(), 'substeps': a.substeps}
    print(f'load average {res["load_average"][0]:.2f} on {res["cpus"]} cores; RK4 sub-steps {a.substeps}')
    from ctamd_sim import _kernel
    backends = [b for b in (('numpy', 'numba') if a.backend == 'both' else (a.backend,))
                if b != 'numba' or _kernel.available()]
    print('numba', 'available' if _kernel.available() else 'not installed (numpy backend only)')
    for be in backends if a.only in (None, 'inproc') else ():
        rows = bench_inproc(a.steps, a.repeats, {'substeps': a.substeps, 'backend': be})
        res[f'inproc_{be}_16'] = rows
        print(f'in-process ({be:5s}), 16 valves, dt 50 µs (20 kHz), {a.substeps} sub-steps: '
              f'{median_of(rows, "wall_us_per_step"):.0f} µs/step wall '
              f'({median_of(rows, "cpu_us_per_step"):.0f} µs CPU) -> real-time factor '
              f'{median_of(rows, "rtf_wall"):.3f} wall, {median_of(rows, "rtf_cpu"):.3f} CPU '
              f'(median of {a.repeats}; target >= 10)')
        if 'integrator_rtf_cpu' in rows[0]:
            print(f'    of which the integrator (drive + RK4 + events): '
                  f'{median_of(rows, "integrator_cpu_us_per_step"):.1f} µs CPU -> real-time factor '
                  f'{median_of(rows, "integrator_rtf_cpu"):.1f}; the rest is Python per-step bookkeeping '
                  f'(Measurement, sensors, landing flags)')
    if a.only in (None, 'ros'):
        for be, n in ((be, n) for be in backends for n in (1, 16)):
            rows = bench_ros(n, a.seconds, a.repeats, a.substeps, be)
            res[f'ros_{be}_{n}'] = rows
            print(f'lock-step over ROS ({be:5s}), {n:2d} valve(s): '
                  f'{median_of(rows, "steps_per_s"):.0f} steps/s '
                  f'(median of {a.repeats}: {", ".join(f"{r["steps_per_s"]:.0f}" for r in rows)}); '
                  f'CPU share sim {median_of(rows, "sim_cpu_share"):.2f}, '
                  f'driver {median_of(rows, "driver_cpu_share"):.2f}; CPU per step sim '
                  f'{median_of(rows, "sim_cpu_us_per_step"):.0f} µs + driver '
                  f'{median_of(rows, "driver_cpu_us_per_step"):.0f} µs '
                  f'(=> <= {1e6 / (median_of(rows, "sim_cpu_us_per_step") + median_of(rows, "driver_cpu_us_per_step")):.0f}'
                  f' steps/s on idle cores) (target >= 1000 with 16)')
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
