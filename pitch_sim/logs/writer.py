"""The recorder's file: an MCAP log that rosbag2 (Jazzy) plays, written without ROS.

``LogWriter(path, ...)`` creates the file exclusively (never overwrites; ``if_exists='suffix'``
writes ``name_1.mcap``, …), writes the header (profile ``ros2``) and the ``pitch_sim`` metadata
record right after it and fsyncs them before any message: the scenario parameters file (when
given), the start time, the topics and a ``crc32`` of the record's other entries
(``mcap_records.metadata_crc``), so a file cut short still says what was run and a damaged
record is recognised. The data-section CRC is on (mcap's default is off), so readers also see
damage to the bytes no chunk CRC covers (record headers, indexes, metadata). ``channel()`` registers a topic's channel (``cdr``,
``offered_qos_profiles``, ``topic_type_hash``) and, once per type, its ``ros2msg`` schema (full
definition in rosbag2's layout, ``pitch_sim.logs.rosbag_schema``). ``write()`` adds a message
(log_time = receive time, publish_time = source time [ns], sequence = the publisher's sequence
number); ``flush()`` writes the open chunk and flushes to the OS; ``finish()`` writes the
summary and footer. The mcap module is checked before the file is created, so a missing module
is an error that leaves no file.

I/O errors (a full disk: ENOSPC; a quota; a disk that went away) are a ``RecorderError`` whose
one line names the file, the error and how many messages reached it: ``on_disk`` counts the
messages written before the last flush that succeeded (a lower bound: a chunk that filled up and
was written since counts at the next flush), ``added`` every message handed to the writer.
After an error the writer is ``broken``: later messages are counted, not written, and
``finish`` closes the file without a summary (a reader salvages it up to its last chunk). A
file that cannot even take its header is removed (it was made by the writer, exclusively).
"""

import errno

import os
from datetime import datetime, timezone
from pathlib import Path

from ..base.validation import ParameterError
from ..core.parameters import COMPRESSIONS
from . import rosbag_schema
from .mcap_records import metadata_crc

LIBRARY = "pitch_sim recorder (mcap python)"


class RecorderError(OSError):
    """The recorder cannot (or can no longer) write its file (an I/O error: its text names the
    file, the error and what reached the file)."""


