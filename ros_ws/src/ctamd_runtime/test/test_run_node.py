"""run_node between real processes: Ctrl-C and SIGTERM at random moments exit 0, cleanly.

A busy node publishes from a 2 kHz timer, so the signal lands wherever the
main thread is; the exit code, the absence of a traceback and the on_exit hook
are checked each time, and the configuration-error, crash and finished paths
once each.
"""
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ctamd_testing.domain import free_domain, release
from ctamd_testing.process import ros_env

pytest.importorskip('rclpy')
pytest.importorskip('std_msgs.msg')
NODE = Path(__file__).with_name('busy_node.py')


def start(mode, env):
    return subprocess.Popen([sys.executable, str(NODE), mode], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def wait_running(p, ros, timeout=60.0):
    """The node runs once its first 'count' message arrives."""
    from std_msgs.msg import UInt64
    got = []
    sub = ros.subscribe(UInt64, 'count', got.append, 10)
    try:
        if not ros.spin_until(lambda: got or p.poll() is not None, timeout) or not got:
            p.kill()
            raise AssertionError('the node did not start:\n' + p.communicate()[0])
    finally:
        ros.node.destroy_subscription(sub)


def finish(p, timeout=30.0):
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, _ = p.communicate()
        raise AssertionError('the node did not exit:\n' + out)
    return p.returncode, out


@pytest.fixture(scope='module')
def domain():
    d = free_domain()
    yield d
    release(d)


@pytest.fixture(scope='module')
def env(domain):
    return ros_env(domain)


@pytest.fixture(scope='module')
def ros(domain):
    from ctamd_testing.ros import RosHarness
    with RosHarness('run_node_test', domain) as h:
        yield h


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM], ids=['SIGINT', 'SIGTERM'])
def test_a_signal_at_a_random_moment_exits_0(env, ros, sig):
    rng = random.Random(sig)
    for _ in range(8):
        p = start('run', env)
        wait_running(p, ros)
        time.sleep(rng.uniform(0.0, 0.3))
        os.kill(p.pid, sig)
        rc, out = finish(p)
        assert rc == 0, out
        assert 'Traceback' not in out, out
        assert '[busy] final: published=' in out        # on_exit ran, after the loop stopped


def test_configuration_error_is_a_message_and_code_2(env):
    rc, out = finish(start('bad_config', env))
    assert rc == 2, out
    assert '[busy] configuration error: rate must be > 0' in out and 'Traceback' not in out


def test_a_real_crash_exits_1_with_its_traceback(env):
    rc, out = finish(start('crash', env))        # while the node is built
    assert rc == 1, out
    assert 'RuntimeError: a real bug' in out and 'Traceback' in out


def test_a_callback_exception_is_printed_counted_and_survived(env):
    """Issue 12 item 11: three raising timer ticks; the node runs on to its end and counts them."""
    rc, out = finish(start('raise', env))
    assert rc == 0, out
    assert out.count('Traceback') == 1, out      # the first of a kind in full, later ones as one line
    assert 'RuntimeError: a callback bug at n=2000' in out and 'callback errors: 2' in out
    assert '[busy] final: published=8000 callback_errors=3' in out


def test_a_finished_node_exits_0(env):
    rc, out = finish(start('finish', env))
    assert rc == 0 and '[busy] final' in out, out


def test_a_failing_on_stop_still_shuts_down_and_destroys_the_node(env):
    """on_stop raising: the executor is still shut down (on_exit runs after it), the node destroyed;
    the exit is 1 with the traceback."""
    rc, out = finish(start('stop_raises', env))
    assert rc == 1, out
    assert 'RuntimeError: on_stop failed' in out and 'Traceback' in out, out
    assert '[busy] final: published=' in out and '[busy] destroyed' in out, out
