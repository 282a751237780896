"""Fast, ROS-free reading of MCAP logs, with salvage of truncated files.

The file is memory-mapped and its top-level records (opcode, length, content; MCAP spec)
are walked here, MessageIndex records read with numpy (mcap's StreamReader parses them one
entry at a time in Python, which dominates on large logs); schema, channel, header and
metadata records are parsed with mcap's record classes. Each chunk is decompressed once
(zstd / lz4 / none) and the message records of a channel are located with the
MessageIndex records that follow the chunk; when a chunk's
indexes are missing (the last chunk of a truncated file, an unindexed writer) its records
are walked instead. Message records are gathered with numpy and decoded by fixed layouts:

* ``sensor_msgs/msg/JointState`` with one position, velocity and effort value: the byte
  layout depends on frame_id and the joint names, so it is detected from the channel's first
  message; a message of another size, or whose non-numeric bytes differ from the first
  message's, is decoded by mcap_ros2's generic decoder instead.
* ``std_msgs/msg/Float64`` and ``rosgraph_msgs/msg/Clock``: 12-byte little-endian CDR.
* Other types are kept as raw CDR bytes and decoded on demand with mcap_ros2.

A file that ends before its footer (recorder killed) is read up to the last complete
record: ``Log.complete`` is False and ``Log.problem`` says where reading stopped.
"""

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

MAGIC = b"\x89MCAP0\r\n"
JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64 = "std_msgs/msg/Float64"
CLOCK = "rosgraph_msgs/msg/Clock"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
_OP_CHUNK, _OP_MESSAGE_INDEX, _OP_METADATA = 0x06, 0x07, 0x0C
#: Message record content before the payload: opcode u8, length u64, channel u16, sequence
#: u32, log_time u64, publish_time u64.
_PREFIX = 1 + 8 + 2 + 4 + 8 + 8


class LogError(ValueError):
    """A log that cannot be read or lacks what is needed; the text names what is wrong."""


@dataclass
class ChannelInfo:
    """One channel: topic, schema (type) name, message encoding, channel metadata."""

    id: int
    topic: str
    schema_name: str
    message_encoding: str
    metadata: dict
    schema: object = None


@dataclass
class Series:
    """Decoded messages of one channel: column arrays (log_time, publish_time, fields...)."""

    columns: dict = field(default_factory=dict)
    raw: list = field(default_factory=list)  # (log_time, publish_time, bytes) kept undecoded
    fallback: int = 0  # messages decoded by the generic decoder

    def __len__(self):
        lt = self.columns.get("log_time")
        return (0 if lt is None else len(lt)) + len(self.raw)


def _cdr_le(data):
    return len(data) >= 4 and data[0] == 0 and data[1] == 1


