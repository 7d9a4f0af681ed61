#!/usr/bin/env python3
"""Write the synthetic 600 s drive-cycle trace (engine speed against time, CSV).

    python scripts/make_trace.py [--seed 11] [--out ros_ws/src/ctamd_bringup/config/traces/drive_cycle_600s.csv]

The cycle is built from named phases in order (breakpoints, linear between them),
then sampled every ``--dt`` s; the highway phase adds a seeded, smoothed random
wander.  Same seed, same file.  Phases (simulated seconds):

-   0–40   idle at 800 rpm (small jitter), a blip to 1500 and back;
-  40–140  urban: steps between idle and 1200–3200 rpm, 4–9 s each;
- 140–220  ramps: full-throttle pulls from idle to 4000–6000 rpm over 6–12 s and
           coast-downs over 8–15 s;
- 220–480  highway: up to ~5000 rpm, then a wander between 4200 and 6000 rpm
           (random walk, low-pass filtered), with two overtaking pulls to 6000;
- 480–570  suburban: ramps and steps between 1800 and 3800 rpm;
- 570–600  slow down to idle and idle.

Speeds stay within the planner's grid (≤ 6000 rpm: a plan for n rpm serves every
speed ≤ n) and above 700 rpm.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

IDLE = 800.0
TOP = 6000.0
DEFAULT_OUT = Path(__file__).resolve().parents[1] / 'ros_ws/src/ctamd_bringup/config/traces/drive_cycle_600s.csv'


def phases(rng):
    """Breakpoints (t, rpm) of the cycle, and the highway window for the wander."""
    pts = [(0.0, IDLE), (18.0, IDLE), (19.0, 1500.0), (21.0, 1500.0), (23.0, IDLE), (40.0, IDLE)]
    t = 40.0
    while t < 140.0:                                 # urban: steps (0.2 s edges)
        hold = float(rng.uniform(4.0, 9.0))
        rpm = IDLE if rng.random() < 0.3 else float(rng.uniform(1200.0, 3200.0))
        pts += [(t + 0.2, rpm), (min(t + hold, 140.0), rpm)]
        t += hold
    pts.append((140.0, IDLE))
    t = 140.0
    while t < 212.0:                                 # pulls and coast-downs
        top = float(rng.uniform(4000.0, TOP))
        up, down = float(rng.uniform(6.0, 12.0)), float(rng.uniform(8.0, 15.0))
        pts += [(t + up, top), (t + up + 1.0, top), (min(t + up + 1.0 + down, 219.0), IDLE)]
        t = min(t + up + 1.0 + down, 219.0) + 1.0
        pts.append((t, IDLE))
    pts += [(228.0, 5000.0)]                          # on-ramp
    highway = (228.0, 480.0)
    pts += [(480.0, 4800.0)]
    t = 480.0
    while t < 565.0:                                 # suburban: ramps and steps
        rpm = float(rng.uniform(1800.0, 3800.0))
        if rng.random() < 0.5:
            pts += [(t + float(rng.uniform(3.0, 6.0)), rpm)]            # ramp
        else:
            pts += [(t + 0.2, rpm)]                                     # step
        t = pts[-1][0] + float(rng.uniform(4.0, 8.0))
        pts.append((min(t, 565.0), rpm))
        t = min(t, 565.0)
    pts += [(578.0, IDLE), (600.0, IDLE)]
    return pts, highway


def wander(rng, t, lo=4200.0, hi=TOP, tau=8.0):
    """A smoothed random walk in [lo, hi] over the times t, plus two pulls to the top."""
    dt = t[1] - t[0]
    x = np.empty_like(t)
    x[0], v = 5000.0, 0.0
    for i in range(1, len(t)):
        v += (-v / tau + float(rng.normal(0.0, 60.0))) * dt      # velocity: low-pass noise
        x[i] = x[i - 1] + v * dt * 10.0
        if not lo <= x[i] <= hi:                              # bounce off the band edges
            x[i] = np.clip(x[i], lo, hi)
            v = -v
    for t0 in rng.uniform(t[0] + 30.0, t[-1] - 40.0, size=2):  # overtakes: 4 s up, 5 s at the top, 6 s back
        up = np.interp(t, [t0, t0 + 4.0, t0 + 9.0, t0 + 15.0], [0.0, 1.0, 1.0, 0.0], left=0.0, right=0.0)
        x = x + up * (TOP - x)
    return x


def make(seed: int = 11, dt: float = 0.1):
    rng = np.random.default_rng(seed)
    pts, (h0, h1) = phases(rng)
    bt, bv = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
    t = np.round(np.arange(0.0, 600.0 + dt / 2, dt), 6)
    rpm = np.interp(t, bt, bv)
    hw = (t >= h0) & (t <= h1)
    w = wander(rng, t[hw])
    ramp_in = np.clip((t[hw] - h0) / 5.0, 0.0, 1.0) * np.clip((h1 - t[hw]) / 5.0, 0.0, 1.0)   # blend in and out
    rpm[hw] = (1 - ramp_in) * rpm[hw] + ramp_in * w
    idle = rpm <= IDLE + 1.0
    rpm[idle] += rng.normal(0.0, 8.0, idle.sum())               # idle jitter
    return t, np.clip(rpm, 700.0, TOP)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seed', type=int, default=11)
    ap.add_argument('--dt', type=float, default=0.1, help='row spacing, s')
    ap.add_argument('--out', type=Path, default=DEFAULT_OUT)
    a = ap.parse_args(argv)
    t, rpm = make(a.seed, a.dt)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    with open(a.out, 'w') as f:
        f.write(f'# synthetic 600 s drive cycle: scripts/make_trace.py --seed {a.seed} --dt {a.dt:g}\n')
        f.write('time_s,speed_rpm\n')
        for ti, v in zip(t, rpm):
            f.write(f'{ti:.3f},{v:.1f}\n')
    bands = [(0, 1000), (1000, 2500), (2500, 4000), (4000, 5500), (5500, 1e9)]
    share = ', '.join(f'{lo:g}-{hi:g}: {100 * np.mean((rpm >= lo) & (rpm < hi)):.0f} %' for lo, hi in bands)
    print(f'wrote {a.out}: {len(t)} rows, {rpm.min():.0f}..{rpm.max():.0f} rpm, mean {rpm.mean():.0f} rpm; '
          f'time per band {share}')


if __name__ == '__main__':
    main()
