"""Issue 12 item 13: one ActuatorState with step 2^63 must not wedge the driver.

The sim and the driver run lock-step (no planner: the driver answers every state with its idle command).
A node in the test copies a real state, sets its step to 2^63 and publishes it once on actuator/state.
The driver must go on answering the real sim: the sim's steps keep advancing (its watchdog is set far
out of reach, so only the driver's answers move it).
"""
from __future__ import annotations

import copy

import pytest

from ctamd_testing.fixtures import rclpy_context, ros_domain  # noqa: F401
from ctamd_testing.process import NodeProcess, node_command, ros_env

pytest.importorskip('rclpy')
pytest.importorskip('ctamd_interfaces.msg')

from ctamd_interfaces.msg import ActuatorState, EngineState  # noqa: E402
from ctamd_sim.sim_node import LOCKSTEP_QOS  # noqa: E402
from ctamd_testing.ros import RosHarness  # noqa: E402

VALVES = 'cyl1_intake_a,cyl1_exhaust_a'
TIMEOUT = 90.0          # s of wall time: start-up on a loaded 2-core machine
MORE_STEPS = 300        # lock-step steps the sim must make after the bad state


@pytest.mark.timeout(300)
def test_one_state_with_step_2_pow_63_does_not_wedge_the_driver(tmp_path, ros_domain, rclpy_context):  # noqa: F811
    ros = RosHarness('attacker', context=rclpy_context)
    states, steps = [], []
    ros.subscribe(ActuatorState, 'actuator/state', states.append, LOCKSTEP_QOS)
    ros.subscribe(EngineState, 'engine/state', lambda m: steps.append(m.step), LOCKSTEP_QOS)
    bad_pub = ros.publisher(ActuatorState, 'actuator/state', LOCKSTEP_QOS)
    env = ros_env(ros_domain)
    sim = NodeProcess(node_command('ctamd_sim', 'sim'), env, tmp_path / 'sim.log',
                      ['-p', f'valves.names:=[{VALVES}]', '-p', 'watchdog_timeout:=3600.0'])
    drv = NodeProcess(node_command('ctamd_driver', 'driver'), env,
                      tmp_path / 'driver.log', ['-p', 'supervisor.stale_timeout_s:=60.0'])
    try:
        sim.start()
        drv.start()
        assert ros.spin_until(lambda: states and steps and max(steps) >= 100, TIMEOUT, alive=(sim, drv)), \
            f'lock-step never got going\n{sim.tail()}\n{drv.tail()}'
        bad = copy.deepcopy(states[-1])
        bad.step = 2 ** 63
        bad_pub.publish(bad)
        k_bad = max(steps)
        ros.spin_until(lambda: max(steps) >= k_bad + MORE_STEPS, TIMEOUT, alive=(sim, drv))
        assert max(steps) >= k_bad + MORE_STEPS, \
            f'the sim stopped at step {max(steps)} after the bad state at {k_bad}\n{drv.tail()}'
        assert sim.alive and drv.alive
    finally:
        drv.stop()
        sim.stop()
        ros.close()
