"""Issue 12, small defects found on the way (one test each)."""
from __future__ import annotations

import pytest

from ctamd_testing.fixtures import rclpy_context  # noqa: F401


def test_the_lockstep_qos_is_defined_once_in_ctamd_runtime():
    """The sim's and the driver's lock-step QoS are one object (they must match to match in DDS)."""
    from ctamd_driver import driver_node
    from ctamd_runtime import run
    from ctamd_sim import sim_node
    assert sim_node.LOCKSTEP_QOS is run.LOCKSTEP_QOS
    assert driver_node.LOCKSTEP_QOS is run.LOCKSTEP_QOS
    assert run.LOCKSTEP_QOS.depth == 2000


def _driver(rclpy_context):
    from rclpy.parameter import Parameter

    from ctamd_driver.driver_node import DriverNode
    node = DriverNode(context=rclpy_context, parameter_overrides=[
        Parameter('valve_names', value=['cyl1_intake_a', 'cyl1_exhaust_a'])])
    return node


def test_a_broken_planner_answer_does_not_leave_the_request_in_flight(rclpy_context):  # noqa: F811
    """convert.plan_answer raising (a malformed response) is a failed request: backed off and retried,
    never in flight for ever."""
    import time
    from rclpy.task import Future

    from ctamd_interfaces.srv import PlanTrajectory

    class Broken:
        code = PlanTrajectory.Response.SUCCESS
        message = ''

        @property
        def trajectory(self):
            raise ValueError('malformed trajectory')

    node = _driver(rclpy_context)
    try:
        reqs = node.plans.tick(time.monotonic(), True)
        assert reqs
        r = reqs[0]
        key = (r.valve_kind, r.direction)
        assert key in node.core.policy.inflight
        fut = Future()
        fut.set_result(Broken())
        errors = node.plans.stats['plan_errors']
        node.checks.on_done(fut, r)
        assert key not in node.core.policy.inflight
        assert node.plans.stats['plan_errors'] == errors + 1
    finally:
        node.checks.shutdown()
        node.destroy_node()


def test_the_driver_shuts_its_plan_check_pool_down_on_stop(rclpy_context, monkeypatch):  # noqa: F811
    from ctamd_driver import driver_node
    hooks = {}
    monkeypatch.setattr(driver_node, 'run_node', lambda make, **kw: hooks.update(kw) or 0)
    driver_node.main([])
    node = _driver(rclpy_context)
    try:
        assert hooks.get('on_stop') is not None, hooks
        hooks['on_stop'](node)
        with pytest.raises(RuntimeError):           # shut down: no new work
            node.checks._pool.submit(print)
    finally:
        node.checks.shutdown()
        node.destroy_node()
