"""Issue 12 item 9: the engine-speed command is latched (speed_profile publishes it transient-local), so a
sim and a driver that start after it was published still get it.

A node in the test publishes 4321 rpm once, latched like speed_profile, and serves a plan_trajectory
that records the requested speeds (and answers INFEASIBLE).  Then the sim and the driver start: the sim's
engine/state must track 4321 rpm and the driver must ask the planner for 4321 rpm plans.
"""
from __future__ import annotations

import pytest

from ctamd_testing.fixtures import rclpy_context, ros_domain  # noqa: F401
from ctamd_testing.process import NodeProcess, node_command, ros_env

pytest.importorskip('rclpy')
pytest.importorskip('ctamd_interfaces.msg')

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

from ctamd_interfaces.msg import EngineCommand, EngineState  # noqa: E402
from ctamd_interfaces.srv import PlanTrajectory  # noqa: E402
from ctamd_sim.sim_node import LOCKSTEP_QOS  # noqa: E402
from ctamd_testing.ros import RosHarness  # noqa: E402

RPM = 4321.0
VALVES = 'cyl1_intake_a,cyl1_exhaust_a'
TIMEOUT = 90.0          # s of wall time: start-up of two nodes on a loaded 2-core machine
# what speed_profile publishes with (written out here: the test must not trust the shared definition)
LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.mark.timeout(300)
def test_a_late_sim_and_driver_get_the_latched_speed(tmp_path, ros_domain, rclpy_context):  # noqa: F811
    ros = RosHarness('speed_source', context=rclpy_context)
    requested = []

    def plan(req, resp):
        requested.append(req.engine_speed_rpm)
        resp.code, resp.message = PlanTrajectory.Response.INFEASIBLE, 'test planner plans nothing'
        return resp

    ros.node.create_service(PlanTrajectory, '/planner/plan_trajectory', plan)
    ros.publisher(EngineCommand, 'engine/command', LATCHED).publish(EngineCommand(speed_rpm=RPM))
    commanded = []
    ros.subscribe(EngineState, 'engine/state', lambda m: commanded.append(m.speed_command_rpm), LOCKSTEP_QOS)
    ros.spin(0.5)                                   # published before anyone listens: only the latch can deliver
    env = ros_env(ros_domain)
    sim = NodeProcess(node_command('ctamd_sim', 'sim'), env, tmp_path / 'sim.log',
                      ['-p', f'valves.names:=[{VALVES}]', '-p', 'watchdog_timeout:=60.0'])
    drv = NodeProcess(node_command('ctamd_driver', 'driver'), env,
                      tmp_path / 'driver.log', ['-p', 'plans.prefetch_rpm:=[6000.0]',
                                                '-p', 'supervisor.stale_timeout_s:=60.0'])
    try:
        sim.start()
        drv.start()
        # the driver asks for the plan of its actual speed, made a half deadband above it (0.05 %)
        asked = lambda: any(RPM <= r <= RPM * 1.0005 for r in requested)   # noqa: E731
        ok = ros.spin_until(lambda: asked() and RPM in commanded, TIMEOUT, alive=(sim, drv))
        assert RPM in commanded, f'the sim never tracked the latched {RPM} rpm: {sorted(set(commanded))}\n{sim.tail()}'
        assert asked(), \
            f'the driver never asked for {RPM} rpm plans: {sorted(set(requested))}\n{drv.tail()}'
        assert ok
    finally:
        drv.stop()
        sim.stop()
        ros.close()
