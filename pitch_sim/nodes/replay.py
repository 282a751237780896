"""replay node: republish a recorded MCAP log's messages (raw CDR) with the recorded timing.

Message k is published at wall time w_0 + (log_time_k − log_time_first_replayed) / rate,
in log-time order. Parameters select topics (default: all), remap them, skip the first
``start_offset`` seconds of the log, loop, and include or drop the recorded ``/clock``.
Replaying only ``pitch/moment`` drives a plant open loop with a recorded command stream, so
a recorded run can be re-simulated with other plant parameters.
"""

import time

import rclpy
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, ParameterType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..validation import ParameterError
from .recorder import message_class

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
    """(channels {topic: type}, [(log_time_ns, topic, bytes)] in log-time order) of a log."""
    from mcap.reader import make_reader

    wanted = {"/" + t.lstrip("/") for t in topics if t}
    try:
        fh = open(path, "rb")
    except OSError as exc:
        raise ParameterError("path", str(path), f"cannot be opened ({exc.strerror})") from None
    with fh:
        reader = make_reader(fh)
        try:
            summary = reader.get_summary()
        except Exception as exc:
            raise ParameterError("path", str(path), f"is not a readable MCAP log ({exc})") from None
        if summary is None:
            raise ParameterError("path", str(path), "has no summary (incomplete log); salvage it with "
                                                    "pitch-sim analyze first")
        channels = {}
        for ch in summary.channels.values():
            schema = summary.schemas.get(ch.schema_id)
            if ch.message_encoding != "cdr" or schema is None:
                continue
            if wanted and ch.topic not in wanted:
                continue
            if ch.topic == CLOCK and not publish_clock:
                continue
            channels[ch.topic] = schema.name
        missing = wanted - set(channels) - ({CLOCK} if not publish_clock else set())
        if missing:
            raise ParameterError("topics", sorted(missing), f"not in the log (it has: "
                                 f"{', '.join(sorted(c.topic for c in summary.channels.values()))})")
        start = summary.statistics.message_start_time + int(round(start_offset * 1e9))
        messages = [(m.log_time, ch.topic, bytes(m.data))
                    for _, ch, m in reader.iter_messages(topics=list(channels), start_time=start,
                                                         log_time_order=True)]
    return channels, messages


class Replay(Node):
    """Republish a log; see the module doc."""

    def __init__(self):
        super().__init__("replay")
        d = ParameterDescriptor
        self.declare_parameter("path", "", d(description="MCAP log to replay", read_only=True))
        self.declare_parameter("rate", 1.0, d(
            description="Playback rate factor (2 = twice as fast)",
            floating_point_range=[FloatingPointRange(from_value=1e-3, to_value=1e3)], read_only=True))
        self.declare_parameter("loop", False, d(description="Start again at the end", read_only=True))
        self.declare_parameter("start_offset", 0.0, d(
            description="Skip this much of the log's start [s]",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=1e9)], read_only=True))
        self.declare_parameter("topics", [""], d(
            description="Topics to replay; [''] = all", type=ParameterType.PARAMETER_STRING_ARRAY,
            read_only=True))
        self.declare_parameter("remap", [""], d(
            description="Topic remaps 'from:=to' applied when publishing",
            type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True))
        self.declare_parameter("publish_clock", True, d(
            description="Replay the log's /clock (when recorded and selected)", read_only=True))
        self.declare_parameter("wait_for_subscribers", 0, d(
            description="Wait until every replayed topic has this many subscribers (max 10 s)",
            read_only=True))
        p = {n: self.get_parameter(n).value for n in (
            "path", "rate", "loop", "start_offset", "topics", "remap", "publish_clock", "wait_for_subscribers")}
        if not p["path"]:
            raise ParameterError("path", p["path"], "must name an MCAP log")
        self.rate, self.loop = p["rate"], p["loop"]
        self.remaps = parse_remaps(p["remap"])
        channels, self.messages = load_messages(p["path"], p["topics"], p["publish_clock"], p["start_offset"])
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        self.publishers_by_topic = {}
        for topic, type_name in channels.items():
            out = self.remaps.get(topic, topic)
            self.publishers_by_topic[topic] = self.create_publisher(message_class(type_name), out, qos)
            self.get_logger().info(f"replaying {topic} [{type_name}]" + (f" as {out}" if out != topic else ""))
        self.wait_for = p["wait_for_subscribers"]
        self.get_logger().info(f"{len(self.messages)} messages from {p['path']} at rate {self.rate:g}"
                               + (" (looping)" if self.loop else ""))

    def wait_subscribers(self, timeout=10.0):
        """Block until every publisher has ``wait_for_subscribers`` subscribers (or timeout)."""
        deadline = time.monotonic() + timeout
        while self.wait_for and time.monotonic() < deadline and rclpy.ok():
            if all(pub.get_subscription_count() >= self.wait_for for pub in self.publishers_by_topic.values()):
                return
            time.sleep(0.02)

    def play(self):
        """Publish every message at its time; returns the number published."""
        published = 0
        while rclpy.ok() and self.messages:
            first = self.messages[0][0]
            w0 = time.monotonic()
            for log_time, topic, data in self.messages:
                due = w0 + (log_time - first) / 1e9 / self.rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if not rclpy.ok():
                    return published
                self.publishers_by_topic[topic].publish(data)
                published += 1
            if not self.loop:
                break
        return published


def main(args=None):
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = Replay()
        node.wait_subscribers()
        n = node.play()
        print(f"[replay] published {n} messages", flush=True)
        time.sleep(0.5)  # let reliable transport deliver the tail
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as exc:
        print(f"replay: error: {exc}", flush=True)
        code = 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    if code:
        raise SystemExit(code)


if __name__ == "__main__":
    main()
