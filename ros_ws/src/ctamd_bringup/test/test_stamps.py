"""ctamd_bringup.stamps: the stamp of a raw CDR message, as rclpy serialises it."""
import pytest

pytest.importorskip('rclpy')

from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from ctamd_bringup.stamps import STEP_STAMPED_TYPES, first_stamp_ns  # noqa: E402
from ctamd_interfaces.msg import ActuatorState, EngineState  # noqa: E402


@pytest.mark.parametrize('cls', [ActuatorState, EngineState])
def test_the_header_stamp_of_a_step_message(cls):
    m = cls()
    m.header.stamp.sec, m.header.stamp.nanosec = 12, 345_050_000
    m.header.frame_id = 'engine'
    assert first_stamp_ns(serialize_message(m)) == 12_345_050_000


def test_the_time_of_a_clock_and_short_data():
    c = Clock()
    c.clock.sec, c.clock.nanosec = 3, 50_000
    assert first_stamp_ns(serialize_message(c)) == 3_000_050_000
    assert first_stamp_ns(b'\x00\x01\x00\x00') is None
    assert 'ctamd_interfaces/msg/ValveEvent' not in STEP_STAMPED_TYPES      # stamped t_end, not the step
