"""Issue 12 item 15: a driver stopped for 3 s (SIGSTOP, then SIGCONT) latches STALE_STATE; once the states
are back and every valve has been latched and healthy for supervisor.stale_recovery_steps states, the
fault clears by itself (no reset_faults call) and the driver reports OK again.

The sim and the driver run lock-step with no planner (the valves stay latched closed, which is what the
recovery needs); the driver's own log lines are the observable.
"""
from __future__ import annotations

import os
import signal
import time

import pytest

from ctamd_testing.fixtures import ros_domain  # noqa: F401
from ctamd_testing.process import NodeProcess, node_command, ros_env

pytest.importorskip('rclpy')

VALVES = 'cyl1_intake_a,cyl1_exhaust_a'
TIMEOUT = 90.0          # s of wall time: start-up on a loaded 2-core machine


@pytest.mark.timeout(300)
def test_a_3_s_sigstop_of_the_driver_recovers_without_a_reset(tmp_path, ros_domain):  # noqa: F811
    env = ros_env(ros_domain)
    sim = NodeProcess(node_command('ctamd_sim', 'sim'), env, tmp_path / 'sim.log',
                      ['-p', f'valves.names:=[{VALVES}]'])
    drv = NodeProcess(node_command('ctamd_driver', 'driver'), env,
                      tmp_path / 'driver.log', ['-p', 'supervisor.stale_timeout_s:=2.0'])
    try:
        sim.start()
        drv.start()
        drv.wait_for_log('driver up', TIMEOUT)
        time.sleep(5.0)                                      # lock-step running (wall clock only sets the scene)
        assert 'STALE_STATE' not in drv.log(), drv.tail()
        os.kill(drv.pid, signal.SIGSTOP)
        time.sleep(3.0)
        os.kill(drv.pid, signal.SIGCONT)
        drv.wait_for_log('STALE_STATE: no actuator state', TIMEOUT)
        line = drv.wait_for_log('STALE_STATE recovered', TIMEOUT)
        assert 'valve events resume' in line
    finally:
        if drv.alive():
            os.kill(drv.pid, signal.SIGCONT)
        drv.stop()
        sim.stop()
