"""Fast, ROS-free reading of MCAP logs that salvages what a damaged file still holds.

``read_log(path)`` maps the file, checks it can be a log (a file that cannot — missing, a
directory, not a regular file, unreadable, empty, no MCAP magic — is a ``LogError`` naming
it and what is wrong) and reads it with ``salvage`` (the salvage rules, every read
bounds-checked by ``mcap_records``). The ``Log`` holds the channels, each channel's decoded
``Series`` (numpy columns of the fixed-layout types, raw CDR of the others, see
``cdr_layouts``), the metadata records, and ``problems``: one line per thing that was
skipped, with its byte offset.
"""

import mmap
import stat
from pathlib import Path

from ..base.validation import LogError
from .cdr_layouts import CLOCK, FLOAT64, JOINT_STATE, GenericDecoder, Series
from .mcap_records import MAGIC
from .salvage import ChannelInfo, Salvage

__all__ = ["CLOCK", "FLOAT64", "JOINT_STATE", "ChannelInfo", "Log", "LogError", "Series", "read_log"]


def regular_file(path):
    """Check that ``path`` names a regular file that is not empty (LogError otherwise)."""
    try:
        info = path.stat()
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot be read ({exc.strerror})") from None
    if stat.S_ISDIR(info.st_mode):
        raise LogError(f"{path}: is a directory, not a log")
    if not stat.S_ISREG(info.st_mode):
        raise LogError(f"{path}: is not a regular file, not a log")
    if info.st_size == 0:
        raise LogError(f"{path}: file is empty (0 bytes), not a log")


def is_mcap(path):
    """Whether ``path`` is a regular file starting with the MCAP magic (LogError when it is
    not a readable regular file)."""
    regular_file(path)
    try:
        with open(path, "rb") as fh:
            return fh.read(len(MAGIC)) == MAGIC
    except OSError as exc:
        raise LogError(f"{path}: cannot be read ({exc.strerror})") from None


def map_file(path):
    """Read-only memoryview of the whole file after checking it can be an MCAP log.

    The mmap is not closed explicitly: it is released with the last view of it, so no
    'exported pointers' error can come from a view that is still alive."""
    if not is_mcap(path):
        raise LogError(f"{path}: not an MCAP file (the first 8 bytes are not the MCAP magic)")
    try:
        with open(path, "rb") as fh:
            return memoryview(mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ))
    except OSError as exc:
        raise LogError(f"{path}: cannot be read ({exc.strerror})") from None


class Log:
    """Everything read from one MCAP file (see module doc). ``raw=True`` keeps every
    message's CDR bytes undecoded (for republishing)."""

    def __init__(self, path, raw=False):
        self.path = Path(path)
        self.raw = raw
        self.profile = None
        self.library = None
        self.schemas = {}
        self.channels = {}
        self.refused = {}  # channel id -> [topic, why, messages]: channels not read (salvage)
        self.metadata = {}
        self.series = {}
        self.complete = False  # footer and closing magic reached
        self.problems = []
        self.chunks = 0
        self.dropped_chunks = 0
        self._generic = None

    @property
    def problem(self):
        """All problems joined ('; '), or None."""
        return "; ".join(self.problems) if self.problems else None

    def condition(self):
        """' (file incomplete: …)' / ' (file damaged: …)' to end an error message, '' for a sound log."""
        if not self.problems:
            return ""
        return f" (file {'damaged' if self.complete else 'incomplete'}: {self.note()})"

    def note(self, limit=3):
        """One line: the first ``limit`` problems and how many more there are."""
        shown = "; ".join(self.problems[:limit])
        more = len(self.problems) - limit
        return shown + (f" (and {more} more)" if more > 0 else "")

    # reading -------------------------------------------------------------------------
    def read(self):
        """Read the file (see module doc); raises LogError when it cannot be a log."""
        Salvage(self).read(map_file(self.path))
        return self

    # access ----------------------------------------------------------------------------
    def generic_decoder(self, info):
        """bytes -> message (None when undecodable) for a channel, or None when its schema
        cannot be used (mcap_ros2; see cdr_layouts.GenericDecoder)."""
        if self._generic is None:
            self._generic = GenericDecoder()
        return self._generic.decoder_for(info)

    def decoder_failure(self, info):
        """Why ``generic_decoder(info)`` gave no decoder, or None."""
        failed = self._generic.failed if self._generic else {}
        return failed.get(info.schema.id if info.schema else None)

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
        """[(log_time, publish_time, message)] of any topic, decoded with mcap_ros2
        (messages it cannot decode are left out)."""
        info = self.channel(topic)
        if info is None or info.id not in self.series:
            return []
        decode = self.generic_decoder(info)
        if decode is None:
            return []
        out = ((lt, pt, decode(data)) for lt, pt, data in self.series[info.id].raw)
        return [m for m in out if m[2] is not None]


def read_log(path, raw=False):
    """Read an MCAP log (see ``Log``)."""
    return Log(path, raw).read()
