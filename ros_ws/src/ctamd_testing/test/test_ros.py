"""RosHarness: own Context, topics, a service round trip, diagnostics fields, a dead process noticed."""
import sys

import pytest

from ctamd_testing.domain import free_domain, release
from ctamd_testing.process import NodeProcess

pytest.importorskip('rclpy')
pytest.importorskip('std_srvs.srv')
from ctamd_testing.ros import RosHarness  # noqa: E402


@pytest.fixture
def ros():
    d = free_domain()
    with RosHarness('harness_test', d) as h:
        yield h
    release(d)


def test_topic_service_and_diagnostics_in_one_node(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from std_msgs.msg import String
    from std_srvs.srv import Trigger
    got = ros.collect(String, 'chatter')
    diag = ros.diagnostics()
    pub = ros.publisher(String, 'chatter')
    dpub = ros.publisher(DiagnosticArray, '/diagnostics')
    ros.node.create_service(Trigger, 'ping', lambda req, resp: setattr(resp, 'message', 'pong') or resp)
    assert ros.spin_until(lambda: pub.get_subscription_count() and dpub.get_subscription_count(), 10.0)
    pub.publish(String(data='hello'))
    dpub.publish(DiagnosticArray(status=[DiagnosticStatus(name='n: thing', level=DiagnosticStatus.WARN,
                                                          values=[KeyValue(key='count', value='3')])]))
    assert ros.spin_until(lambda: got and diag, 10.0)
    assert got[0].data == 'hello'
    assert diag['n: thing'] == {'count': '3', '_level': DiagnosticStatus.WARN, '_message': ''}
    assert ros.call(ros.client(Trigger, 'ping'), Trigger.Request(), 10.0).message == 'pong'


def test_a_process_that_exits_fails_the_wait(ros, tmp_path):
    p = NodeProcess([sys.executable, '-c', 'print("bye")'], log_path=tmp_path / 'p.log', name='short').start()
    with pytest.raises(AssertionError, match='short exited with code 0:\nbye'):
        ros.spin_until(lambda: False, 30.0, alive=[p])


def test_no_answer_is_an_assertion(ros):
    from std_srvs.srv import Trigger
    with pytest.raises(AssertionError, match='not available'):
        ros.call(ros.client(Trigger, 'nobody'), Trigger.Request(), 0.3)