def joint_state_layout(data):
    """(offsets {sec, nanosec, position, velocity, effort}, padding [(start, end)]) of a
    one-joint JointState CDR payload (little endian), or None when the message is not of that
    shape. Padding bytes are whatever the serializer left in memory: never compare them."""
    if not _cdr_le(data):
        return None
    padding = []

    def align(pos, n):
        aligned = 4 + -(-(pos - 4) // n) * n
        if aligned > pos:
            padding.append((pos, aligned))
        return aligned

    try:
        pos = 12
        (flen,) = struct.unpack_from("<I", data, pos)
        pos = align(pos + 4 + flen, 4)
        (names,) = struct.unpack_from("<I", data, pos)
        pos += 4
        for _ in range(names):
            (slen,) = struct.unpack_from("<I", data, pos)
            pos = align(pos + 4 + slen, 4)
        offsets = {"sec": 4, "nanosec": 8}
        for name in ("position", "velocity", "effort"):
            pos = align(pos, 4)
            (count,) = struct.unpack_from("<I", data, pos)
            if count != 1:
                return None
            pos = align(pos + 4, 8)
            offsets[name] = pos
            pos += 8
    except struct.error:
        return None
    return (offsets, padding) if pos == len(data) else None


class _FixedDecoder:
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
            if layout is None:
                return False
            off, padding = layout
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

    def decode(self, buf, offsets, series):
        """Append the records at ``offsets`` of ``buf`` to ``series``; odd ones go to raw."""
        if offsets.size == 0:
            return
        lengths = buf[offsets[:, None] + np.arange(1, 9)].copy().view("<u8").ravel()
        payload_sizes = lengths - (_PREFIX - 9)
        if self.size is None:
            start = int(offsets[0]) + _PREFIX
            first = bytes(buf[start:start + int(payload_sizes[0])])
            if not self._detect(first):
                self.size = -1
        if self.size is None or self.size < 0:
            self._keep_raw(buf, offsets, payload_sizes, series)
            return
        same = payload_sizes == self.size
        width = _PREFIX + self.size
        good = offsets[same]
        rec = buf[good[:, None] + np.arange(width)]
        payload = rec[:, _PREFIX:]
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
        odd = np.concatenate([offsets[~same], good[~ok]])
        if odd.size:
            self._keep_raw(buf, odd, lengths_of(buf, odd) - (_PREFIX - 9), series)

    @staticmethod
    def _keep_raw(buf, offsets, payload_sizes, series):
        for off, size in zip(offsets.tolist(), payload_sizes.tolist()):
            log_time, publish_time = struct.unpack_from("<QQ", buf, off + 15)
            series.raw.append((log_time, publish_time, bytes(buf[off + _PREFIX:off + _PREFIX + size])))


def lengths_of(buf, offsets):
    """Record lengths (u64 after the opcode) at ``offsets``."""
    return buf[offsets[:, None] + np.arange(1, 9)].copy().view("<u8").ravel()


def _chunk_fields(content):
    """(compression, compressed bytes, uncompressed size) of a Chunk record's content."""
    _, _, uncompressed_size, _, clen = struct.unpack_from("<QQQII", content, 0)
    compression = bytes(content[32:32 + clen]).decode()
    (nbytes,) = struct.unpack_from("<Q", content, 32 + clen)
    start = 40 + clen
    return compression, content[start:start + nbytes], uncompressed_size


def _decompress(compression, data, uncompressed_size):
    if compression == "zstd":
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=uncompressed_size)
    if compression == "lz4":
        import lz4.frame
        return lz4.frame.decompress(data)
    if compression == "":
        return bytes(data)
    raise LogError(f"chunk compression {compression!r} is not supported (zstd, lz4, none)")


