"""Decoding of recorded CDR messages: fixed byte layouts with numpy, mcap_ros2 for the rest.

* ``sensor_msgs/msg/JointState`` of the contract's one joint ``pitch`` (JOINT) with one
  position, velocity and effort value: the byte layout depends on frame_id and the joint
  name, so it is detected from the channel's first message; a message of another size, or
  whose non-numeric bytes differ from the first message's (another joint name among them), is
  decoded by mcap_ros2's generic decoder instead, which takes the values of the joint named
  ``pitch`` wherever it is in the message, and leaves out a message without one or with two.
* ``std_msgs/msg/Float64`` and ``rosgraph_msgs/msg/Clock``: 12-byte little-endian CDR.
* Other types are kept as raw CDR bytes and decoded on demand with mcap_ros2.

The record offsets handed to ``FixedDecoder.decode`` have been checked by ``mcap_records``
(each starts a Message record that fits in the buffer), so the numpy gathers stay in bounds.
"""

import contextlib
import io
import struct
from dataclasses import dataclass, field

import numpy as np

from .mcap_records import MESSAGE_PREFIX, gather_u64, rows

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64 = "std_msgs/msg/Float64"
CLOCK = "rosgraph_msgs/msg/Clock"
FIXED_TYPES = (JOINT_STATE, FLOAT64, CLOCK)
#: The joint of the contract's JointState (topic ``pitch/state``).
JOINT = "pitch"


@dataclass
class Series:
    """Decoded messages of one channel: column arrays (log_time, publish_time, fields...)."""

    columns: dict = field(default_factory=dict)
    raw: list = field(default_factory=list)  # (log_time, publish_time, bytes) kept undecoded
    fallback: int = 0  # messages decoded by the generic decoder
    undecodable: int = 0  # messages neither decoder could read (dropped)
    unusable: int = 0  # decoded, but without the fields the contract needs (e.g. no joint 'pitch'; dropped)
    unusable_example: str = ""  # what one of them held instead

    def __len__(self):
        lt = self.columns.get("log_time")
        return (0 if lt is None else len(lt)) + len(self.raw)


def _cdr_le(data):
    return len(data) >= 4 and data[0] == 0 and data[1] == 1


