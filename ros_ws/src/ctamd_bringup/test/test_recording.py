"""The recorder's type table and its guard against wrong-typed publishers (issue 12 item 18)."""
from ctamd_bringup.recording import SUBSCRIBED_AT_START, TOPIC_TYPES, TypeGuard, suite_type
from ctamd_bringup.suite import RECORDED_TOPICS

DIAG = 'diagnostic_msgs/msg/DiagnosticArray'


def test_every_default_topic_has_the_suite_type():
    assert all(suite_type(t) for t in RECORDED_TOPICS)
    assert suite_type('/diagnostics') == suite_type('diagnostics') == DIAG
    assert suite_type('/actuator/state') == 'ctamd_interfaces/msg/ActuatorState'
    assert suite_type('my/topic') is None
    assert SUBSCRIBED_AT_START <= set(TOPIC_TYPES)


def test_the_guard_reports_each_wrong_publisher_once_and_counts_it():
    g = TypeGuard()
    pubs = [('/sim', DIAG), ('/impostor', 'std_msgs/msg/String')]
    first = g.check('/diagnostics', DIAG, pubs)
    assert first == ['/diagnostics: publisher /impostor sends std_msgs/msg/String, not '
                     'diagnostic_msgs/msg/DiagnosticArray: its messages are not recorded']
    assert g.check('/diagnostics', DIAG, pubs) == []            # once
    assert g.check('/diagnostics', DIAG, [('/other', 'std_msgs/msg/Int32')])
    assert g.count == 2
    assert g.report().startswith('mismatched publishers: 2\n  /diagnostics: /impostor [std_msgs/msg/String')
    assert TypeGuard().report() == 'mismatched publishers: 0'
