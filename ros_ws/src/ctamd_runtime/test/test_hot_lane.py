"""run_node's hot lane: hot subscriptions taken in their order, the executor's timers still served."""
import time

import pytest

rclpy = pytest.importorskip('rclpy')

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import UInt64  # noqa: E402

from ctamd_runtime.network import isolate  # noqa: E402
from ctamd_runtime.run import LOCKSTEP_QOS, HotLane, StopFlag, _spin_hot  # noqa: E402
from ctamd_testing.domain import free_domain, release  # noqa: E402


@pytest.fixture
def node():
    import os
    isolate(os.environ)
    domain = free_domain()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    n = rclpy.create_node('hot_lane_test', context=ctx, start_parameter_services=False)
    try:
        yield n
    finally:
        n.destroy_node()
        rclpy.try_shutdown(context=ctx)
        release(domain)


def _rig(node):
    got = []
    subs = [node.create_subscription(UInt64, t, lambda m, t=t: got.append((t, m.data)), LOCKSTEP_QOS)
            for t in ('first', 'second')]
    pubs = {t: node.create_publisher(UInt64, t, LOCKSTEP_QOS) for t in ('first', 'second')}
    deadline = time.monotonic() + 30
    while any(p.get_subscription_count() < 1 for p in pubs.values()) and time.monotonic() < deadline:
        time.sleep(0.05)
    return got, subs, pubs


def test_waiting_messages_are_taken_one_per_subscription_per_pass_in_the_lane_order(node):
    got, subs, pubs = _rig(node)
    lane = HotLane(node, subs)
    pubs['second'].publish(UInt64(data=1))        # a step's second message may arrive first
    pubs['first'].publish(UInt64(data=1))
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:            # until both wait: then the lane's order decides
        lane.wait(0.1)
        if len(lane._wait_set.get_ready_entities('subscription')) == 2:
            break
    assert lane.take() == 2
    assert got == [('first', 1), ('second', 1)]
    assert lane.take() == 0
    with pytest.raises(ValueError):
        HotLane(node, [])


def test_the_executor_runs_its_timers_between_hot_messages(node):
    got, subs, pubs = _rig(node)
    ticks = []
    node.create_timer(0.005, lambda: ticks.append(1))
    ex = SingleThreadedExecutor(context=node.context)
    ex.add_node(node)
    lane, stop = HotLane(node, subs), StopFlag('test')
    k = 0
    deadline = time.monotonic() + 30
    while (len(got) < 200 or not ticks) and time.monotonic() < deadline:
        for t in ('first', 'second'):
            pubs[t].publish(UInt64(data=k))
        k += 1
        _spin_hot(ex, lane, stop)
    ex.shutdown()
    assert len(got) >= 200 and ticks
    assert [d for t, d in got if t == 'first'] == sorted(d for t, d in got if t == 'first')
