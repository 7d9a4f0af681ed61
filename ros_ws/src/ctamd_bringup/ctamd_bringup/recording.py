"""The recorder's core (no rclpy): which type each topic is recorded as, and the publishers that disagree.

A topic's type is not taken from whoever publishes first: a ``std_msgs/String``
publisher on /diagnostics started before the recorder once made the bag record
String, and every real DiagnosticArray was lost.  The suite's topics are
recorded with the types the suite defines (:data:`TOPIC_TYPES`); a topic outside
the table keeps the type of its first publisher.  A publisher of any other type
is not recorded (DDS matches by type) and :class:`TypeGuard` reports it once.
"""
from __future__ import annotations

from typing import Iterable

# The suite's topics and their types, by name without the leading '/' (relative names resolve in
# the recorder's namespace; /diagnostics and /clock are absolute).
TOPIC_TYPES = {
    'actuator/state': 'ctamd_interfaces/msg/ActuatorState',
    'actuator/command': 'ctamd_interfaces/msg/ActuatorCommand',
    'engine/state': 'ctamd_interfaces/msg/EngineState',
    'engine/command': 'ctamd_interfaces/msg/EngineCommand',
    'valve_events': 'ctamd_interfaces/msg/ValveEvent',
    'controller_state': 'ctamd_interfaces/msg/ControllerState',
    'planned_trajectory': 'ctamd_interfaces/msg/ValveTrajectory',
    'joint_states': 'sensor_msgs/msg/JointState',
    'diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    'clock': 'rosgraph_msgs/msg/Clock',
}

# The suite's reliable topics: subscribed at start, before any node publishes, so a run's first
# steps are in the bag.  The others wait for a publisher of their type, whose QoS they adopt.
SUBSCRIBED_AT_START = frozenset(('actuator/state', 'actuator/command', 'engine/state', 'engine/command',
                                 'valve_events', 'controller_state', 'planned_trajectory'))


def suite_type(name: str) -> str | None:
    """The suite's type for topic ``name`` ('/diagnostics' or 'actuator/state'), None outside the suite."""
    return TOPIC_TYPES.get(name.lstrip('/'))


class TypeGuard:
    """Publishers whose type differs from the one a topic is recorded as: each reported once, counted."""

    def __init__(self):
        self.mismatched: dict[tuple[str, str, str], str] = {}     # (topic, node, type) -> the recorded type

    def check(self, topic: str, recorded: str, publishers: Iterable[tuple[str, str]]) -> list[str]:
        """``publishers``: (node, type) pairs on ``topic``; returns a warning per new mismatch."""
        out = []
        for node, type_name in publishers:
            key = (topic, node, type_name)
            if type_name != recorded and key not in self.mismatched:
                self.mismatched[key] = recorded
                out.append(f'{topic}: publisher {node} sends {type_name}, not {recorded}: '
                           'its messages are not recorded')
        return out

    @property
    def count(self) -> int:
        return len(self.mismatched)

    def report(self) -> str:
        """The final report's line: the count, then each one."""
        items = ''.join(f'\n  {t}: {n} [{ty}, recorded {rec}]' for (t, n, ty), rec in sorted(self.mismatched.items()))
        return f'mismatched publishers: {self.count}{items}'
