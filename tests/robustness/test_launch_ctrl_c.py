"""Issue 12 item 1: the signals of a ``ros2 launch`` Ctrl-C end nodes with 0 and close the bag.

A terminal Ctrl-C sends SIGINT to the whole process group; launch then
forwards its own SIGINT 0–500 ms later, SIGTERM after 5 s and SIGKILL later.
These tests send exactly those sequences, by PID, to a recorder that is
writing a bag and to a busy node whose clean-up takes a while, so the later
signals land in the middle of the clean-up.
"""
from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import pytest

from ctamd_testing.process import NodeProcess, node_command, ros_env

BUSY = Path(__file__).resolve().parents[2] / 'ros_ws/src/ctamd_runtime/test/busy_node.py'
DELAYS = (0.0, 0.05, 0.15, 0.3, 0.5)      # launch's SIGINT after the terminal's
SEQUENCES = [pytest.param(signal.SIGINT, id='SIGINT-SIGINT'), pytest.param(signal.SIGTERM, id='SIGINT-SIGTERM')]
TIMEOUT = 60.0


def send(p: NodeProcess, first_then: list[tuple[float, signal.Signals]]):
    """Each (delay after the previous one, signal) to p's PID, unless it has exited."""
    for delay, sig in first_then:
        time.sleep(delay)
        if p.alive():
            p.proc.send_signal(sig)


def exit_code(p: NodeProcess, timeout: float = TIMEOUT) -> int:
    try:
        return p.wait(timeout)
    finally:
        p.stop()      # only if it hangs: the test fails anyway


def busy(tmp_path, ros_domain, *args) -> NodeProcess:
    p = NodeProcess([sys.executable, str(BUSY), *args], ros_env(ros_domain), tmp_path / 'busy.log').start()
    p.wait_for_log(r'\[busy\] spinning', TIMEOUT)
    return p


@pytest.mark.parametrize('second', SEQUENCES)
def test_a_busy_node_with_a_slow_clean_up_exits_0(tmp_path, ros_domain, second):
    for delay in DELAYS:
        p = busy(tmp_path, ros_domain, 'run', '1.0')      # on_exit works for 1 s
        send(p, [(0.0, signal.SIGINT), (delay, second)])
        rc = exit_code(p)
        assert rc == 0, f'after {delay} s: exit {rc}\n{p.log()[-3000:]}'
        assert '[busy] final: published=' in p.log() and 'Traceback' not in p.log(), p.log()[-3000:]


def test_the_full_launch_sequence_with_a_clean_up_longer_than_5_s_exits_0(tmp_path, ros_domain):
    p = busy(tmp_path, ros_domain, 'run', '6.0')
    send(p, [(0.0, signal.SIGINT), (0.3, signal.SIGINT), (5.0, signal.SIGTERM)])
    assert exit_code(p) == 0, p.log()[-3000:]
    assert '[busy] final: published=' in p.log(), p.log()[-3000:]


def test_a_later_signal_after_the_grace_period_forces_the_exit(tmp_path, ros_domain):
    from ctamd_runtime.run import GRACE_S
    p = busy(tmp_path, ros_domain, 'run', '600.0')     # a clean-up that hangs
    send(p, [(0.0, signal.SIGINT), (0.2, signal.SIGINT), (GRACE_S + 1.0, signal.SIGINT)])
    assert exit_code(p, 30.0) == 130, p.log()[-3000:]
    assert 'forced exit' in p.log(), p.log()[-3000:]


@pytest.mark.parametrize('second', SEQUENCES)
def test_the_recorder_closes_its_bag(tmp_path, ros, ros_domain, second):
    from ctamd_interfaces.msg import EngineCommand
    pub = ros.publisher(EngineCommand, 'engine/command', 100)

    def burst():
        for _ in range(50):
            pub.publish(EngineCommand(speed_rpm=3000.0))
    ros.node.create_timer(0.002, burst)
    cmd = node_command('ctamd_bringup', 'recorder', 'ctamd_bringup.recorder_node')
    for delay in DELAYS:
        bag = tmp_path / f'bag_{second.name}_{delay}'
        p = NodeProcess(cmd, ros_env(ros_domain), tmp_path / 'recorder.log',
                        ['-p', f'bag_path:={bag}', '-p', 'use_sim_time:=false']).start()
        p.wait_for_log(r'recording \d+ topics', TIMEOUT)
        ros.spin(1.0)                         # the bag fills while we publish
        p.proc.send_signal(signal.SIGINT)
        ros.spin(delay)
        if p.alive():
            p.proc.send_signal(second)
        t_end = time.monotonic() + TIMEOUT
        while p.alive() and time.monotonic() < t_end:
            ros.spin(0.05)
        rc = exit_code(p)
        assert rc == 0, f'after {delay} s: exit {rc}\n{p.log()[-3000:]}'
        assert (bag / 'metadata.yaml').is_file(), f'after {delay} s: no metadata.yaml\n{p.log()[-3000:]}'
        assert '[recorder] closed' in p.log(), p.log()[-3000:]
