"""Fixed-layout CDR: the bytes of a step-rate message written and read in place, with numpy (no rclpy).

Over DDS, rclpy turns a message into C structs and CDR field by field on
every publish, and back into a new Python object (every field through its
setter) on every take: at the lock-step rate that was most of the sim's and
the driver's own time for ActuatorState.  But for one sim every variable-size
part of that message is the same at every step (the frame id, the valve
names, n entries per array), so every field sits at a fixed offset.
:class:`Layout` computes those offsets once (classic CDR, little endian, as
rmw_fastrtps writes it: each primitive aligned to its size, at most 8,
counted from the end of the 4-byte encapsulation header; a string or
sequence is a uint32 count, then its elements); a message is then a
bytearray refilled through numpy views, and a received one is read through
views of its bytes, once its fixed parts are checked to be the template's.
Anything else (another valve list, a foreign publisher) does not match and is
left to rclpy.  Tests check the bytes against rclpy's own serialisation.
"""
from __future__ import annotations

import numpy as np

ENCAPSULATION_CDR_LE = b'\x00\x01\x00\x00'
_ALIGN = {'b': 1, 'u1': 1, 'u4': 4, 'i4': 4, 'u8': 8, 'f8': 8}
_DTYPE = {'b': np.bool_, 'u1': np.uint8, 'u4': np.dtype('<u4'), 'i4': np.dtype('<i4'), 'u8': np.dtype('<u8'),
          'f8': np.dtype('<f8')}


class Layout:
    """The CDR of one message shape: fields in order, as ``(name, kind, value)``:

    - ``(name, 'i4'|'u4'|'u8'|'f8'|'b', None)``: a primitive (a fixed slot);
    - ``(name, 'str', text)`` / ``(name, 'str[]', [texts])``: constant strings (part of the template);
    - ``(name, '<kind>[]', n)``: a sequence of n primitives (a fixed slot of n).

    ``template`` is the whole message with zeros in the slots; ``slots[name]``
    = (offset, dtype, count); ``fixed`` the byte ranges that must equal the
    template's for a received message to have this layout.
    """

    def __init__(self, fields):
        out = bytearray(ENCAPSULATION_CDR_LE)
        self.slots: dict[str, tuple[int, np.dtype, int]] = {}
        self.fixed: list[tuple[int, int]] = [(0, 2)]      # the representation id (not the options)

        def pad(align):                         # padding bytes are never compared: DDS need not zero them
            out.extend(b'\x00' * (-(len(out) - 4) % align))

        def fixed(raw: bytes):
            self.fixed.append((len(out), len(out) + len(raw)))
            out.extend(raw)

        def count(n):
            pad(4)
            fixed(int(n).to_bytes(4, 'little'))

        def string(text):
            raw = text.encode() + b'\x00'
            count(len(raw))
            fixed(raw)

        for name, kind, value in fields:
            if kind == 'str':
                string(value)
            elif kind == 'str[]':
                count(len(value))
                for text in value:
                    string(text)
            elif kind.endswith('[]'):
                base = kind[:-2]
                count(value)
                pad(_ALIGN[base])
                self.slots[name] = (len(out), np.dtype(_DTYPE[base]), int(value))
                out.extend(b'\x00' * (np.dtype(_DTYPE[base]).itemsize * int(value)))
            else:
                pad(_ALIGN[kind])
                self.slots[name] = (len(out), np.dtype(_DTYPE[kind]), 1)
                out.extend(b'\x00' * np.dtype(_DTYPE[kind]).itemsize)
        self.template = bytes(out)
        self.size = len(out)
        self._fixed_at = np.concatenate([np.arange(a, b) for a, b in self.fixed])    # one vectorised compare
        self._fixed_ref = np.frombuffer(self.template, np.uint8)[self._fixed_at]

    def writer(self) -> 'Writer':
        return Writer(self)

    def matches(self, data) -> bool:
        """``data`` (a received message) has this layout: same size (up to the 4-byte end padding) and fixed bytes."""
        if not self.size <= len(data) <= self.size + 3:
            return False
        return bool(np.array_equal(np.frombuffer(data, np.uint8, self.size)[self._fixed_at], self._fixed_ref))

    def read(self, data) -> dict[str, np.ndarray]:
        """Read-only numpy views of every slot of ``data`` (check :meth:`matches` first)."""
        return {name: np.frombuffer(data, dtype, n, off) for name, (off, dtype, n) in self.slots.items()}


class Writer:
    """One message of a :class:`Layout`: ``views[name]`` are writable numpy views; ``bytes()`` the message."""

    def __init__(self, layout: Layout):
        self.buffer = bytearray(layout.template)
        self.views = {name: np.frombuffer(self.buffer, dtype, n, off) for name, (off, dtype, n) in layout.slots.items()}

    def bytes(self) -> bytes:
        return bytes(self.buffer)


# ctamd_interfaces/msg/ActuatorState, field by field (keep in step with the .msg; a test compares with rclpy)
ACTUATOR_STATE_ARRAYS = (('theta_m', 'f8'), ('omega_m', 'f8'), ('current', 'f8'), ('lift', 'f8'), ('voltage', 'f8'),
                         ('seated', 'b'), ('at_stop', 'b'), ('fault', 'u1'), ('last_impact_velocity', 'f8'),
                         ('impact_count', 'u4'))


def actuator_state_layout(valve_names, frame_id: str = '') -> Layout:
    """The Layout of an ActuatorState naming ``valve_names``, one entry per valve in every array."""
    n = len(valve_names)
    return Layout([('sec', 'i4', None), ('nanosec', 'u4', None), ('frame_id', 'str', frame_id), ('step', 'u8', None),
                   ('valve_names', 'str[]', list(valve_names)),
                   *((name, f'{kind}[]', n) for name, kind in ACTUATOR_STATE_ARRAYS),
                   ('watchdog_tripped', 'b', None)])


def actuator_command_layout(n_valves: int, valve_names=(), frame_id: str = '') -> Layout:
    """The Layout of an ActuatorCommand with ``n_valves`` voltages (``valve_names`` empty: the sim's own order)."""
    return Layout([('sec', 'i4', None), ('nanosec', 'u4', None), ('frame_id', 'str', frame_id), ('step', 'u8', None),
                   ('valve_names', 'str[]', list(valve_names)), ('voltage', 'f8[]', int(n_valves))])


def engine_state_layout(frame_id: str = '') -> Layout:
    """The Layout of an EngineState."""
    return Layout([('sec', 'i4', None), ('nanosec', 'u4', None), ('frame_id', 'str', frame_id), ('step', 'u8', None),
                   ('speed_rpm', 'f8', None), ('speed_command_rpm', 'f8', None), ('crank_angle_deg', 'f8', None),
                   ('cycle', 'u8', None)])
