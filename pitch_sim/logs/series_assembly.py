"""The last step of reading a log: each channel's messages as one ``Series``.

After the walk (``salvage``), a channel's columns are concatenated chunk by chunk and put in
log-time order (stable), as a sound file holds them: a chunk copied or moved ahead of the
others would put its messages out of file order, and the newest command, for one, would not
be the last. Messages of a fixed-layout type that its fast decoder could not read are decoded
with the generic one (mcap_ros2) and merged in; top-level Message records are used only in a
file without chunks; messages on channels without a channel record, and messages the
summary's statistics list but the file no longer holds, are counted in ``log.problems``, as
are the messages of a channel refused for a schema whose definition is not of its name
(``cdr_layouts.schema_mismatch``).
"""

from itertools import islice
from operator import gt, itemgetter

import numpy as np

from .cdr_layouts import FIXED_TYPES, Series, describe, fields_of


def in_time_order(columns):
    """A channel's columns ordered by log time (stable); unchanged when they already are."""
    log_time = columns.get("log_time")
    if log_time is None or log_time.size < 2 or np.all(log_time[1:] >= log_time[:-1]):
        return columns
    order = np.argsort(log_time, kind="stable")
    return {k: v[order] for k, v in columns.items()}


def assemble(log, loose, orphans, statistics):
    """Each channel's Series of ``log`` complete (module doc): ``loose`` top-level Message records
    [(channel, log_time, publish_time, bytes)], ``orphans`` messages already dropped for want of a
    channel record, ``statistics`` {channel: count} of a usable summary (or None)."""
    if loose:
        if log.chunks or log.dropped_chunks:
            log.problems.append(f"{len(loose)} message record(s) outside the chunks of a chunked "
                                 "file ignored (damaged records)")
        else:
            for channel_id, log_time, publish_time, data in loose:
                log.series.setdefault(channel_id, Series()).raw.append((log_time, publish_time, data))
    for cid, s in log.series.items():
        if cid in log.refused:  # (loose messages of a refused channel)
            log.refused[cid][2] += len(s)
    for topic, why, count in log.refused.values():
        log.problems.append(f"channel {topic}: {why}; the channel and its {count} message(s) not used")
    orphans += sum(len(s) for cid, s in log.series.items() if cid not in log.channels and cid not in log.refused)
    log.series = {cid: s for cid, s in log.series.items() if cid in log.channels}
    if orphans:
        log.problems.append(f"{orphans} message(s) on channels without a channel record ignored")
    for channel_id, series in log.series.items():
        series.columns = in_time_order({k: np.concatenate(v) for k, v in series.columns.items()})
        times = list(map(itemgetter(0), series.raw))
        if any(map(gt, times, islice(times, 1, None))):
            series.raw.sort(key=itemgetter(0))  # (stable)
        info = log.channels.get(channel_id)
        if series.raw and info is not None and info.schema_name in FIXED_TYPES and not log.raw:
            decode_raw(log, info, series)
    missing = {}
    for channel_id, expected in (statistics or {}).items():
        info, series = log.channels.get(channel_id), log.series.get(channel_id, Series())
        got = len(series) + series.undecodable + series.unusable
        if info is not None and got < expected:
            missing[info.topic] = expected - got
    if missing:
        log.problems.append(f"{sum(missing.values())} of the {sum(statistics.values())} messages the "
                             "summary's statistics list are missing ("
                             + ", ".join(f"{k}: {v}" for k, v in sorted(missing.items())) + ")")


def decode_raw(log, info, series):
    """Decode raw messages of a fixed-layout type with the generic decoder, merge, sort."""
    decode = log.generic_decoder(info)
    extra = {k: [] for k in ("log_time", "publish_time")}
    for log_time, publish_time, data in series.raw:
        msg = decode(data) if decode else None
        if msg is None:
            series.undecodable += 1
            continue
        values = fields_of(info.schema_name, msg)
        if values is None:
            series.unusable += 1
            series.unusable_example = series.unusable_example or describe(info.schema_name, msg)
            continue
        extra["log_time"].append(log_time)
        extra["publish_time"].append(publish_time)
        for k, v in values.items():
            extra.setdefault(k, []).append(v)
    series.fallback = len(extra["log_time"])
    series.raw = []
    if series.undecodable:
        reason = log.decoder_failure(info) or "bytes not of its type"
        log.problems.append(f"{info.topic}: {series.undecodable} message(s) could not be decoded ({reason}); "
                             "dropped")
    if series.unusable:
        log.problems.append(f"{info.topic}: {series.unusable} message(s) lack what the topic contract needs "
                                 f"(e.g. {series.unusable_example}; a pitch state has one joint named "
                                 f"'pitch', with position, velocity and effort); dropped")
    if not series.fallback:
        return
    cols = series.columns
    merged = {}
    for k, v in extra.items():
        dt = np.int64 if k.endswith("time") else (cols[k].dtype if k in cols else float)
        merged[k] = np.concatenate([cols.get(k, np.empty(0, dt)), np.asarray(v, dt)])
    order = np.argsort(merged["log_time"], kind="stable")
    series.columns = {k: v[order] for k, v in merged.items()}
