#!/usr/bin/env python3
"""What the /clock rate costs the nodes that follow it: the suite held at one speed, /clock at 20 kHz vs 1 kHz.

    source scripts/env.sh
    python scripts/bench_clock.py [--rates 20000 1000] [--seconds 30] [--warmup 20] [--rpm 6000] [--valves 16]

For each ``clock.rate_hz`` the five nodes run as processes in a free ROS
domain on localhost, with the engine YAML's ``/**`` section
(``use_sim_time: true``, 20 kHz): recorder (a bag in a temporary folder),
planner (method ``baseline``, no dense map, no presolve: a cheap plan
answers the driver's requests, so its CPU is what it does besides solving),
sim, driver and speed_profile (the speed held at ``--rpm``).  After lock-step
has run ``--warmup`` wall seconds, each process's CPU time (/proc, user +
system) is taken over ``--seconds``; printed as % of one core and as CPU
seconds per simulated second (the lock-step rate differs between runs), with
the steps/s of the window.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

NODES = (('recorder', 'ctamd_bringup', 'recorder'), ('planner', 'ctamd_planner', 'planner'),
         ('sim', 'ctamd_sim', 'sim'), ('driver', 'ctamd_driver', 'driver'),
         ('speed_profile', 'ctamd_bringup', 'speed_profile'))
SHOWN = ('planner', 'recorder', 'speed_profile', 'driver', 'sim')


def _proc_cpu(pid: int) -> float:
    f = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf('SC_CLK_TCK')


def run(rate: float, seconds: float, warmup: float, rpm: float, valves: int) -> dict:
    import yaml
    from ctamd_runtime.network import isolate
    from ctamd_testing.domain import free_domain, release
    from ctamd_testing.process import NodeProcess, node_command, ros_env
    from ctamd_testing.ros import RosHarness
    isolate(os.environ)
    tmp = Path(tempfile.mkdtemp(prefix=f'bench_clock_{int(rate)}_'))
    names = [f'cyl{c}_{k}_a' for c in (1, 3, 4, 2) for k in ('intake', 'exhaust')][:valves] if valves < 16 else None
    sim = {'clock': {'rate_hz': float(rate)}, 'wait_for_subscribers': 2, 'diagnostics_period': 0.5,
           'watchdog_timeout': 30.0, 'crank': {'initial_speed_rpm': float(rpm)}}
    if names:
        sim['valves'] = {'names': names}
    params = {'/**': {'ros__parameters': {'use_sim_time': True, 'control_rate_hz': 20000.0}},
              'sim': {'ros__parameters': sim},
              'driver': {'ros__parameters': {'wait_for_subscribers': 2, 'plans': {'prefetch_rpm': [float(rpm)]}}},
              'planner': {'ros__parameters': {'method': 'baseline', 'presolve': False, 'map': {'enabled': False},
                                              'cache_dir': str(tmp / 'cache')}},
              'recorder': {'ros__parameters': {'bag_path': str(tmp / 'bag')}},
              'speed_profile': {'ros__parameters': {'profile': f'{rpm:g}:100000'}}}
    (tmp / 'params.yaml').write_text(yaml.safe_dump(params))
    domain = free_domain()
    env = ros_env(domain)
    procs = {}
    ros = None
    try:
        for name, pkg, exe in NODES:
            procs[name] = NodeProcess(node_command(pkg, exe), env, tmp / f'{name}.log',
                                      ['--params-file', str(tmp / 'params.yaml')]).start()
        ros = RosHarness('bench_clock', domain, start_parameter_services=False)
        diag = ros.diagnostics()

        def step():
            d = diag.get('ctamd_sim: plant')
            return int(d['step']) if d else -1
        alive = list(procs.values())
        if not ros.spin_until(lambda: step() > 0, 300, alive=alive):
            raise RuntimeError('no lock-step: ' + ' | '.join(f'{n}: {p.tail(3)}' for n, p in procs.items()))
        ros.spin(warmup)
        k0, w0 = step(), time.monotonic()
        c0 = {n: _proc_cpu(p.pid) for n, p in procs.items()}
        ros.spin(seconds)
        k1, w1 = step(), time.monotonic()
        c1 = {n: _proc_cpu(p.pid) for n, p in procs.items()}
        sim_s = max(k1 - k0, 1) * 5e-5
        return dict(rate=rate, steps_per_s=(k1 - k0) / (w1 - w0),
                    share={n: (c1[n] - c0[n]) / (w1 - w0) for n in procs},
                    per_sim_s={n: (c1[n] - c0[n]) / sim_s for n in procs})
    finally:
        if ros is not None:
            ros.close()
        for name in ('sim', 'speed_profile', 'driver', 'planner', 'recorder'):
            if name in procs:
                procs[name].stop()
        release(domain)
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--rates', type=float, nargs='+', default=[20000.0, 1000.0], help='clock.rate_hz values')
    ap.add_argument('--seconds', type=float, default=30.0, help='wall window of the CPU measurement')
    ap.add_argument('--warmup', type=float, default=20.0, help='wall seconds of lock-step before it')
    ap.add_argument('--rpm', type=float, default=6000.0)
    ap.add_argument('--valves', type=int, default=16)
    a = ap.parse_args(argv)
    print(f'load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores', flush=True)
    rows = []
    for rate in a.rates:
        r = run(rate, a.seconds, a.warmup, a.rpm, a.valves)
        rows.append(r)
        print(f'/clock at {rate:g} Hz: {r["steps_per_s"]:.0f} steps/s; CPU % of a core: '
              + ', '.join(f'{n} {r["share"][n] * 100:.0f} %' for n in SHOWN)
              + '; CPU s per simulated s: ' + ', '.join(f'{n} {r["per_sim_s"][n]:.1f}' for n in SHOWN), flush=True)
    if len(rows) >= 2:
        a0, a1 = rows[0], rows[-1]
        print(f'CPU per simulated second, {a1["rate"]:g} Hz / {a0["rate"]:g} Hz: '
              + ', '.join(f'{n} {a1["per_sim_s"][n] / max(a0["per_sim_s"][n], 1e-9):.2f}x' for n in SHOWN))
    return 0


if __name__ == '__main__':
    sys.exit(main())