def joint_state_layout(data):
    """(offsets {sec, nanosec, position, velocity, effort}, padding [(start, end)], joint names)
    of a one-joint JointState CDR payload (little endian), or None when the message is not of
    that shape. Padding bytes are whatever the serializer left in memory: never compare them."""
    if not _cdr_le(data):
        return None
    padding = []

    def align(pos, n):
        aligned = 4 + -(-(pos - 4) // n) * n
        if aligned > pos:
            padding.append((pos, aligned))
        return aligned

    def u32(pos):
        return struct.unpack_from("<I", data, pos)[0] if pos + 4 <= len(data) else None

    pos = 12
    flen = u32(pos)
    if flen is None:
        return None
    pos = align(pos + 4 + flen, 4)
    count = u32(pos)
    if count is None or count > len(data):
        return None
    pos += 4
    names = []
    for _ in range(count):
        slen = u32(pos)
        if slen is None or slen < 1 or pos + 4 + slen > len(data):
            return None
        try:
            names.append(bytes(data[pos + 4:pos + 4 + slen - 1]).decode("utf-8"))
        except UnicodeDecodeError:
            return None
        pos = align(pos + 4 + slen, 4)
    offsets = {"sec": 4, "nanosec": 8}
    for name in ("position", "velocity", "effort"):
        pos = align(pos, 4)
        if u32(pos) != 1:
            return None
        pos = align(pos + 4, 8)
        offsets[name] = pos
        pos += 8
    return (offsets, padding, names) if pos == len(data) else None


def keep_raw(buf, offsets, series):
    """Append the records at ``offsets`` of ``buf`` to ``series.raw`` undecoded."""
    if offsets.size == 0:
        return
    starts = offsets.astype(np.int64) + MESSAGE_PREFIX
    ends = starts + gather_u64(buf, offsets + 1).astype(np.int64) - (MESSAGE_PREFIX - 9)
    view = memoryview(buf)  # byte slices without a numpy view each
    payloads = [view[a:b].tobytes() for a, b in zip(starts.tolist(), ends.tolist())]
    series.raw.extend(zip(gather_u64(buf, offsets + 15).tolist(), gather_u64(buf, offsets + 23).tolist(), payloads))


class FixedDecoder:
    """Decode a channel's message records by a fixed payload layout (see module doc)."""

    def __init__(self, schema_name):
        self.schema_name = schema_name
        self.size = None
        self.fields = None  # {name: (offset, dtype)}
        self.mask = None
        self.reference = None

    def _detect(self, payload):
        padding = []
        if self.schema_name == JOINT_STATE:
            layout = joint_state_layout(payload)
            if layout is None or layout[2] != [JOINT]:
                return False
            off, padding, _ = layout
            self.fields = {"sec": (off["sec"], "<i4"), "nanosec": (off["nanosec"], "<u4"),
                           "position": (off["position"], "<f8"), "velocity": (off["velocity"], "<f8"),
                           "effort": (off["effort"], "<f8")}
        elif self.schema_name == FLOAT64:
            if len(payload) != 12 or not _cdr_le(payload):
                return False
            self.fields = {"data": (4, "<f8")}
        elif self.schema_name == CLOCK:
            if len(payload) != 12 or not _cdr_le(payload):
                return False
            self.fields = {"sec": (4, "<i4"), "nanosec": (8, "<u4")}
        else:
            return False
        self.size = len(payload)
        mask = np.ones(self.size, bool)
        for off, dt in self.fields.values():
            mask[off:off + np.dtype(dt).itemsize] = False
        for start, end in padding:
            mask[start:end] = False
        self.mask = mask
        self.reference = np.frombuffer(payload, np.uint8)[mask]
        return True

    def decode(self, buf, offsets, series, lengths=None):
        """Append the records at ``offsets`` of ``buf`` (uint8; record ``lengths`` if known)
        to ``series``; odd ones go to raw."""
        if offsets.size == 0:
            return
        if lengths is None:
            lengths = gather_u64(buf, offsets + 1)
        payload_sizes = lengths.astype(np.int64) - (MESSAGE_PREFIX - 9)
        if self.size is None:
            start = int(offsets[0]) + MESSAGE_PREFIX
            if not self._detect(bytes(buf[start:start + int(payload_sizes[0])])):
                self.size = -1
        if self.size < 0:
            keep_raw(buf, offsets, series)
            return
        same = payload_sizes == self.size
        width = MESSAGE_PREFIX + self.size
        good = offsets[same]
        rec = rows(buf, good, width)
        payload = rec[:, MESSAGE_PREFIX:]
        ok = np.all(payload[:, self.mask] == self.reference, axis=1)
        if not ok.all():
            rec, payload = rec[ok], payload[ok]
        flat = np.ascontiguousarray(rec)
        times = flat[:, 15:31].copy().view("<u8")
        cols = {"log_time": times[:, 0].astype(np.int64), "publish_time": times[:, 1].astype(np.int64)}
        for name, (off, dt) in self.fields.items():
            size = np.dtype(dt).itemsize
            cols[name] = np.ascontiguousarray(payload[:, off:off + size]).view(dt).ravel()
        for name, values in cols.items():
            series.columns.setdefault(name, []).append(values)
        keep_raw(buf, np.sort(np.concatenate([offsets[~same], good[~ok]])), series)


#: The top-level fields a fixed-layout type's definition declares, in order (its .msg file).
DECLARED = {JOINT_STATE: ("header", "name", "position", "velocity", "effort"), FLOAT64: ("data",),
            CLOCK: ("clock",)}


def declared_fields(text):
    """The field names of the first message of a ``ros2msg`` definition (up to rosbag2's
    ``====`` separator; comments and constants left out)."""
    names = []
    for line in text.splitlines():
        if line.startswith("=" * 10):
            break
        parts = line.split("#", 1)[0].split()
        if len(parts) < 2 or "=" in parts[1] or (len(parts) > 2 and parts[2].startswith("=")):
            continue  # (blank, a comment or a constant NAME=VALUE)
        names.append(parts[1])
    return tuple(names)


def schema_mismatch(schema):
    """None when a channel's ``schema`` (mcap Schema or None) may be read by its name, else one
    line: a fixed-layout type's ``ros2msg`` definition must declare that type's fields (a schema
    named std_msgs/msg/Float64 holding JointState's definition would be decoded as one type and
    read as the other). An empty definition (the recorder found none) or another encoding is
    not checked."""
    if schema is None or schema.name not in DECLARED or schema.encoding != "ros2msg" or not schema.data:
        return None
    got = declared_fields(bytes(schema.data).decode("utf-8", "replace"))
    want = DECLARED[schema.name]
    if got == want:
        return None
    shown = ", ".join(got[:6]) + (", …" if len(got) > 6 else "") if got else "no fields"
    return (f"its schema is named {schema.name} but its definition declares {shown}, not "
            f"{', '.join(want)} (a channel's definition must declare its type's fields)")


def fields_of(schema_name, msg):
    """The fixed-layout columns of a generically decoded message, or None if it lacks them (a
    JointState without exactly one joint named JOINT, or without its position, velocity and
    effort)."""
    if schema_name in DECLARED and not all(hasattr(msg, name) for name in DECLARED[schema_name]):
        return None  # (decoded by a definition of another type: ``schema_mismatch``)
    if schema_name == JOINT_STATE:
        names = list(msg.name)
        if names.count(JOINT) != 1:  # (none, or two: which would be the pitch?)
            return None
        i = names.index(JOINT)
        if not (len(msg.position) > i and len(msg.velocity) > i and len(msg.effort) > i):
            return None
        return {"sec": msg.header.stamp.sec, "nanosec": msg.header.stamp.nanosec,
                "position": msg.position[i], "velocity": msg.velocity[i], "effort": msg.effort[i]}
    if schema_name == FLOAT64:
        return {"data": msg.data}
    if schema_name == CLOCK:
        return {"sec": msg.clock.sec, "nanosec": msg.clock.nanosec}
    return None


def describe(schema_name, msg):
    """What a message that ``fields_of`` cannot use holds instead (for the problem line)."""
    if schema_name == JOINT_STATE and hasattr(msg, "name"):
        return f"joints {list(msg.name)[:4]}"
    return type(msg).__name__


class GenericDecoder:
    """mcap_ros2's decoder as a boundary: a schema it cannot parse gives no decoder (with the
    reason), a message it cannot decode gives None. mcap_ros2 and its vendored .msg parser
    raise many exception types on hostile bytes (NameError, struct.error, RuntimeError,
    InvalidSpecification, ...) and print to stderr, so both calls catch Exception and keep
    the parser's stderr."""

    def __init__(self):
        from mcap_ros2.decoder import DecoderFactory
        self.factory = DecoderFactory()
        self.failed = {}  # schema id -> reason

    def decoder_for(self, info):
        """bytes -> message function for a channel (ChannelInfo), or None (see ``failed``)."""
        if info.schema is None:
            self.failed[None] = "the channel has no schema"
            return None
        if info.schema.id in self.failed:
            return None
        try:
            with contextlib.redirect_stderr(io.StringIO()):
                decode = self.factory.decoder_for(info.message_encoding, info.schema)
        except Exception as exc:  # third-party parser over untrusted text, see class doc
            self.failed[info.schema.id] = f"schema {info.schema.name!r} cannot be parsed ({type(exc).__name__}: {exc})"
            return None
        if decode is None:
            self.failed[info.schema.id] = (f"no decoder for encoding {info.message_encoding!r} / "
                                           f"schema encoding {info.schema.encoding!r}")
            return None

        def safe(data):
            try:
                return decode(data)
            except Exception:  # third-party decoder over untrusted bytes, see class doc
                return None
        return safe
