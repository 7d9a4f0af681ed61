"""Bag timestamps of the step-rate messages: their own stamp, read from the raw CDR (no rclpy, no decode).

The sim publishes /clock decimated (1 kHz by default, ``clock.rate_hz``), so
the recorder's clock under ``use_sim_time`` moves in 1 ms steps while
actuator/state, actuator/command, engine/state, controller_state and
joint_states come at the 20 kHz step rate stamped k·dt.  Those are written
with that stamp (exact, and the same on every rerun); everything else keeps
the recorder's clock.
"""
from __future__ import annotations

import struct

# types whose first field is the step's stamp (a std_msgs/Header, or Clock's builtin_interfaces/Time)
STEP_STAMPED_TYPES = frozenset((
    'ctamd_interfaces/msg/ActuatorState', 'ctamd_interfaces/msg/ActuatorCommand',
    'ctamd_interfaces/msg/EngineState', 'ctamd_interfaces/msg/ControllerState',
    'sensor_msgs/msg/JointState', 'rosgraph_msgs/msg/Clock',
))
_LE, _BE = struct.Struct('<iI'), struct.Struct('>iI')


def first_stamp_ns(data: bytes) -> int | None:
    """The builtin_interfaces/Time that opens a CDR message, in ns (None if ``data`` is too short).

    CDR: a 4-byte encapsulation header (byte 1 odd: little endian), then
    int32 sec and uint32 nanosec, both 4-aligned from there."""
    if len(data) < 12:
        return None
    sec, nanosec = (_LE if data[1] & 1 else _BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nanosec
