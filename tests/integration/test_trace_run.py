"""The main job on a drive-cycle trace (issue 11): `engine --trace FILE` plays it, records the
full-rate topics only in windows, and reports the energy per speed band.

The trace is short in engine time (half a second: the separate nodes in lock-step run far below
real time); the shipped 600 s trace is the same code path (scripts/run_trace.sh).
"""
import csv
import subprocess

import pytest

from ctamd_bringup.analysis import load_run
from ctamd_testing.process import executable_path, ros_env

TRACE = 'time_s,speed_rpm\n0,1500\n0.15,1500\n0.3,3000\n0.5,3000\n'
DURATION = 0.5
STEPS = int(DURATION * 20000)


@pytest.fixture(scope='module')
def trace_run(tmp_path_factory, engine_yaml):
    d = tmp_path_factory.mktemp('trace')
    (d / 'short.csv').write_text(TRACE)
    cmd = [str(executable_path('ctamd_bringup', 'engine')), '--trace', str(d / 'short.csv'), '--windows', '64',
           '--params', str(engine_yaml), '--out', str(d / 'run'), '--timeout', '1500']
    proc = subprocess.run(cmd, env=ros_env(), capture_output=True, text=True, timeout=1700)
    (d / 'engine.out').write_text(proc.stdout + proc.stderr)
    print(proc.stdout[-4000:])        # shown when the test fails
    return proc, d / 'run' / 'nelder_mead'


@pytest.mark.timeout(1800)
def test_a_trace_run_is_windowed_and_its_energy_is_reported_per_band(trace_run):
    proc, run_dir = trace_run
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    out = proc.stdout
    assert 'real-time factor' in out and f'/{DURATION:.2f} s engine' in out          # the progress bar
    run = load_run(run_dir / 'bag')
    # windowed: full rate only around every 64th event (about 4 windows of ~25 ms) and decimated between
    n_state = run.counts['/actuator/state']
    assert 0 < n_state < 0.5 * STEPS, n_state
    assert 'full-rate windows' in out and 'max differences' in out
    with open(run_dir / 'analysis' / 'bands.csv') as f:
        bands = {r['band']: r for r in csv.DictReader(f)}
    with open(run_dir / 'analysis' / 'events.csv') as f:
        events = list(csv.DictReader(f))
    total = bands['total']
    # the analysis ends at the trace's end, timed from its first command (the sim ran on while the main job
    # stopped it)
    end = run.profile_start + DURATION
    assert 0 <= run.profile_start < 0.1
    assert int(total['events']) == len(events) == len([e for e in run.reported if e.t_start < end]) > 0
    assert float(total['supply_energy_J']) == pytest.approx(sum(float(e['supply_energy']) for e in events))
    assert float(total['time_s']) == pytest.approx(DURATION, rel=0.05)
    # 1500 rpm then 3000 rpm: the low and mid bands hold every event and all the time
    low, mid = bands['low 1000-2500'], bands['mid 2500-4000']
    assert int(low['events']) + int(mid['events']) == len(events) and int(mid['events']) > 0
    assert float(low['time_s']) + float(mid['time_s']) == pytest.approx(float(total['time_s']))
    assert float(mid['mean_power_W']) > 0
    assert (run_dir / 'analysis' / 'energy_vs_time.png').stat().st_size > 10_000
