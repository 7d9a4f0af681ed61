"""NodeProcess: the log, the SIGINT → SIGTERM → SIGKILL escalation by PID, waiting for a log line."""
import signal
import sys
import textwrap

import pytest

from ctamd_testing.process import NodeProcess, final_counters, ros_env


def child(tmp_path, code, **kw):
    notes = []
    script = tmp_path / 'child.py'
    script.write_text(textwrap.dedent(code))
    return NodeProcess([sys.executable, str(script)], ros_env(17), tmp_path / 'child.log', echo=notes.append,
                       name='child', **kw), notes


def test_ros_env_keeps_discovery_on_this_machine():
    from ctamd_runtime.network import refusal
    env = ros_env(17, {'X': '1'})
    assert refusal(env) is None and env['ROS_DOMAIN_ID'] == '17'      # the loopback profile, checked
    assert env['PYTHONUNBUFFERED'] == '1' and env['X'] == '1'


def test_sigint_stops_a_well_behaved_node(tmp_path):
    p, notes = child(tmp_path, '''
        import signal, sys, time, os
        signal.signal(signal.SIGINT, lambda *a: (print('[child] final: n=3 ok=yes', flush=True), sys.exit(0)))
        print('ROS_DOMAIN_ID', os.environ['ROS_DOMAIN_ID'], flush=True)
        print('[child] ready', flush=True)
        time.sleep(60)
    ''')
    with p:
        assert p.wait_for_log(r'\] ready', 30.0) == '[child] ready'
        assert p.alive()
    assert p.returncode == 0 and notes == []
    assert 'ROS_DOMAIN_ID 17' in p.log()
    assert final_counters(p.log(), 'child') == {'n': 3}


def test_a_node_ignoring_sigint_and_sigterm_is_killed(tmp_path):
    p, notes = child(tmp_path, '''
        import signal, time
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print('[child] ready', flush=True)
        time.sleep(60)
    ''')
    p.start()
    p.wait_for_log('ready', 30.0)
    assert p.stop(sigint_timeout=0.2, sigterm_timeout=0.2) == -signal.SIGKILL
    assert notes == ['child ignored SIGINT; escalating', 'child ignored SIGTERM; escalating']


def test_wait_for_log_reports_an_early_exit_with_the_log_tail(tmp_path):
    p, _ = child(tmp_path, '''
        print('[child] presolve 1/2', flush=True)
        raise SystemExit(3)
    ''')
    shown = []
    p.start()
    with pytest.raises(RuntimeError, match=r'child exited \(code 3\) before logging /done/:\n    \[child\] presolve'):
        p.wait_for_log('done', 30.0, progress='presolve', echo=shown.append)
    assert shown == ['[child] presolve 1/2']


def test_append_keeps_the_earlier_log(tmp_path):
    for n in (1, 2):
        p, _ = child(tmp_path, f'print("run {n}")', append=True)
        p.start().wait(30)
    assert p.log() == 'run 1\nrun 2\n'


def test_sigterm_comes_only_after_run_nodes_grace_period(tmp_path):
    """A node still cleaning up after SIGINT gets run_node's whole grace period (GRACE_S) before the
    SIGTERM that would force its exit (it came at 10 s, past the 8 s grace, cutting the clean-up short)."""
    from ctamd_runtime.grace import GRACE_S
    p, _notes = child(tmp_path, '''
        import signal, sys, time
        t = {}
        signal.signal(signal.SIGINT, lambda *a: t.setdefault('int', time.monotonic()))
        signal.signal(signal.SIGTERM, lambda *a: (print(f'[child] SIGTERM {time.monotonic() - t["int"]:.1f} s '
                                                        'after SIGINT', flush=True), sys.exit(0)))
        print('[child] up', flush=True)
        while True:
            time.sleep(0.05)
    ''')
    p.start()
    p.wait_for_log(r'\[child\] up', 30.0)
    assert p.stop() == 0, p.log()
    after = float(p.log().split('SIGTERM ')[1].split(' s')[0])
    assert after >= GRACE_S + 5.0, p.log()
