"""Issue 12 item 12: an oversized plan (2,000,000 samples) must not stall the control loop.

A planner service in the test answers the driver's first request with a
2,000,000-sample plan (every channel, 112 MB), the others with INFEASIBLE.  The
real sim and the real driver run lock-step meanwhile.  Required: the driver
rejects the plan with a clear message naming the size and the cap, answers
every actuator state around it (the commands keep coming, one per step, no
step missing), never latches STALE_STATE, and still serves: it asks the
planner again and answers its reset_faults service.  Before the cap and the
off-thread check, validating such a plan held the lock-step callback for
4.3 s: STALE latched and no valve moved for 150 s.

What is left, and why the watchdog here is 10 s, not the default 2 s: taking
the 112 MB answer off DDS (rclpy's take and its conversion to Python) holds
the GIL, 0.8-1.8 s on this loaded 2-core machine (a client alone: one
spin_once of 1.8 s, another Python thread of the same process stalled 1.4 s),
so no thread of the driver runs meanwhile.  Only a bound in the interface
(float64[<=N] in ValveTrajectory) would refuse it before the copy.  The test
prints the longest wall-clock gap between two commands.
"""
from __future__ import annotations

import time
from array import array

import numpy as np
import pytest

from ctamd_testing.fixtures import rclpy_context, ros_domain  # noqa: F401
from ctamd_testing.process import NodeProcess, node_command, ros_env

pytest.importorskip('rclpy')
pytest.importorskip('ctamd_interfaces.msg')

from std_srvs.srv import Trigger  # noqa: E402

from ctamd_interfaces.msg import ActuatorCommand, ValveTrajectory  # noqa: E402
from ctamd_interfaces.srv import PlanTrajectory  # noqa: E402
from ctamd_model import load_suite  # noqa: E402
from ctamd_runtime.run import LOCKSTEP_QOS  # noqa: E402
from ctamd_testing.ros import RosHarness  # noqa: E402

N = 2_000_000
VALVES = 'cyl1_intake_a,cyl1_exhaust_a'
TIMEOUT = 120.0         # s of wall time: start-up and a 112 MB answer on a loaded 2-core machine
DIGEST = load_suite('', {}).digest()      # the model the driver runs with no model_file
AFTER = 2000            # lock-step steps the driver must go on answering after the big answer was sent


def _big_trajectory() -> ValveTrajectory:
    """Built once, before the nodes start: filling 14 M doubles must not stall this process mid-test."""
    tr = ValveTrajectory()
    tr.time = array('d', np.linspace(0.0, 5e-3, N).tobytes())
    zeros = np.zeros(N).tobytes()
    for ch in ('theta_m', 'omega_m', 'alpha_m', 'lift', 'current', 'voltage'):
        setattr(tr, ch, array('d', zeros))
    tr.params_digest = DIGEST                 # the driver's model: only the size is wrong
    return tr


def _big_answer(tr, req, resp):
    tr.valve_kind, tr.direction, tr.engine_speed_rpm = req.valve_kind, req.direction, req.engine_speed_rpm
    tr.method = req.method or 'nelder_mead'
    resp.trajectory = tr
    resp.code, resp.message = PlanTrajectory.Response.SUCCESS, 'a plan of 2,000,000 samples'
    return resp


@pytest.mark.timeout(600)
def test_a_2_million_sample_plan_is_rejected_while_the_driver_keeps_stepping(tmp_path, ros_domain,  # noqa: F811
                                                                             rclpy_context):  # noqa: F811
    big = _big_trajectory()
    ros = RosHarness('oversized_planner', context=rclpy_context)
    served = {'big': 0, 'small': 0, 'big_at': None}
    commands: list[int] = []
    arrivals: list[float] = []

    def plan(req, resp):
        if served['big'] == 0:
            served['big'] += 1
            served['big_at'] = commands[-1] if commands else -1
            return _big_answer(big, req, resp)
        served['small'] += 1
        resp.code, resp.message = PlanTrajectory.Response.INFEASIBLE, 'test planner plans nothing more'
        return resp

    ros.node.create_service(PlanTrajectory, '/planner/plan_trajectory', plan)
    ros.subscribe(ActuatorCommand, 'actuator/command',
                  lambda m: commands.append(m.step) or arrivals.append(time.monotonic()), LOCKSTEP_QOS)
    env = ros_env(ros_domain)
    sim = NodeProcess(node_command('ctamd_sim', 'sim'), env, tmp_path / 'sim.log',
                      ['-p', f'valves.names:=[{VALVES}]', '-p', 'watchdog_timeout:=3600.0'])
    drv = NodeProcess(node_command('ctamd_driver', 'driver'), env, tmp_path / 'driver.log',
                      ['-p', 'plans.prefetch_rpm:=[6000.0]', '-p', 'supervisor.stale_timeout_s:=10.0',
                       '-p', 'wait_for_subscribers:=2'])          # the sim and this test: no step unseen
    try:
        sim.start()
        drv.start()
        assert ros.spin_until(lambda: served['big'] == 1 and served['small'] >= 1, TIMEOUT, alive=(sim, drv)), \
            f'served {served}\n{drv.tail()}'
        big_at = served['big_at']
        assert ros.spin_until(lambda: commands and commands[-1] >= big_at + AFTER, TIMEOUT, alive=(sim, drv)), \
            f'the driver stopped answering after the big plan (last command {commands[-1:]}, big at {big_at})\n' \
            + drv.tail()
        steps = np.asarray(commands)
        gap = float(np.max(np.diff(arrivals)))
        print(f'\n[oversized plan] {len(steps)} commands; longest wall gap between two: {gap:.2f} s')
        assert steps[0] == 0 and np.array_equal(np.unique(steps), np.arange(steps[-1] + 1)), \
            'a lock-step step went unanswered'
        log = drv.log()
        assert 'STALE_STATE' not in log, log[-3000:]
        assert f'{N} samples exceed plans.max_samples' in log, log[-3000:]
        # still serving: its service answers, and it asks the planner again
        r = ros.call(ros.client(Trigger, '/driver/reset_faults'), Trigger.Request(), TIMEOUT)
        assert r.success, r.message
        asked = served['small']
        assert ros.spin_until(lambda: served['small'] > asked, TIMEOUT, alive=(sim, drv)), drv.tail()
    finally:
        drv.stop()
        sim.stop()
        ros.close()
