"""Reading a (possibly damaged) MCAP file into a ``reader.Log``: the salvage rules.

The top-level records are walked from the magic to the footer, every read bounds-checked by
``mcap_records``. Each chunk is decompressed once (bounded, CRC checked) and the message
records of a channel are located with the MessageIndex records that follow it — after
checking that they describe the chunk exactly — or, when they are missing or wrong, by
walking the chunk's records; messages are decoded by ``cdr_layouts``.

What cannot be used is skipped, and ``Log.problems`` says what and where (one line each,
with byte offsets):

* a file that ends early (recorder killed) is read up to its last complete chunk;
* a chunk whose decompression, size or CRC check fails is skipped and counted;
* bytes that do not frame as records (a damaged length or opcode, zeroed or foreign bytes)
  are skipped up to the next intact chunk, metadata record, data end or footer;
* a record whose fields do not fit its length is skipped; a repeated chunk is used once (a
  copy read before the channels of its messages were defined gives those from a later copy);
  message records outside the chunks of a chunked file are ignored;
* a metadata record with a ``crc32`` entry (the recorder's ``pitch_sim`` record) that does
  not match it is not used; the summary (schemas, channels, statistics) is used only when
  the footer's CRC matches, and then the statistics' message counts are checked;
* when nothing else was found, the data section's CRC (in its DataEnd record) is checked,
  so damage to bytes that no chunk CRC covers is reported too;
* bytes after the closing magic are ignored;
* each channel's messages come out in log-time order, as a sound file holds them
  (``series_assembly``: a chunk moved or copied ahead of the others is no reason to reorder them);
* the chunks may decompress to at most ``INFLATE_BUDGET + INFLATE_RATIO`` × the file's size
  in total (each chunk at most ``mcap_records.MAX_CHUNK_BYTES``), so memory stays
  proportional to the file whatever its length fields say.
"""

import struct
import zlib
from dataclasses import dataclass, field

import numpy as np

from . import mcap_records as rec
from .cdr_layouts import FixedDecoder, Series, keep_raw, schema_mismatch
from .mcap_records import MAGIC, Malformed
from .series_assembly import assemble

#: The chunks of a file decompress to at most INFLATE_BUDGET + INFLATE_RATIO × its size
#: [bytes]; a recorded pd log takes 1.9× (bench/results/fuzz.md), so more is a hostile file.
INFLATE_BUDGET = 1 << 28
INFLATE_RATIO = 16


@dataclass
class SeenChunk:
    """A chunk already read (by its key): where, the channels taken from it, and how many of its
    messages were on channels not defined when it was read (a later copy may still give them)."""

    offset: int
    used: set = field(default_factory=set)
    orphaned: int = 0


@dataclass
class ChannelInfo:
    """One channel: topic, schema (type) name, message encoding, channel metadata."""

    id: int
    topic: str
    schema_name: str
    message_encoding: str
    metadata: dict
    schema: object = None