def _walk(data):
    """{channel_id: record offsets} of the message records in a chunk's records, plus the
    schema and channel records found there (walked one record at a time)."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Schema
    import io

    offsets, found = {}, []
    pos, end = 0, len(data)
    while pos + 9 <= end:
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if pos + 9 + length > end:
            break
        if opcode == _OP_MESSAGE:
            (channel_id,) = struct.unpack_from("<H", data, pos + 9)
            offsets.setdefault(channel_id, []).append(pos)
        elif opcode in (_OP_SCHEMA, _OP_CHANNEL):
            stream = ReadDataStream(io.BytesIO(bytes(data[pos + 9:pos + 9 + length])))
            found.append((Schema if opcode == _OP_SCHEMA else Channel).read(stream))
        pos += 9 + length
    return {k: np.array(v, np.int64) for k, v in offsets.items()}, found


class Log:
    """Everything read from one MCAP file (see module doc)."""

    def __init__(self, path):
        self.path = Path(path)
        self.profile = None
        self.library = None
        self.schemas = {}
        self.channels = {}
        self.metadata = {}
        self.series = {}
        self.complete = False
        self.problem = None
        self.chunks = 0
        self._decoders = {}
        self._generic = None

    # reading -------------------------------------------------------------------------
    def _register(self, record):
        from mcap.records import Channel, Schema
        if isinstance(record, Schema):
            self.schemas.setdefault(record.id, record)
        elif isinstance(record, Channel) and record.id not in self.channels:
            schema = self.schemas.get(record.schema_id)
            self.channels[record.id] = ChannelInfo(record.id, record.topic, schema.name if schema else "",
                                                   record.message_encoding, dict(record.metadata), schema)

    def _decoder(self, channel_id):
        dec = self._decoders.get(channel_id)
        if dec is None:
            info = self.channels.get(channel_id)
            dec = _FixedDecoder(info.schema_name if info else "")
            self._decoders[channel_id] = dec
        return dec

    def _chunk(self, chunk, indexes):
        """Decode one chunk; ``indexes`` {channel_id: record offsets} or None to walk it."""
        data = _decompress(*chunk)
        buf = np.frombuffer(data, np.uint8)
        if indexes is None:
            by_channel, found = _walk(data)
            for record in found:
                self._register(record)
        else:
            by_channel = {cid: np.sort(off) for cid, off in indexes.items() if off.size}
            if any(cid not in self.channels for cid in by_channel):
                for record in _walk(data)[1]:
                    self._register(record)
        for channel_id, offsets in by_channel.items():
            self._decoder(channel_id).decode(buf, offsets, self.series.setdefault(channel_id, Series()))
        self.chunks += 1

    def read(self):
        """Read the file; raises LogError for an empty or non-MCAP file."""
        import mmap

        size = self.path.stat().st_size if self.path.exists() else None
        if size is None:
            raise LogError(f"{self.path}: no such file")
        if size == 0:
            raise LogError(f"{self.path}: file is empty (0 bytes), not an MCAP log")
        with open(self.path, "rb") as fh:
            if fh.read(8) != MAGIC:
                raise LogError(f"{self.path}: not an MCAP file (the first 8 bytes are not the MCAP magic)")
            with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                self._read_records(memoryview(mm), size)
        self._finish()
        return self

    def _read_records(self, mv, size):
        """Top-level records of the file (see module doc); stops at the footer or the cut."""
        pending, indexes = None, {}
        pos = 8
        try:
            while True:
                if pos + 9 > size:
                    self.problem = f"file ends at byte {size} inside the record header at byte {pos} (no footer)"
                    break
                opcode = mv[pos]
                (length,) = struct.unpack_from("<Q", mv, pos + 1)
                body = pos + 9
                if body + length > size:
                    self.problem = (f"file ends at byte {size} inside a record of {length} bytes "
                                    f"(opcode 0x{opcode:02x}) that starts at byte {pos}")
                    break
                content = mv[body:body + length]
                if opcode == _OP_MESSAGE_INDEX:
                    (channel_id,) = struct.unpack_from("<H", content, 0)
                    (nbytes,) = struct.unpack_from("<I", content, 2)
                    pairs = np.frombuffer(content, "<u8", count=nbytes // 8, offset=6)
                    indexes[channel_id] = pairs[1::2].astype(np.int64)
                else:
                    if pending is not None:
                        self._chunk(pending, indexes)
                        pending, indexes = None, {}
                    if opcode == _OP_CHUNK:
                        pending = _chunk_fields(content)
                    elif opcode == _OP_FOOTER:
                        self.complete = True
                        break
                    else:
                        self._top_level(opcode, content)
                pos = body + length
        finally:
            if pending is not None:
                # Its MessageIndex records may be cut short: walk the chunk itself.
                self._chunk(pending, indexes if self.complete else None)

    def _top_level(self, opcode, content):
        from mcap.data_stream import ReadDataStream
        from mcap.records import Channel, Header, Metadata, Schema
        import io

        if opcode not in (_OP_HEADER, _OP_SCHEMA, _OP_CHANNEL, _OP_METADATA, _OP_MESSAGE):
            return
        if opcode == _OP_MESSAGE:
            channel_id, _, log_time, publish_time = struct.unpack_from("<HIQQ", content, 0)
            self.series.setdefault(channel_id, Series()).raw.append((log_time, publish_time, bytes(content[22:])))
            return
        stream = ReadDataStream(io.BytesIO(bytes(content)))
        if opcode == _OP_HEADER:
            header = Header.read(stream)
            self.profile, self.library = header.profile, header.library
        elif opcode == _OP_METADATA:
            meta = Metadata.read(stream)
            self.metadata[meta.name] = dict(meta.metadata)
        else:
            self._register((Schema if opcode == _OP_SCHEMA else Channel).read(stream))

    def _finish(self):
        for channel_id, series in self.series.items():
            cols = {k: np.concatenate(v) if isinstance(v, list) else v for k, v in series.columns.items()}
            series.columns = cols
            info = self.channels.get(channel_id)
            if series.raw and info is not None and info.schema_name in (JOINT_STATE, FLOAT64, CLOCK):
                self._decode_raw(info, series)

    def _decode_raw(self, info, series):
        """Decode raw messages of a fixed-layout type with the generic decoder, merge, sort."""
        decode = self.generic_decoder(info)
        extra = {k: [] for k in ("log_time", "publish_time")}
        for log_time, publish_time, data in series.raw:
            msg = decode(data)
            values = _fields_of(info.schema_name, msg)
            if values is None:
                continue
            extra["log_time"].append(log_time)
            extra["publish_time"].append(publish_time)
            for k, v in values.items():
                extra.setdefault(k, []).append(v)
        series.fallback = len(extra["log_time"])
        series.raw = []
        if not series.fallback:
            return
        cols = series.columns
        merged = {}
        for k, v in extra.items():
            dt = np.int64 if k.endswith("time") else (cols[k].dtype if k in cols else float)
            merged[k] = np.concatenate([cols.get(k, np.empty(0, dt)), np.asarray(v, dt)])
        order = np.argsort(merged["log_time"], kind="stable")
        series.columns = {k: v[order] for k, v in merged.items()}

    # access ----------------------------------------------------------------------------
    def generic_decoder(self, info):
        """mcap_ros2's decoder (bytes -> message object) for a channel."""
        from mcap_ros2.decoder import DecoderFactory
        if self._generic is None:
            self._generic = DecoderFactory()
        return self._generic.decoder_for(info.message_encoding, info.schema)

    def channel(self, topic):
        """ChannelInfo of ``topic`` (with or without the leading '/'), or None."""
        names = {topic, "/" + topic.lstrip("/")}
        for info in self.channels.values():
            if info.topic in names:
                return info
        return None

    def topics(self):
        """{topic: (type, recovered message count)}."""
        return {info.topic: (info.schema_name, len(self.series.get(cid, Series())))
                for cid, info in self.channels.items()}

    def message_count(self):
        """Messages recovered (all channels)."""
        return sum(len(s) for s in self.series.values())

    def columns(self, topic):
        """Decoded column arrays of a fixed-layout topic ({} when absent or empty)."""
        info = self.channel(topic)
        if info is None or info.id not in self.series:
            return {}
        return self.series[info.id].columns

    def decoded(self, topic):
        """[(log_time, publish_time, message)] of any topic, decoded with mcap_ros2."""
        info = self.channel(topic)
        if info is None or info.id not in self.series:
            return []
        decode = self.generic_decoder(info)
        return [(lt, pt, decode(data)) for lt, pt, data in self.series[info.id].raw]


def _fields_of(schema_name, msg):
    if schema_name == JOINT_STATE:
        if not (len(msg.position) and len(msg.velocity) and len(msg.effort)):
            return None
        return {"sec": msg.header.stamp.sec, "nanosec": msg.header.stamp.nanosec,
                "position": msg.position[0], "velocity": msg.velocity[0], "effort": msg.effort[0]}
    if schema_name == FLOAT64:
        return {"data": msg.data}
    if schema_name == CLOCK:
        return {"sec": msg.clock.sec, "nanosec": msg.clock.nanosec}
    return None


def read_log(path):
    """Read an MCAP log (see ``Log``)."""
    return Log(path).read()
