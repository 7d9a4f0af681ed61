"""`engine --trace` in the composed engine with windows made where the messages are made (issue 11):
the composed node publishes actuator/state and actuator/command at full rate only in the windows
(every Nth valve event, by the recorder's rule), decimated elsewhere, so its compiled loop runs; the
recorder, given the same windows, keeps what arrives; the analysis' window-by-window cross-check of the
driver's events still finds its transitions in the bag and agrees with them.
"""
import subprocess

import numpy as np
import pytest

from ctamd_bringup.analysis import cross_check, full_rate_segments, load_run, match_events, recompute_events
from ctamd_testing.process import executable_path, ros_env

TRACE = 'time_s,speed_rpm\n0,1500\n0.5,1500\n1.2,3000\n2.0,3000\n'
DURATION = 2.0
DT = 50e-6
EVERY = 200                 # a window around every 200th valve event
PRE = POST = 5e-3           # the window parameters' defaults
DECIMATE = 0.01


@pytest.fixture(scope='module')
def trace_run(tmp_path_factory, engine_yaml):
    d = tmp_path_factory.mktemp('trace_windows')
    (d / 'short.csv').write_text(TRACE)
    cmd = [str(executable_path('ctamd_bringup', 'engine')), '--trace', str(d / 'short.csv'), '--windows', str(EVERY),
           '--params', str(engine_yaml), '--out', str(d / 'run'), '--timeout', '1500']
    proc = subprocess.run(cmd, env=ros_env(), capture_output=True, text=True, timeout=1700)
    (d / 'engine.out').write_text(proc.stdout + proc.stderr)
    print(proc.stdout[-4000:])        # shown when the test fails
    return proc, d / 'run' / 'nelder_mead'


@pytest.mark.timeout(1800)
def test_full_rate_actuator_messages_only_in_windows_and_the_cross_check_holds(trace_run):
    proc, run_dir = trace_run
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    engine_yaml = (run_dir / 'engine.yaml').read_text()
    assert 'composed:' in engine_yaml and 'window_every_n_events: 200' in engine_yaml
    run = load_run(run_dir / 'bag')
    steps = run.t.size
    assert steps == run.counts['/actuator/command'] and steps < 0.3 * DURATION / DT, steps
    # the windows the driver's events call for: every EVERY-th valve event, in the order they were sent
    events = _events(run_dir / 'bag')
    assert len(events) == len(run.reported) > 3 * EVERY
    win = [(a - PRE, b + POST) for a, b in events[::EVERY]]
    t = run.t
    inside, near = np.zeros(t.shape, bool), np.zeros(t.shape, bool)
    for a, b in win:
        inside |= (t >= a - 1e-9) & (t <= b + 1e-9)
        near |= (t >= a - 1.5 * DT) & (t <= b + 1.5 * DT)    # (a decimated message may be a window's neighbour)
    # every message one step from the next is in a window; outside them one per 10 ms at most
    gaps = np.diff(t)
    full = np.concatenate(([False], gaps < 1.5 * DT)) | np.concatenate((gaps < 1.5 * DT, [False]))
    assert full.sum() > 0.9 * inside.sum() > 0
    assert np.all(near[full]), t[full & ~near][:5]
    out = t[~inside]
    assert out.size > 0 and np.all(np.diff(np.floor(out / DECIMATE + 1e-6)) >= 1)
    # each window holds its full-rate stretch: at least as long as the event it was made for
    segs = full_rate_segments(t)
    assert len(segs) >= len(win) * 0.8
    # the analysis' cross-check: transitions whole in a window are recomputed and agree with the driver's reports
    pairs = match_events(run.reported, recompute_events(run))
    check = cross_check(pairs)
    assert check['pairs'] >= len(win) // 2, check
    assert check['t_5_95_s'] < 2 * DT and check['ohmic_loss_rel'] < 0.05, check
    assert 'max differences' in proc.stdout and 'full-rate windows' in proc.stdout


def _events(bag):
    """(left its contact, landed) of each valve_events message, in the bag's order (the driver's)."""
    from ctamd_bringup.bag_io import open_reader
    out = []
    with open_reader(bag) as r:
        for conn, _, raw in r.messages():
            if conn.topic.lstrip('/').endswith('valve_events'):
                m = r.deserialize(raw, conn.msgtype)
                out.append((m.start.sec + m.start.nanosec * 1e-9, m.header.stamp.sec + m.header.stamp.nanosec * 1e-9))
    return out