def open_output(path, if_exists="error"):
    """Create ``path`` exclusively (never overwrite); with if_exists='suffix' try name_1, name_2, ...
    Returns (file object, path). Parent folders are created."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RecorderError(f"cannot create folder {path.parent}: {exc.strerror}") from None
    candidate, n = path, 0
    while True:
        try:
            fd = os.open(candidate, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            return os.fdopen(fd, "wb", buffering=1 << 20), candidate
        except FileExistsError:
            if if_exists != "suffix":
                raise ParameterError("output", str(candidate),
                                     "exists; the recorder never overwrites a log (set if_exists:=suffix "
                                     "for a new name)") from None
            n += 1
            candidate = path.with_name(f"{path.stem}_{n}{path.suffix}")
        except OSError as exc:
            raise RecorderError(f"cannot write {candidate}: {exc.strerror}") from None


def _mcap_writer():
    try:
        from mcap.writer import CompressionType, Writer
    except ImportError:
        raise RecorderError("the Python module 'mcap' is not installed (pip install mcap, or rosdep "
                            "install pitch_sim); no file was written") from None
    return Writer, CompressionType


class LogWriter:
    """One MCAP log being written (module doc). ``metadata``: the ``pitch_sim`` record's values."""

    def __init__(self, output, if_exists="error", chunk_size=1 << 20, compression="zstd", metadata=None):
        Writer, CompressionType = _mcap_writer()
        if compression not in COMPRESSIONS:
            raise ParameterError("compression", compression, f"must be one of {', '.join(COMPRESSIONS)}")
        kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[compression]
        self.file, self.path = open_output(output, if_exists)
        self.schema_ids = {}
        self.finished = False
        self.added = self.on_disk = 0
        self.broken = None  # the RecorderError that ended writing
        self.reason = None  # its cause alone ("writing X failed: No space left on device (ENOSPC)")
        try:
            self.writer = Writer(self.file, chunk_size=chunk_size, compression=kind, enable_data_crcs=True)
            self.writer.start(profile="ros2", library=LIBRARY)
            self.add_metadata("pitch_sim", {"recorder": LIBRARY, "started_utc": datetime.now(timezone.utc).isoformat(),
                                            **(metadata or {})})
            self.file.flush()
            os.fsync(self.file.fileno())
        except OSError as exc:
            try:
                self.file.close()
            except OSError:  # (the buffered header cannot be written either)
                pass
            try:  # (made by this writer, exclusively: an empty or headless file is no log)
                os.unlink(self.path)
                gone = "; the file was removed"
            except OSError:
                gone = ""
            name = errno.errorcode.get(exc.errno, "") if exc.errno else ""
            raise RecorderError(f"cannot write {self.path}: {exc.strerror or exc}{f' ({name})' if name else ''}; "
                                f"no message was recorded{gone}") from None
        self.add = self.writer.add_message

    def channel(self, topic, type_name, qos_profiles, type_hash=""):
        """Register ``topic``'s channel (and its type's schema once); returns (channel id, problem
        text or None when the type's definition was not found)."""
        problem = None
        schema_id = self.schema_ids.get(type_name)
        if schema_id is None:
            try:
                definition = rosbag_schema.full_definition(type_name)
            except LookupError as exc:
                problem, definition = f"{type_name}: {exc}; its schema is left empty", ""
            schema_id = self.writer.register_schema(type_name, "ros2msg", definition.encode())
            self.schema_ids[type_name] = schema_id
        channel_id = self.writer.register_channel(topic, "cdr", schema_id,
                                                  rosbag_schema.channel_metadata(qos_profiles, type_hash))
        return channel_id, problem

    def failure(self, exc, doing="writing"):
        """The RecorderError of an OSError (module doc); the writer is broken from now on."""
        if isinstance(exc, RecorderError):  # (already this writer's failure: not its text inside its text)
            return self.broken or exc
        name = errno.errorcode.get(exc.errno, "") if exc.errno else ""
        self.reason = f"{doing} {self.path} failed: {exc.strerror or exc}{f' ({name})' if name else ''}"
        self.broken = RecorderError(
            f"{self.reason}; {self.on_disk} of {self.added} messages reached the file (up to its last flush): the "
            "log is incomplete, pitch-sim analyze salvages it")
        return self.broken

    def write(self, channel_id, log_time, data, publish_time, sequence):
        """Add one message (times in ns; sequence kept to 32 bits as MCAP stores it); a
        RecorderError when the file cannot take it (module doc)."""
        self.added += 1
        if self.broken is not None:
            return
        try:
            self.add(channel_id, log_time, data, publish_time, sequence & 0xFFFFFFFF)
        except OSError as exc:
            raise self.failure(exc) from None

    def add_metadata(self, name, values):
        """A metadata record, with the ``crc32`` of its entries."""
        self.writer.add_metadata(name, {**values, "crc32": metadata_crc(values)})

    def flush(self):
        """Write the open chunk and flush the file to the OS; True when it reached the file."""
        if self.broken is not None:
            return False
        added = self.added
        try:
            self.writer.flush()
        except OSError as exc:
            raise self.failure(exc, "flushing") from None
        self.on_disk = added
        return True

    def finish(self):
        """Write summary and footer and close the file; returns the file size [bytes]. A broken
        writer (or one that breaks now) only closes the file; its RecorderError is raised."""
        if self.finished:
            return self.path.stat().st_size
        self.finished = True
        try:
            if self.broken is None:
                added = self.added
                self.writer.finish()
                self.file.flush()
                self.on_disk = added
        except OSError as exc:
            self.failure(exc, "finishing")
        finally:
            try:
                self.file.close()
            except OSError as exc:  # the buffered tail could not be written
                if self.broken is None:
                    self.failure(exc, "closing")
        if self.broken is not None:
            raise self.broken
        return self.path.stat().st_size
