"""MCAP records read with bounds checks: the one place where a log's bytes are trusted or not.

An MCAP file (https://mcap.dev/spec) is the magic, records ``opcode u8, length u64,
content`` and, at the end, a footer and the magic again. Every read here checks the bounds
of the record (or buffer) it is in and raises ``Malformed(offset, what)`` instead of reading
past them; offsets are byte offsets in the file (or, inside a chunk, in its decompressed
records). Nothing is allocated from a length field before the bytes it claims are known to
be there. A chunk's decompression is bounded by its declared uncompressed size, which must
be at most ``MAX_CHUNK_BYTES`` and match the compressed frame's own header, and its output
is checked against the chunk's CRC (0 means "not computed" in the spec).
"""

import struct
import zlib

import numpy as np

from ..core.parameters import CHUNK_SIZE_MAX

MAGIC = b"\x89MCAP0\r\n"
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
CHUNK_INDEX, ATTACHMENT, ATTACHMENT_INDEX, STATISTICS, METADATA = 0x08, 0x09, 0x0A, 0x0B, 0x0C
METADATA_INDEX, SUMMARY_OFFSET, DATA_END = 0x0D, 0x0E, 0x0F
#: Opcodes 0x01–0x0F are the spec's, 0x80–0xFF are for user extensions; anything else
#: (0x00, 0x10–0x7F) cannot start a record.
KNOWN_OPCODES = frozenset(range(0x01, 0x10))
#: Largest uncompressed chunk accepted [bytes]: 4× the recorder's largest chunk_size.
MAX_CHUNK_BYTES = 4 * CHUNK_SIZE_MAX
COMPRESSIONS = ("", "zstd", "lz4")
#: Bytes of a Message record before its payload: opcode, length, channel u16, sequence
#: u32, log_time u64, publish_time u64.
MESSAGE_PREFIX = 1 + 8 + 2 + 4 + 8 + 8
#: Records a scan for the next intact record may resume at (see ``next_record``).
RESYNC_OPCODES = (CHUNK, METADATA, DATA_END, FOOTER)

_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")


class Malformed(Exception):
    """Bytes that break the format: ``offset`` (where) and the text (what)."""

    def __init__(self, offset, what):
        super().__init__(what)
        self.offset = offset
        self.what = what


class Fields:
    """Sequential little-endian reads of buf[pos:end] (one record's content); ``what``
    names the record in errors."""

    __slots__ = ("buf", "pos", "end", "what")

    def __init__(self, buf, pos, end, what):
        self.buf, self.pos, self.end, self.what = buf, pos, end, what

    def take(self, n, field):
        """Start of the next ``n`` bytes, or Malformed when fewer remain."""
        start = self.pos
        if n > self.end - start:
            raise Malformed(start, f"{self.what}: {field} needs {n} bytes, {self.end - start} left")
        self.pos = start + n
        return start

    def u16(self, field):
        return _U16.unpack_from(self.buf, self.take(2, field))[0]

    def u32(self, field):
        return _U32.unpack_from(self.buf, self.take(4, field))[0]

    def u64(self, field):
        return _U64.unpack_from(self.buf, self.take(8, field))[0]

    def blob(self, field, width=4):
        """A byte string prefixed by its u32 (``width`` 4) or u64 (8) length, as a view."""
        n = self.u32(field + " length") if width == 4 else self.u64(field + " length")
        start = self.take(n, field)
        return self.buf[start:start + n]

    def string(self, field):
        start = self.pos + 4
        raw = self.blob(field)
        try:
            return str(raw, "utf-8")
        except UnicodeDecodeError as exc:
            raise Malformed(start + exc.start, f"{self.what}: {field} is not UTF-8") from None

    def string_map(self, field):
        """map<string, string>: u32 byte length, then key/value strings."""
        n = self.u32(field + " length")
        inner = Fields(self.buf, self.take(n, field), self.pos, f"{self.what} {field}")
        out = {}
        while inner.pos < inner.end:
            key = inner.string("key")
            out[key] = inner.string(f"value of {key!r}")
        return out

    def rest(self):
        """Bytes left (fields added by later spec versions are allowed there)."""
        return self.end - self.pos


