"""What a replay of a log publishes, and when (ROS-free: testable without a ROS graph).

``load_messages`` reads the log with ``reader.read_log(raw=True)`` — the same salvage rules and
bounds checks as ``pitch-sim analyze``: a damaged or incomplete log gives what it still holds
and a note saying what it lost; a file that is no log is a LogError — and returns the channels
to replay and their messages (raw CDR) in log-time order. ``topics`` selects by name: an
absolute name, or a relative one (``pitch/moment``) that matches that topic of the log's one
loop in whatever namespace it was recorded (``logs.loops``; a log with several loops needs the
absolute name). ``type_available(type_name)`` says whether a message type can be published here
(the node passes a check of the installed ROS message packages; channels of other types are
left out and named in the note). ``parse_remaps`` reads the ``remap`` parameter; ``plan`` also
resolves its sources as ``topics`` resolves its entries (``pitch/moment:=/uav3/pitch/moment`` on a
log of /uav1 renames /uav1/pitch/moment) and refuses a source the replay would not publish (not in
the log, or not selected), so no remap is ignored silently; destinations are absolute. And
``due(messages, rate)`` gives each message's wall time offset [s] from the first: message k is
due (log_time_k − log_time_0) / rate after it.
"""

from operator import itemgetter

from ..base.validation import LogError, ParameterError
from . import loops
from .reader import Series, read_log

CLOCK = "/clock"


def parse_remaps(entries):
    """['from:=to', ...] -> {from: to}: from as written (``plan`` resolves it), to absolute."""
    out = {}
    for entry in entries:
        if not entry:
            continue
        if ":=" not in entry:
            raise ParameterError("remap", entry, "must be of the form from:=to")
        src, dst = (s.strip() for s in entry.split(":=", 1))
        if not src or not dst:
            raise ParameterError("remap", entry, "must name both topics (from:=to)")
        out[src] = "/" + dst.lstrip("/")
    return out


def resolve_topics(log, topics):
    """The log's topic names for the ``topics`` parameter's entries (module doc)."""
    wanted = set()
    found = loops.find_loops(log)
    for entry in (t for t in topics if t):
        if entry.startswith("/") or entry == "clock":
            wanted.add("/" + entry.lstrip("/"))
        elif len(found) == 1:
            wanted.add(found[0].topic(entry))
        elif found:
            raise ParameterError("topics", entry, "is relative and the log holds the loops "
                                 + ", ".join(loop.namespace for loop in found) + ": give the absolute name")
        else:
            wanted.add("/" + entry)
    return wanted


def resolve_remaps(log, remaps, channels):
    """{log topic: published name} for ``parse_remaps``'s {from: to}: each ``from`` resolved as a
    ``topics`` entry; ParameterError naming the entry when the replay does not publish it."""
    out = {}
    present = sorted(info.topic for info in log.channels.values())
    for src, dst in remaps.items():
        entry = f"{src}:={dst}"
        try:
            (topic,) = resolve_topics(log, [src])
        except ParameterError as exc:
            raise ParameterError("remap", entry, exc.rule) from None
        if topic not in present:
            raise ParameterError("remap", entry, f"{topic} is not in the log (it has: {', '.join(present) or 'no channels'})")
        if topic not in channels:
            raise ParameterError("remap", entry, f"{topic} is not replayed (replayed: {', '.join(sorted(channels))})")
        if topic in out:
            raise ParameterError("remap", entry, f"{topic} is remapped twice")
        out[topic] = dst
    return out


def definition_mismatch(schema):
    """None when a channel's ``ros2msg`` definition declares the fields of the type it is named
    (or cannot be checked: none recorded, another encoding, the type's .msg not installed here),
    else one line (``cdr_layouts.schema_mismatch``, for every installed type): a replay publishes
    each message under its schema's name, so a subscriber would decode it as another type."""
    from .cdr_layouts import declared_fields, schema_mismatch
    from .rosbag_schema import full_definition

    why = schema_mismatch(schema)
    if why is not None or schema is None or schema.encoding != "ros2msg" or not schema.data:
        return why
    try:
        want = declared_fields(full_definition(schema.name))
    except Exception:  # (DefinitionNotFound, an unreadable .msg: not checked, as an empty definition)
        return None
    got = declared_fields(bytes(schema.data).decode("utf-8", "replace"))
    if got == want:
        return None
    shown = ", ".join(got[:6]) + (", …" if len(got) > 6 else "") if got else "no fields"
    return (f"its schema is named {schema.name} but its definition declares {shown}, not "
            f"{', '.join(want)} (a channel's definition must declare its type's fields)")


def load_messages(path, topics=(), publish_clock=True, start_offset=0.0, type_available=lambda name: True):
    """(channels {topic: type}, [(log_time_ns, topic, bytes)] in log-time order, note or None)
    of a log (module doc); LogError when nothing can be read, ParameterError for a selected
    topic the log does not have."""
    channels, _, messages, note = plan(path, topics, publish_clock, start_offset, type_available)
    return channels, messages, note


def plan(path, topics=(), publish_clock=True, start_offset=0.0, type_available=lambda name: True, remap=()):
    """``load_messages``'s (channels, messages, note) with the ``remap`` entries resolved between
    them: (channels, {log topic: published name}, messages, note)."""
    log = read_log(path, raw=True)
    wanted = resolve_topics(log, topics)
    present = sorted(info.topic for info in log.channels.values())
    channels, skipped = {}, {}
    mismatched = {topic: why for topic, why, _ in log.refused.values()}  # (cdr_layouts.schema_mismatch)
    for info in log.channels.values():
        if (wanted and info.topic not in wanted) or (info.topic == CLOCK and not publish_clock):
            continue
        if not type_available(info.schema_name):
            skipped[info.topic] = info.schema_name
            continue
        why = definition_mismatch(info.schema)
        if why is not None:  # (published under its name, it would be decoded as another type)
            mismatched[info.topic] = why
            continue
        if info.message_encoding == "cdr":
            channels[info.topic] = info.schema_name
    missing = wanted - set(channels) - ({CLOCK} if not publish_clock else set())
    if missing:
        raise ParameterError("topics", sorted(missing), "not in the log or not of an installed cdr type "
                             f"(it has: {', '.join(present) or 'no channels'})")
    remaps = resolve_remaps(log, parse_remaps(remap), channels)
    by_id = {cid: info.topic for cid, info in log.channels.items() if info.topic in channels}
    first = min((min(map(itemgetter(0), s.raw)) for s in log.series.values() if s.raw), default=0)
    start = first + int(round(start_offset * 1e9))
    messages = []
    for cid, topic in by_id.items():  # then one stable sort: equal log times keep this order
        messages += [(lt, topic, data) for lt, _, data in log.series.get(cid, Series()).raw if lt >= start]
    messages.sort(key=itemgetter(0))
    if not messages:
        raise LogError(f"{log.path}: no message to replay" + (" after the start offset" if start_offset else "")
                       + log.condition())
    notes = [f"not replayed (type not installed): {', '.join(f'{k} [{v}]' for k, v in sorted(skipped.items()))}"] \
        if skipped else []
    notes += [f"not replayed: {topic}: {why}" for topic, why in sorted(mismatched.items())]
    if log.problems:
        notes.insert(0, f"file {'damaged' if log.complete else 'incomplete'} ({log.note()})")
    return channels, remaps, messages, "; ".join(notes) or None


def due(messages, rate):
    """Wall offsets [s] from the first message at which each message is published (module doc)."""
    if not messages:
        return []
    first = messages[0][0]
    return [(log_time - first) / 1e9 / rate for log_time, _, _ in messages]