class Salvage:
    """Fills ``log`` (channels, series, metadata, problems, ...) from the file's bytes."""

    def __init__(self, log):
        self.log = log
        self._decoders = {}
        self._seen = {}  # chunk key -> SeenChunk
        self._loose = []  # top-level Message records (channel, log_time, publish_time, bytes)
        self._schema_ids = {}  # channel id -> the schema id its first record named
        self._orphans = 0  # messages on channels without a channel record
        self._statistics = None
        self._summary_of = None  # footer offset whose summary was read
        self._inflated, self._budget = 0, 0

    def read(self, mv):
        """Read the summary when the file ends with a footer (its channels then name the
        messages of every chunk), walk the file, finish the series."""
        self._budget = INFLATE_BUDGET + INFLATE_RATIO * len(mv)
        at = len(mv) - len(MAGIC) - 29
        if at >= len(MAGIC) and bytes(mv[-len(MAGIC):]) == MAGIC and mv[at] == rec.FOOTER:
            try:
                opcode, start, stop = rec.frame(mv, at, len(mv) - len(MAGIC))
                if stop - start == 20:
                    self._summary(mv, at, rec.fields(mv, opcode, start, stop))
            except Malformed:
                pass  # the walk reaches the footer (or not) and says what is wrong
        self._walk(mv)
        self._finish()

    def _walk(self, mv):
        """The top-level records, from the magic to the footer or the end of the file."""
        size, pos = len(mv), len(MAGIC)
        pending = None  # (Chunk, {channel: offsets}) until its MessageIndex records are read
        in_summary = False
        while pos < size:
            try:
                opcode, start, stop = rec.frame(mv, pos, size)
            except Malformed as exc:
                resume = rec.next_record(mv, pos + 1, lambda p: self._resumable(mv, p))
                if pending is not None:
                    self._chunk(*pending, indexes_complete=False)
                    pending = None
                if resume is None:
                    self.log.problems.append(self._end_note(mv, pos, exc))
                    return
                self.log.problems.append(f"bytes {pos}–{resume} skipped ({exc.what})")
                pos, in_summary = resume, False
                continue
            if pending is not None and opcode != rec.MESSAGE_INDEX:
                self._chunk(*pending, indexes_complete=True)
                pending = None
            f = rec.fields(mv, opcode, start, stop)
            try:
                if opcode == rec.FOOTER:
                    self._footer(mv, pos, f)
                    return
                if opcode == rec.DATA_END:
                    in_summary = True
                    crc = f.u32("data_section_crc")
                    if crc and not self.log.problems and zlib.crc32(mv[:pos]) != crc:
                        self.log.problems.append(
                            f"the data section (bytes 0–{pos}) fails its CRC: bytes that no chunk CRC covers "
                            "(record headers, indexes, metadata) are damaged; what was read checked out")
                elif in_summary:
                    pass  # read from the footer's summary_start once its CRC checks
                elif opcode == rec.CHUNK:
                    pending = (rec.Chunk(f, pos), {})
                elif opcode == rec.MESSAGE_INDEX:
                    channel_id, offsets = rec.message_index(f)
                    if pending is not None:
                        pending[1][channel_id] = offsets
                else:
                    self._record(opcode, f, pos)
            except Malformed as exc:
                self.log.dropped_chunks += opcode == rec.CHUNK
                self.log.problems.append(f"{exc.what}; record skipped")
            pos = stop
        if pending is not None:
            self._chunk(*pending, indexes_complete=False)
        self.log.problems.append(f"file ends at byte {size} after a complete record (no footer)")

    @staticmethod
    def _end_note(mv, pos, exc):
        """What is wrong at ``pos`` when no intact record follows it: a cut or damage."""
        size = len(mv)
        if size - pos < 9:
            return f"file ends at byte {size} inside the record header at byte {pos} (no footer)"
        if mv[pos] in rec.KNOWN_OPCODES:
            (length,) = struct.unpack_from("<Q", mv, pos + 1)
            return (f"file ends at byte {size} inside a record of {length} bytes (opcode 0x{mv[pos]:02x}) "
                    f"that starts at byte {pos} (no footer)")
        return f"bytes {pos}–{size} skipped ({exc.what}; nothing intact follows, no footer)"

    def _resumable(self, mv, pos):
        """Whether a record that ``rec.next_record`` may resume at starts at ``pos``."""
        try:
            opcode, start, stop = rec.frame(mv, pos, len(mv))
            f = rec.fields(mv, opcode, start, stop)
            if opcode == rec.CHUNK:
                rec.Chunk(f, pos, exact=True)
            elif opcode == rec.METADATA:
                rec.metadata(f)
                return f.rest() == 0
            elif opcode == rec.DATA_END:
                return stop - start == 4
            elif opcode == rec.FOOTER:
                return stop - start == 20 and bytes(mv[stop:stop + len(MAGIC)]) == MAGIC
            return True
        except Malformed:
            return False

    def _record(self, opcode, f, pos):
        """A top-level or in-chunk record other than chunks and message indexes."""
        if opcode == rec.HEADER:
            if self.log.profile is None:
                self.log.profile, self.log.library = rec.header(f)
        elif opcode == rec.SCHEMA:
            self._register(rec.schema(f), f.what)
        elif opcode == rec.CHANNEL:
            self._register(rec.channel(f), f.what)
        elif opcode == rec.METADATA:
            name, values = rec.metadata(f)
            if "crc32" in values and rec.metadata_crc(values) != values["crc32"]:
                self.log.problems.append(f"metadata record {name!r} at byte {pos} fails its CRC (damaged); not used")
            elif name in self.log.metadata and self.log.metadata[name] != values:
                self.log.problems.append(f"metadata record {name!r} at byte {pos} differs from the first one; ignored")
            else:
                self.log.metadata.setdefault(name, values)
        elif opcode == rec.MESSAGE:
            channel_id, _, log_time, publish_time = rec.message_header(f)
            self._loose.append((channel_id, log_time, publish_time, bytes(f.buf[f.pos:f.end])))
        elif opcode >= 0x80:
            self.log.problems.append(f"record with opcode 0x{opcode:02x} at byte {pos} (a user extension) skipped")

    def _register(self, record, where):
        """Schema (mcap Schema) or channel tuple; a differing redefinition is refused."""
        if not isinstance(record, tuple):
            known = self.log.schemas.setdefault(record.id, record)
            if (known.name, known.encoding, known.data) != (record.name, record.encoding, record.data):
                self.log.problems.append(f"{where}: schema {record.id} redefined differently; ignored")
            return
        cid, schema_id, topic, encoding, meta = record
        schema = self.log.schemas.get(schema_id)
        known = self.log.channels.get(cid)
        if (known is not None and known.schema is None and schema is not None and self._schema_ids.get(cid) == schema_id
                and (known.topic, known.message_encoding) == (topic, encoding)):
            del self.log.channels[cid]  # (its first record came before its schema: the same channel, now complete)
        self._schema_ids.setdefault(cid, schema_id)
        mismatch = schema_mismatch(schema)
        if mismatch is not None and cid not in self.log.channels:
            self.log.refused.setdefault(cid, [topic, mismatch, 0])  # (its messages counted, not read)
            return
        info = ChannelInfo(cid, topic, schema.name if schema else "", encoding, meta, schema)
        known = self.log.channels.setdefault(cid, info)
        if (known.topic, known.schema_name, known.message_encoding) != (topic, info.schema_name, encoding):
            self.log.problems.append(f"{where}: channel {cid} redefined as {topic!r}; ignored")

    def _chunk(self, chunk, indexes, indexes_complete):
        """Decode one chunk (see module doc)."""
        where = f"chunk at byte {chunk.offset}"
        earlier = self._seen.get(chunk.key())
        if earlier is not None and not earlier.orphaned:
            self.log.problems.append(f"{where} repeats the chunk at byte {earlier.offset}; skipped")
            return
        if self._inflated + chunk.size > self._budget:
            self.log.dropped_chunks += 1
            self.log.problems.append(f"{where} would take the decompressed total past {self._budget} bytes "
                                     f"({INFLATE_RATIO}× the file's size + {INFLATE_BUDGET >> 20} MiB), which no "
                                     "log needs; chunk skipped")
            return
        try:
            data = chunk.records()
            self._inflated += len(data)
        except Malformed as exc:
            self.log.dropped_chunks += 1
            listed = sum(o.size for o in indexes.values())
            self.log.problems.append(f"{exc.what}; chunk skipped" + (f" ({listed} messages by its index)" if listed else ""))
            return
        seen = self._seen.setdefault(chunk.key(), SeenChunk(chunk.offset))
        checked = rec.indexed(data, indexes) if indexes else None
        if checked is not None:
            by_channel, others = checked
        else:
            if indexes_complete and indexes:
                self.log.problems.append(f"{where}: its message index does not match its records; the chunk was walked")
            walked, others, error = rec.walk(data)
            by_channel = {cid: (off, None) for cid, off in walked.items()}
            if error is not None:
                self.log.problems.append(f"{where}: {error.what} (offset {error.offset} of its {len(data)} bytes of "
                                     "records); the rest of the chunk skipped")
        for opcode, f in others:
            try:
                self._record(opcode, f, None)
            except Malformed as exc:
                self.log.problems.append(f"{where}: {exc.what}; record skipped")
        buf = np.frombuffer(data, np.uint8)
        taken = 0
        for channel_id, (offsets, lengths) in by_channel.items():
            if channel_id in seen.used:
                continue  # (from the earlier copy)
            if channel_id in self.log.refused:
                seen.used.add(channel_id)
                self.log.refused[channel_id][2] += offsets.size
                continue
            if channel_id not in self.log.channels:
                if earlier is None:
                    self._orphans += offsets.size
                    seen.orphaned += offsets.size
                continue
            if earlier is not None:  # ignored in the earlier copy: its channel was not defined yet
                self._orphans -= offsets.size
                seen.orphaned -= offsets.size
                taken += offsets.size
            seen.used.add(channel_id)
            series = self.log.series.setdefault(channel_id, Series())
            if self.log.raw:
                keep_raw(buf, offsets, series)
            else:
                self._decoder(channel_id).decode(buf, offsets, series, lengths)
        if earlier is None:
            self.log.chunks += 1
        else:
            self.log.problems.append(f"{where} repeats the chunk at byte {earlier.offset}, read before its channels "
                                     f"were defined: {taken} message(s) taken from here, the rest skipped")

    def _decoder(self, channel_id):
        dec = self._decoders.get(channel_id)
        if dec is None:
            info = self.log.channels.get(channel_id)
            ok = info is not None and info.message_encoding == "cdr"
            dec = self._decoders[channel_id] = FixedDecoder(info.schema_name if ok else "")
        return dec

    def _footer(self, mv, pos, f):
        """The footer: closing magic, trailing bytes, then the summary (unless read first)."""
        end = f.end + len(MAGIC)
        if bytes(mv[f.end:end]) != MAGIC:
            self.log.problems.append(f"the footer at byte {pos} is not followed by the MCAP magic")
        else:
            self.log.complete = True
            if end < len(mv):
                self.log.problems.append(f"{len(mv) - end} bytes after the end of the log (byte {end}) ignored")
        if self._summary_of != pos:
            self._summary(mv, pos, f)

    def _summary(self, mv, pos, f):
        """Schemas, channels and statistics of the summary the footer at ``pos`` points to,
        when its CRC matches."""
        self._summary_of = pos
        summary_start, _, crc = rec.footer(f)
        if not summary_start:
            return
        if not len(MAGIC) <= summary_start <= pos:
            self.log.problems.append(f"the footer at byte {pos} points to a summary at byte {summary_start}, "
                                 "outside the file's data; summary not used")
            return
        if crc and zlib.crc32(mv[summary_start:pos + 9 + 16]) != crc:
            self.log.problems.append(f"the summary (bytes {summary_start}–{pos}) fails its CRC; not used")
            return
        at = summary_start
        while at < pos:
            try:
                opcode, start, stop = rec.frame(mv, at, pos)
                g = rec.fields(mv, opcode, start, stop)
                if opcode == rec.STATISTICS:
                    self._statistics = rec.statistics(g)
                elif opcode in (rec.SCHEMA, rec.CHANNEL):
                    self._record(opcode, g, at)
            except Malformed as exc:
                self.log.problems.append(f"summary: {exc.what}; the rest of the summary not used")
                return
            at = stop

    def _finish(self):
        assemble(self.log, self._loose, self._orphans, self._statistics)