def frame(buf, pos, end):
    """(opcode, content start, content end) of the record at ``pos``; Malformed when its
    opcode is impossible or its length runs past ``end``."""
    if end - pos < 9:
        raise Malformed(pos, f"{end - pos} bytes left, a record header needs 9")
    opcode = buf[pos]
    if opcode not in KNOWN_OPCODES and opcode < 0x80:
        raise Malformed(pos, f"byte 0x{opcode:02x} is not a record opcode")
    (length,) = _U64.unpack_from(buf, pos + 1)
    if length > end - pos - 9:
        raise Malformed(pos, f"record (opcode 0x{opcode:02x}) of {length} bytes runs "
                             f"{length - (end - pos - 9)} bytes past the end")
    return opcode, pos + 9, pos + 9 + length


def fields(buf, opcode, start, end, where="byte"):
    """A ``Fields`` reader of one record's content, named for errors by ``where`` its
    header starts (``byte`` N of the file, or ``chunk offset`` N)."""
    return Fields(buf, start, end, f"record 0x{opcode:02x} at {where} {start - 9}")


# Record contents (spec field order) ----------------------------------------------------
def header(f):
    """(profile, library)."""
    return f.string("profile"), f.string("library")


def schema(f):
    """mcap.records.Schema (what mcap_ros2's decoder takes); data copied."""
    from mcap.records import Schema
    sid, name, encoding = f.u16("id"), f.string("name"), f.string("encoding")
    return Schema(id=sid, name=name, encoding=encoding, data=bytes(f.blob("data")))


def channel(f):
    """(id, schema_id, topic, message_encoding, metadata)."""
    return f.u16("id"), f.u16("schema_id"), f.string("topic"), f.string("message_encoding"), f.string_map("metadata")


def metadata(f):
    """(name, {key: value})."""
    return f.string("name"), f.string_map("metadata")


def message_header(f):
    """(channel_id, sequence, log_time, publish_time); f.pos is then at the payload."""
    return f.u16("channel_id"), f.u32("sequence"), f.u64("log_time"), f.u64("publish_time")


class Chunk:
    """A Chunk record's header fields and its (still compressed) records."""

    __slots__ = ("offset", "start_time", "end_time", "size", "crc", "compression", "data")

    def __init__(self, f, offset, exact=False):
        self.offset = offset
        self.start_time, self.end_time = f.u64("message_start_time"), f.u64("message_end_time")
        self.size, self.crc = f.u64("uncompressed_size"), f.u32("uncompressed_crc")
        self.compression = f.string("compression")
        self.data = f.blob("records", width=8)
        if self.compression not in COMPRESSIONS:
            raise Malformed(offset, f"chunk at byte {offset}: compression {self.compression!r} is not one of "
                                    f"zstd, lz4, '' (none)")
        if self.size > MAX_CHUNK_BYTES:
            raise Malformed(offset, f"chunk at byte {offset} declares {self.size} bytes uncompressed, more "
                                    f"than the {MAX_CHUNK_BYTES} this reader accepts")
        if exact and f.rest():
            raise Malformed(offset, f"chunk at byte {offset}: {f.rest()} bytes after its records")

    def key(self):
        """What identifies a repeated copy of the same chunk."""
        return self.start_time, self.end_time, self.size, self.crc, len(self.data)

    def records(self):
        """The decompressed records (bytes or a view), size and CRC checked; Malformed otherwise."""
        where = f"chunk at byte {self.offset}"
        data, size = self.data, self.size
        if self.compression == "zstd":
            import zstandard
            try:
                declared = zstandard.frame_content_size(data)
                if declared not in (-1, size):
                    raise Malformed(self.offset, f"{where}: its zstd frame holds {declared} bytes, the chunk "
                                                 f"header says {size}")
                dctx = zstandard.ZstdDecompressor()
                # With the content size in the frame header decompress() allocates exactly it.
                out = dctx.decompress(data) if declared == size else dctx.stream_reader(data).read(size + 1)
            except zstandard.ZstdError as exc:
                raise Malformed(self.offset, f"{where}: zstd decompression failed ({exc})") from None
        elif self.compression == "lz4":
            import lz4.frame
            try:
                declared = lz4.frame.get_frame_info(data).get("content_size", 0)
                if declared not in (0, size):
                    raise Malformed(self.offset, f"{where}: its lz4 frame holds {declared} bytes, the chunk "
                                                 f"header says {size}")
                out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
            except RuntimeError as exc:
                raise Malformed(self.offset, f"{where}: lz4 decompression failed ({exc})") from None
        else:
            out = data
        if len(out) != size:
            raise Malformed(self.offset, f"{where}: decompressed to {len(out)} bytes, the header says {size}")
        if self.crc and zlib.crc32(out) != self.crc:
            raise Malformed(self.offset, f"{where}: CRC mismatch (the records are damaged)")
        return out


