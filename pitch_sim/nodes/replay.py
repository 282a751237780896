"""replay node: republish a recorded MCAP log's messages (raw CDR) with the recorded timing.

Message k is published at wall time w_0 + (log_time_k − log_time_first_replayed) / rate,
in log-time order. Parameters select topics (default: all), remap them, skip the first
``start_offset`` seconds of the log, loop, and include or drop the recorded ``/clock``.
Replaying only ``pitch/moment`` drives a plant open loop with a recorded command stream, so
a recorded run can be re-simulated with other plant parameters.

A damaged or incomplete log is replayed as far as it can be read, with a warning saying
what it lost; a file that is no log, a bad parameter or a topic not in the log is one line
``replay: error: …`` and exit status 2 (no traceback).
"""

import sys
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..base.validation import LogError, ParameterError
from ..core import parameters
from .ros_params import ParameterSet
from .spin import begin
from .stop import ignore_from_now
from .topic_finder import message_class
from .topics import wait_acknowledged

CLOCK = "/clock"


def parse_remaps(entries):
    """['from:=to', ...] -> {from: to} (names as written; leading '/' added)."""
    out = {}
    for entry in entries:
        if not entry:
            continue
        if ":=" not in entry:
            raise ParameterError("remap", entry, "must be of the form from:=to")
        src, dst = (s.strip() for s in entry.split(":=", 1))
        if not src or not dst:
            raise ParameterError("remap", entry, "must name both topics (from:=to)")
        out["/" + src.lstrip("/")] = "/" + dst.lstrip("/")
    return out


def load_messages(path, topics=(), publish_clock=True, start_offset=0.0):
    """(channels {topic: type}, [(log_time_ns, topic, bytes)] in log-time order, salvage note
    or None) of a log, read by ``logs.reader`` (a damaged or incomplete log gives what it
    still holds, and the note says what it lost; LogError when nothing can be read).
    Channels whose type is not installed here are left out unless asked for by name."""
    from ..logs.reader import Series, read_log

    wanted = {"/" + t.lstrip("/") for t in topics if t}
    log = read_log(path, raw=True)
    present = sorted(info.topic for info in log.channels.values())
    channels, skipped = {}, {}
    for info in log.channels.values():
        if (wanted and info.topic not in wanted) or (info.topic == CLOCK and not publish_clock):
            continue
        try:
            message_class(info.schema_name)
        except (ImportError, AttributeError, ValueError):
            skipped[info.topic] = info.schema_name
            continue
        if info.message_encoding == "cdr":
            channels[info.topic] = info.schema_name
    missing = wanted - set(channels) - ({CLOCK} if not publish_clock else set())
    if missing:
        raise ParameterError("topics", sorted(missing), "not in the log or not of an installed cdr type "
                             f"(it has: {', '.join(present) or 'no channels'})")
    by_id = {cid: info.topic for cid, info in log.channels.items() if info.topic in channels}
    first = min((lt for s in log.series.values() for lt, _, _ in s.raw), default=0)
    start = first + int(round(start_offset * 1e9))
    messages = sorted(((lt, by_id[cid], data) for cid in by_id for lt, _, data in log.series.get(cid, Series()).raw
                       if lt >= start), key=lambda m: m[0])
    notes = [f"not replayed (type not installed): {', '.join(f'{k} [{v}]' for k, v in sorted(skipped.items()))}"] \
        if skipped else []
    if log.problems:
        notes.insert(0, f"file {'damaged' if log.complete else 'incomplete'} ({log.note()})")
    return channels, messages, "; ".join(notes) or None


class Replay(Node):
    """Republish a log; see the module doc."""

    def __init__(self):
        super().__init__("replay")
        p = ParameterSet(self, parameters.REPLAY, lambda values, changed: None).values
        if not p["path"]:
            raise ParameterError("path", p["path"], "must name an MCAP log")
        self.rate, self.loop = p["rate"], p["loop"]
        self.remaps = parse_remaps(p["remap"])
        channels, self.messages, note = load_messages(p["path"], p["topics"], p["publish_clock"], p["start_offset"])
        if note:
            self.get_logger().warning(f"{p['path']}: {note}")
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,  # like the loop's writers (nodes.topics)
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.publishers_by_topic = {}
        for topic, type_name in channels.items():
            out = self.remaps.get(topic, topic)
            self.publishers_by_topic[topic] = self.create_publisher(message_class(type_name), out, qos)
            self.get_logger().info(f"replaying {topic} [{type_name}]" + (f" as {out}" if out != topic else ""))
        self.wait_for = p["wait_for_subscribers"]
        self.get_logger().info(f"{len(self.messages)} messages from {p['path']} at rate {self.rate:g}"
                               + (" (looping)" if self.loop else ""))

    def wait_subscribers(self, stop, timeout=10.0):
        """Block until every publisher has ``wait_for_subscribers`` subscribers (or timeout)."""
        deadline = time.monotonic() + timeout
        while self.wait_for and time.monotonic() < deadline and not stop.requested:
            if all(pub.get_subscription_count() >= self.wait_for for pub in self.publishers_by_topic.values()):
                return
            time.sleep(0.02)

    def play(self, stop):
        """Publish every message at its time until done or ``stop.requested``; the number published."""
        published = 0
        while not stop.requested and self.messages:
            first = self.messages[0][0]
            w0 = time.monotonic()
            for log_time, topic, data in self.messages:
                due = w0 + (log_time - first) / 1e9 / self.rate
                delay = due - time.monotonic()
                while delay > 0 and not stop.requested:
                    time.sleep(min(delay, 0.1))
                    delay = due - time.monotonic()
                if stop.requested:
                    return published
                self.publishers_by_topic[topic].publish(data)
                published += 1
            if not self.loop:
                break
        return published


def main(args=None):
    """``ros2 run pitch_sim replay --ros-args -p path:=run.mcap ...``; returns the exit code."""
    stop = begin(list(sys.argv if args is None else args), "replay", __doc__.split("\n\n")[0], parameters.REPLAY)
    if stop is None:
        return 0
    node = None
    code = 0
    try:
        if not stop.requested:
            node = Replay()
            node.wait_subscribers(stop)
            n = node.play(stop)
            print(f"[replay] published {n} messages", flush=True)
            wait_acknowledged(list(node.publishers_by_topic.values()), 2.0)  # deliver the tail
    except (ParameterError, LogError) as exc:
        print(f"replay: error: {exc}", file=sys.stderr, flush=True)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_from_now()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
