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
from ..logs import replay_plan
from ..core import parameters
from .ros_params import ParameterSet
from .spin import begin
from .stop import ignore_from_now
from .topic_finder import message_class
from .topics import wait_acknowledged

def type_available(type_name):
    """True when the ROS message type ``pkg/msg/Type`` is installed here."""
    try:
        message_class(type_name)
    except (ImportError, AttributeError, ValueError):
        return False
    return True


def plan(path, topics=(), publish_clock=True, start_offset=0.0, remap=()):
    """``logs.replay_plan.plan`` (messages and resolved remaps) with the installed message types."""
    return replay_plan.plan(path, topics, publish_clock, start_offset, type_available, remap)


class Replay(Node):
    """Republish a log; see the module doc."""

    def __init__(self):
        super().__init__("replay")
        p = ParameterSet(self, parameters.REPLAY, lambda values, changed: None).values
        if not p["path"]:
            raise ParameterError("path", p["path"], "must name an MCAP log")
        self.rate, self.loop = p["rate"], p["loop"]
        replay_plan.parse_remaps(p["remap"])  # (its form first, before the log is read)
        channels, self.remaps, self.messages, note = plan(p["path"], p["topics"], p["publish_clock"],
                                                          p["start_offset"], p["remap"])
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
        counts = {topic: pub.get_subscription_count() for topic, pub in self.publishers_by_topic.items()}
        short = {topic: n for topic, n in counts.items() if n < self.wait_for}
        if self.wait_for and short and not stop.requested:
            self.get_logger().warning(
                f"wait_for_subscribers={self.wait_for}: after {timeout:g} s "
                + ", ".join(f"{self.remaps.get(t, t)} has {n}" for t, n in sorted(short.items()))
                + "; replaying anyway (select topics with -p topics:=[...] to wait only for those)")

    def play(self, stop):
        """Publish every message at its time until done or ``stop.requested``; the number published."""
        published = 0
        while not stop.requested and self.messages:
            w0 = time.monotonic()
            for (_, topic, data), offset in zip(self.messages, replay_plan.due(self.messages, self.rate)):
                due = w0 + offset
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