def message_index(f):
    """(channel_id, record offsets int64 array) of a MessageIndex record (strict layout)."""
    channel_id, nbytes = f.u16("channel_id"), f.u32("records length")
    if nbytes % 16 or nbytes != f.rest():
        raise Malformed(f.pos, f"{f.what}: {nbytes} bytes of index entries in {f.rest()} bytes")
    pairs = np.frombuffer(f.buf, "<u8", count=nbytes // 8, offset=f.take(nbytes, "entries"))
    return channel_id, pairs[1::2].astype(np.int64)


def footer(f):
    """(summary_start, summary_offset_start, summary_crc)."""
    return f.u64("summary_start"), f.u64("summary_offset_start"), f.u32("summary_crc")


def statistics(f):
    """{channel_id: message count} of a Statistics record."""
    f.u64("message_count"), f.u16("schema_count"), f.u32("channel_count"), f.u32("attachment_count")
    f.u32("metadata_count"), f.u32("chunk_count"), f.u64("message_start_time"), f.u64("message_end_time")
    n = f.u32("channel_message_counts length")
    inner = Fields(f.buf, f.take(n, "channel_message_counts"), f.pos, f.what)
    counts = {}
    while inner.pos < inner.end:
        cid = inner.u16("channel id")
        counts[cid] = inner.u64("count")
    return counts


def metadata_crc(mapping):
    """CRC32 (8 hex digits) of a metadata mapping without its own ``crc32`` entry: the
    recorder stores it with the record so a reader can tell a damaged record."""
    text = "".join(f"{k}\0{v}\0" for k, v in sorted(mapping.items()) if k != "crc32")
    return f"{zlib.crc32(text.encode()):08x}"


# Inside a chunk ------------------------------------------------------------------------
def walk(data, pos=0, end=None):
    """Record offsets of the messages in data[pos:end] (a chunk's records) by channel, the
    (opcode, Fields) of its other records, and the Malformed that stopped the walk (None
    when it reached ``end``)."""
    offsets, others = {}, []
    end = len(data) if end is None else end
    try:
        while pos < end:
            opcode, start, stop = frame(data, pos, end)
            if opcode == MESSAGE:
                (channel_id,) = _U16.unpack_from(data, start) if stop - start >= 22 else (None,)
                if channel_id is None:
                    raise Malformed(pos, f"message record at offset {pos} has {stop - start} bytes, fewer than 22")
                offsets.setdefault(channel_id, []).append(pos)
            elif opcode in (SCHEMA, CHANNEL):
                others.append((opcode, fields(data, opcode, start, stop, "chunk offset")))
            else:
                raise Malformed(pos, f"record 0x{opcode:02x} at offset {pos} is not allowed in a chunk "
                                     "(only schemas, channels and messages)")
            pos = stop
        error = None
    except Malformed as exc:
        error = exc
    return {k: np.array(v, np.int64) for k, v in offsets.items()}, others, error


def _windows(buf, width, dtype=np.uint8):
    """Read-only view of the contiguous uint8 array ``buf`` with one row (width uint8) or
    one item (dtype of that width) at every byte offset: no copy, no index array per byte
    (numpy's sliding_window_view gives the same rows at twice the cost per call, which a
    log of many chunks pays hundreds of times)."""
    shape = (buf.size - width + 1, width) if dtype == np.uint8 else (buf.size - width + 1,)
    return np.ndarray(shape, dtype, buffer=buf, strides=(1, 1)[:len(shape)])


def rows(buf, at, width):
    """(len(at), width) uint8 copy of buf[a:a + width] for each offset a (all in bounds)."""
    if not at.size:
        return np.empty((0, width), np.uint8)
    return _windows(buf, width)[at]


def gather_u64(buf, at):
    """u64 little endian at each offset ``at`` (int64 array, all in bounds) of the uint8 array ``buf``."""
    if not at.size:
        return np.empty(0, "<u8")
    return _windows(buf, 8, "<u8")[at]


def indexed(data, indexes):
    """Check a chunk's MessageIndex offsets against its records ``data``: every offset
    starts a Message record of its channel that fits, records do not overlap, and the bytes
    between them hold no message the index misses. Returns ({channel: (sorted offsets,
    record lengths)}, the (opcode, Fields) of the other records between them), or None when
    the index does not describe the chunk."""
    parts = [(cid, off) for cid, off in indexes.items() if off.size]
    if not parts:
        return None
    buf = np.frombuffer(data, np.uint8)
    n = buf.size
    off = np.concatenate([o for _, o in parts])
    if off.min() < 0 or off.max() > n - MESSAGE_PREFIX:
        return None
    # One sort of offset·2^16 + channel (offsets < 2^28) orders both; repeats are refused below.
    key = np.sort(np.concatenate([o * 65536 + c for c, o in parts]))
    off, cid = key >> 16, key & 0xFFFF
    if np.any(buf[off] != MESSAGE):
        return None
    length = gather_u64(buf, off + 1)
    if np.any(length < MESSAGE_PREFIX - 9) or np.any(length > n):
        return None
    stop = off + 9 + length.astype(np.int64)
    if stop[-1] > n or np.any(stop[:-1] > off[1:]):
        return None
    if np.any((buf[off + 9] | (buf[off + 10].astype(np.int64) << 8)) != cid):
        return None
    gaps = np.flatnonzero(np.concatenate([[off[0] > 0], off[1:] != stop[:-1], [stop[-1] < n]]))
    starts = np.concatenate([[0], stop])[gaps]
    ends = np.concatenate([off, [n]])[gaps]
    others = []
    for a, b in zip(starts.tolist(), ends.tolist()):
        found, rest, error = walk(data, a, b)
        if found or error is not None:
            return None
        others += rest
    by_channel = {}
    for c, _ in parts:
        mine = cid == c
        by_channel[c] = (off[mine], length[mine])
    return by_channel, others


def next_record(buf, start, plausible, window=1 << 22):
    """First offset ≥ ``start`` where a record of ``RESYNC_OPCODES`` fits in ``buf`` and
    ``plausible(offset)`` accepts it, or None. Candidates are found with numpy per window."""
    arr = np.frombuffer(buf, np.uint8)
    size = arr.size
    ops = np.array(RESYNC_OPCODES, np.uint8)
    for w0 in range(start, size - 8, window):
        w1 = min(w0 + window, size - 8)
        cand = np.flatnonzero(np.isin(arr[w0:w1], ops)) + w0
        if not cand.size:
            continue
        fits = gather_u64(arr, cand + 1) <= (size - 9 - cand).astype(np.uint64)
        for p in cand[fits].tolist():
            if plausible(p):
                return p
    return None
