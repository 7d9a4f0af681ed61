"""The whole suite between real processes, as the main job runs it (issue 6)."""
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from ctamd_bringup.analysis import load_run, match_events, recompute_events
from ctamd_bringup.engine import run_once
from ctamd_testing.process import final_counters

PROFILE = '1500:0.09,3000:0.06,6000:0.09'


@pytest.fixture(scope='module')
def sweep(tmp_path_factory, engine_yaml):
    run_dir = tmp_path_factory.mktemp('sweep')
    outcome, bag = run_once(run_dir, profile=PROFILE, method='nelder_mead', topology=None,
                            params=engine_yaml, timeout=900)
    assert outcome == 'done', (run_dir / 'logs').iterdir() and outcome
    return load_run(bag), bag


def test_every_event_at_1500_3000_6000_rpm_is_within_the_limits(sweep):
    run, _ = sweep
    evs = run.reported
    speeds = {round(e.speed_rpm / 500) * 500 for e in evs}
    assert {1500, 3000, 6000} <= speeds, speeds
    bad = [e for e in evs if not e.ok]
    assert not bad, bad[:3]
    assert all(e.t_5_95 <= 3.5e-3 * 6000 / e.speed_rpm for e in evs)
    assert all(e.landing_velocity <= 0.3 for e in evs)
    assert len(evs) >= 32


def test_driver_reports_agree_with_the_bag_analysis(sweep):
    run, _ = sweep
    measured = recompute_events(run)
    pairs = match_events(run.reported, measured)
    assert len(pairs) == len(run.reported)                               # every report is in the trace
    # and every transition in the trace was reported, but those the run's end
    # cut off before the driver's report (it reports once the valve has settled)
    unreported = [m for m in measured if all(m is not b for _, b in pairs)]
    assert all(m.t_start > run.t[-1] - 8e-3 for m in unreported), unreported
    for r, m in pairs:
        assert r.t_5_95 == pytest.approx(m.t_5_95, abs=60e-6)            # one control step
        assert r.landing_velocity == pytest.approx(m.landing_velocity, abs=0.02)
        assert r.ohmic_loss == pytest.approx(m.ohmic_loss, rel=0.03, abs=2e-4)


def test_no_lock_step_step_was_missed(sweep):
    run, bag = sweep
    from rosbags.highlevel import AnyReader
    steps, cmd_steps = [], []
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic in ('/actuator/state', '/actuator/command')]
        for c, _, raw in r.messages(connections=conns):
            (steps if c.topic == '/actuator/state' else cmd_steps).append(r.deserialize(raw, c.msgtype).step)
    u = np.unique(steps)
    assert u[0] == 0 and np.all(np.diff(u) == 1)                         # every step, in order
    # each one answered, but the last: the run stopped while the sim waited for it
    assert set(u.tolist()) - set(cmd_steps) <= {int(u[-1])} and set(cmd_steps) <= set(u.tolist())
    dt = np.diff(run.t[np.unique(run.t, return_index=True)[1]])
    assert np.allclose(dt, 50e-6, rtol=1e-6)                             # /clock-stamped, one step apart


def test_the_bag_opens_in_a_fresh_process_with_only_its_own_definitions(sweep):
    run, bag = sweep
    code = textwrap.dedent(f'''
        import sys
        assert 'ctamd_interfaces' not in sys.modules
        from pathlib import Path
        from rosbags.highlevel import AnyReader
        with AnyReader([Path({str(bag)!r})]) as r:
            counts = {{}}
            for c, t, raw in r.messages():
                r.deserialize(raw, c.msgtype)
                counts[c.topic] = counts.get(c.topic, 0) + 1
            for c in r.connections:
                print(c.topic, counts.get(c.topic, 0), c.msgcount)
    ''')
    # No ROS environment at all: nothing but the bag's stored definitions.
    env = {'PATH': os.environ['PATH'], 'HOME': os.environ.get('HOME', '/tmp')}
    out = subprocess.run([sys.executable, '-S', '-c', 'import site; site.main();' + code], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    rows = [ln.split() for ln in out.stdout.splitlines()]
    got = {t: (int(n), int(m)) for t, n, m in rows}
    assert all(n == m for n, m in got.values())                          # decoded == indexed
    for topic in ('/actuator/state', '/actuator/command', '/engine/state', '/valve_events'):
        assert got[topic][0] > 0
    # What was published, by the publishers' own final counters (their logs):
    # every state the sim sent (re-sends of a state waiting for its command
    # included) and every command and event the driver sent is in the bag.
    # A bag may hold one message more than its publisher counted: Ctrl-C can
    # land between a publish and its count (never the other way round).
    logs = bag.parent / 'logs'
    sim = final_counters((logs / 'sim.log').read_text(), 'sim')
    drv = final_counters((logs / 'driver.log').read_text(), 'driver')
    for topic, sent in (('/actuator/state', sim['states_published']), ('/engine/state', sim['states_published']),
                        ('/actuator/command', drv['commands_published']), ('/valve_events', drv['events'])):
        assert got[topic][0] - sent in (0, 1), (topic, got[topic][0], sent)


def test_ctrl_c_on_the_main_job_leaves_a_readable_bag_and_no_stray_processes(tmp_path, engine_yaml, ros_domain):
    from ctamd_interfaces.msg import ValveEvent
    from ctamd_testing.ros import RosHarness
    exe = Path(os.environ.get('CTAMD_ROOT', Path(__file__).resolve().parents[2])) / \
        'ros_ws/install/ctamd_bringup/lib/ctamd_bringup/engine'
    out = tmp_path / 'run'
    p = subprocess.Popen([str(exe), '--profile', '6000:5.0', '--params', str(engine_yaml), '--out', str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    pids, lines = [], []
    t_end = time.monotonic() + 600
    ros = RosHarness('ctrl_c_test', ros_domain)
    events = ros.collect(ValveEvent, 'valve_events', 100)
    for line in p.stdout:
        lines.append(line)
        m = re.search(r'started (\w+) \(pid (\d+)\)', line)
        if m:
            pids.append(int(m.group(2)))
            if m.group(1) == 'speed_profile':
                break
        assert time.monotonic() < t_end, ''.join(lines)
    try:                                  # the engine is running: valves move
        assert ros.spin_until(lambda: events, 300.0), ''.join(lines)
    finally:
        ros.close()
    p.send_signal(signal.SIGINT)
    rest, _ = p.communicate(timeout=120)
    assert p.returncode == 130, ''.join(lines) + rest
    assert 'interrupted' in rest
    for pid in pids:                      # every node the job started is gone
        assert not Path(f'/proc/{pid}').exists() or 'zombie' in Path(f'/proc/{pid}/status').read_text()
    bag = out / 'nelder_mead' / 'bag'
    assert (bag / 'metadata.yaml').exists()
    run = load_run(bag)
    assert run.t.size > 20 and run.counts["/actuator/state"] == run.t.size


def test_bag_counts_match_the_pre_redesign_golden_file(sweep):
    """Issue 9's behaviour check: this profile records the same lock-step messages as before the
    redesign (tests/golden/golden.json, counted by tests/golden/golden_runs.py:bag_counts)."""
    import importlib.util
    import json
    golden = Path(__file__).resolve().parents[1] / 'golden'
    spec = importlib.util.spec_from_file_location('golden_runs', golden / 'golden_runs.py')
    runs = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(runs)
    assert PROFILE == runs.BAG_PROFILE
    _, bag = sweep
    assert runs.bag_counts(bag) == json.loads((golden / 'golden.json').read_text())['bag_counts']
