"""The loop's messages as CDR bytes: what the plant publishes every step (pitch/state,
pitch/truth, /clock) and what the controller reads from it, without a Python message object
per sample.

rclpy converts a Python message to its C struct and back on every publish and take (for a
JointState with its header, name list and three arrays ≈ 9 µs to serialize and 18 µs to read
back, against 1.1 and 2.1 µs this way: bench/results/node_step.md). The DDS hand-offs between
threads and processes cost more than that, so a lockstep step got only somewhat cheaper (the
same page: the controller 0.81–0.88× the CPU per step in three runs, the plant 0.88–1.01×,
within the run-to-run spread). Here the bytes come from rclpy's own serializer once: a
``StateWriter`` serializes the contract's one-joint JointState (``topics.state_message``),
finds its layout with ``logs.cdr_layouts.joint_state_layout`` (the log reader's) and then only
writes the stamp and the three numbers into a copy at those offsets; publishing ``bytes`` is
rclpy's ``Publisher.publish`` of a serialized message. A ``StateReader`` reads stamp,
position[0], velocity[0] and effort[0] the same way from a message whose size and
non-numeric bytes are those of the last layout it found; any other JointState (another
publisher's frame_id or joint names, several joints) is deserialized by rclpy. Stamps are
builtin_interfaces/Time: int32 seconds and uint32 nanoseconds.
"""

import struct

from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from ..logs.cdr_layouts import joint_state_layout

_STAMP = struct.Struct("<iI")
_DOUBLE = struct.Struct("<d")
#: CDR little endian encapsulation (representation 0x0001, options 0).
CDR_LE = b"\x00\x01\x00\x00"


def clock_bytes(nanoseconds):
    """rosgraph_msgs/Clock of integer nanoseconds, serialized (12 bytes)."""
    return CDR_LE + _STAMP.pack(*divmod(nanoseconds, 1_000_000_000))


def float64_bytes(value):
    """std_msgs/Float64, serialized (12 bytes)."""
    return CDR_LE + _DOUBLE.pack(value)


class StateWriter:
    """Serialized JointStates shaped like ``template`` (one joint), numbers filled in."""

    def __init__(self, template):
        data = serialize_message(template)
        layout = joint_state_layout(data)
        if layout is None:
            raise ValueError(f"not a one-joint JointState: {template!r}")
        offsets = layout[0]
        self._buf = bytearray(data)
        self._pos, self._vel, self._eff = offsets["position"], offsets["velocity"], offsets["effort"]

    def state(self, nanoseconds, theta, q, moment):
        """The JointState of (t [ns], θ [rad], q [rad/s], moment [N·m]) as bytes."""
        buf = self._buf
        _STAMP.pack_into(buf, 4, *divmod(nanoseconds, 1_000_000_000))
        _DOUBLE.pack_into(buf, self._pos, theta)
        _DOUBLE.pack_into(buf, self._vel, q)
        _DOUBLE.pack_into(buf, self._eff, moment)
        return bytes(buf)


class StateReader:
    """(t [ns], position[0], velocity[0], effort[0]) of serialized JointStates (module doc)."""

    def __init__(self):
        self._size = -1
        self._fixed = ()  # (start, bytes) the layout's non-numeric, non-padding bytes
        self._at = (0, 0, 0)

    def read(self, data):
        """The values of ``data`` (bytes of a JointState), or None when it is none or has no
        position or velocity value."""
        if len(data) != self._size or any(data[a:a + len(b)] != b for a, b in self._fixed):
            if not self._learn(data):
                return _generic(data)
        sec, nanosec = _STAMP.unpack_from(data, 4)
        p, v, e = self._at
        return (sec * 1_000_000_000 + nanosec, _DOUBLE.unpack_from(data, p)[0], _DOUBLE.unpack_from(data, v)[0],
                _DOUBLE.unpack_from(data, e)[0])

    def _learn(self, data):
        layout = joint_state_layout(data)
        if layout is None:
            return False
        offsets, padding, _ = layout
        numeric = [(o, o + 4) for o in (offsets["sec"], offsets["nanosec"])] + \
                  [(offsets[k], offsets[k] + 8) for k in ("position", "velocity", "effort")]
        skip = sorted(numeric + list(padding))
        fixed, pos = [], 0
        for start, end in skip:
            if start > pos:
                fixed.append((pos, bytes(data[pos:start])))
            pos = max(pos, end)
        if pos < len(data):
            fixed.append((pos, bytes(data[pos:])))
        self._size, self._fixed = len(data), tuple(fixed)
        self._at = (offsets["position"], offsets["velocity"], offsets["effort"])
        return True


def _generic(data):
    """rclpy's reading of a JointState of another shape (effort NaN when it has none); None
    when it is not one or has no position or velocity."""
    try:
        msg = deserialize_message(data, JointState)
    except Exception:  # noqa: BLE001 - rclpy raises its own errors for bytes that are no JointState
        return None
    if not (len(msg.position) and len(msg.velocity)):
        return None
    stamp = msg.header.stamp
    effort = msg.effort[0] if len(msg.effort) else float("nan")
    return stamp.sec * 1_000_000_000 + stamp.nanosec, msg.position[0], msg.velocity[0], effort
