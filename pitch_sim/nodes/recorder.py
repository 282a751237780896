"""recorder node: writes the loop's topics to an MCAP file that rosbag2 (Jazzy) plays.

The parts: ``topic_finder`` (which topics, subscribed when), ``pitch_sim.logs.writer`` (the file:
layout, never overwriting, flushing) and ``pitch_sim.logs.completeness`` (what the recording is
missing, from the publishers' sequence numbers and the states' steps). This node wires them:
each raw message is accounted, then written unchanged (log_time = receive time [ns],
publish_time = source timestamp [ns], sequence = the publisher's sequence number).

A missing message is never silent: a recorder that starts late logs from which publisher
message and which simulation step it has data; every gap is logged when it is found; on exit
the summary gives, per topic, received, written and missing (before the first, gaps), the
state steps recorded and any missing tail (from the plant's final /diagnostics), and the same
report goes into the log as the ``pitch_sim_completeness`` metadata record.

Subscriptions follow ``topic_finder``: each topic once it has a publisher, transient local
where its publishers offer it (the loop's writers do), so the log holds every message from
the first whatever the start order.

Durability: the open chunk is written and the file flushed every ``flush_interval`` s, so a
SIGKILL loses at most that much; SIGINT/SIGTERM first drain the subscription queues (until
no message sent before the signal came for ``drain_idle`` s, at most 4 s; a drain that lasts
more than 0.5 s says so), then write the summary and footer: with nothing in flight the
recorder closes within a second of Ctrl-C.
"""

import json
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from ..base.validation import ParameterError
from ..core import parameters
from ..logs.completeness import Completeness, state_stamp
from ..logs.writer import LogWriter, RecorderError
from .log_rate import RateLimited
from .plant_diagnostics import plant_values
from .spin import begin
from .stop import ignore_from_now

#: Longest drain [s] after a stop request: less than the 5 s after which ros2 launch escalates
#: SIGINT to SIGTERM (and then to SIGKILL).
DRAIN_TIMEOUT = 4.0
#: A drain longer than this [s] says what it waits for.
DRAIN_NOTICE = 0.5
DIAGNOSTICS = "/diagnostics"


class TopicStats:
    """Per-topic counts of the node: received callbacks, messages handed to the writer
    (``written``), those that reached the file by the last successful flush (``on_disk``); its
    channel."""

    def __init__(self, topic, type_name):
        self.topic, self.type_name = topic, type_name
        self.received = self.written = self.on_disk = 0
        self.channel_id = None


class Recorder(Node):
    """Record topics (raw CDR) to one MCAP file; see the module doc."""

    def __init__(self, **kwargs):
        from rclpy.clock import Clock, ClockType

        from ..core.scenario import load_params
        from .ros_params import ParameterSet
        from .topic_finder import TopicFinder

        super().__init__("recorder", **kwargs)
        p = ParameterSet(self, parameters.RECORDER, lambda values, changed: None).values
        self.drain_idle = p["drain_idle"]
        self.stop_ns = None
        self._gap_log = RateLimited(self.get_logger(), 1.0)
        self.sent_before_stop = 0
        names = [t for t in p["topics"] if t]
        if not names:
            raise ParameterError("topics", p["topics"], "must name at least one topic")
        self.wanted = {self.resolve_topic_name(t): t for t in names}
        scenario_text, dt = "", None
        if p["scenario"]:
            try:
                scenario_text = Path(p["scenario"]).read_text()
            except OSError as exc:
                raise ParameterError("scenario", p["scenario"], f"cannot be read ({exc.strerror})") from None
            try:
                dt = float(load_params(p["scenario"], self.get_namespace())[0].get("dt", 0.001))
            except ParameterError as exc:
                self.get_logger().warning(f"{exc}; state steps from the stamps alone")
        meta = {"topics": ",".join(self.wanted)}
        if scenario_text:
            meta.update(scenario_file=str(p["scenario"]), scenario_yaml=scenario_text)
        self.state_topic = self.resolve_topic_name("pitch/state")
        self.plant_node = self.state_topic[:-len("/pitch/state")] + "/plant"  # the plant of this namespace
        self.diagnostics_topic = self.resolve_topic_name(DIAGNOSTICS)
        self.completeness = Completeness(self.state_topic, dt)
        self.stats = {}
        self.log = LogWriter(p["output"] or datetime.now(timezone.utc).strftime("pitch_sim_%Y%m%d_%H%M%S.mcap"),
                             p["if_exists"], p["chunk_size"], p["compression"], meta)
        self.path = self.log.path
        self.finished = False
        try:
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            self.flush_timer = self.create_timer(p["flush_interval"], self.flush, clock=steady)
            self.get_logger().info(
                f"recording {', '.join(self.wanted)} to {self.path.resolve()} "
                f"(compression {p['compression']}, flush every {p['flush_interval']:g} s)")
            gate = self.resolve_topic_name(p["gate_topic"]) if p["gate_topic"] else ""
            wait_for = [self.resolve_topic_name(t) for t in p["wait_for_publishers"] if t]
            self.finder = TopicFinder(self, self.wanted, p["qos_depth"], self._callback, gate, wait_for,
                                      p["gate_timeout"])
            self.discovery_timer = self.create_timer(p["discovery_period"], self._discover, clock=steady)
        except BaseException:  # e.g. a signal while starting: still leave a complete file
            self.finish()
            raise

    @property
    def subs(self):
        return self.finder.subs

    @property
    def failure(self):
        """The RecorderError that stopped the writing (a full disk, …), or None."""
        return self.log.broken

    def flush(self):
        """The open chunk to the file; the per-topic counts of what reached it."""
        try:
            if self.log.flush():
                for stats in self.stats.values():
                    stats.on_disk = stats.written
        except RecorderError as exc:
            self._failed(exc)

    def _failed(self, exc):
        """Writing failed (once): say so in one line; messages from now on are counted, not written."""
        if not getattr(self, "_said_failure", False):
            self._said_failure = True
            self.get_logger().error(str(exc))

    def _discover(self):
        self.finder.discover()
        if self.finder.complete:
            self.destroy_timer(self.discovery_timer)

    def _register(self, stats):
        """Channel of a topic, with the QoS and type hash of its publishers now in the graph."""
        from ..logs import rosbag_schema

        infos = [i for i in self.get_publishers_info_by_topic(stats.topic) if i.topic_type == stats.type_name]
        qos = [rosbag_schema.qos_from_rclpy(i.qos_profile) for i in infos]
        type_hash = rosbag_schema.type_hash_text(infos[0].topic_type_hash) if infos else ""
        channel_id, problem = self.log.channel(stats.topic, stats.type_name, qos, type_hash)
        if problem:
            self.get_logger().error(problem)
        self.get_logger().info(f"recording {stats.topic} [{stats.type_name}] offered by {len(infos)} publisher(s)")
        return channel_id

    def _account(self, topic, data, sequence):
        """Completeness of one message; logs what it shows missing."""
        stamp = None
        if topic == self.state_topic:
            stamp = state_stamp(data)
        sub = self.finder.subs.get(topic)
        source = self.completeness.source_of(topic, data)
        event, missing, steps = self.completeness.add(topic, sequence, stamp,
                                                      sub.get_publisher_count() if sub is not None else None,
                                                      source=source)
        if source:  # another loop's plant (or another node) on the global /diagnostics
            if event == "first":
                self.get_logger().info(f"{topic}: also receiving {source} (another loop's): recorded, not "
                                       "counted toward this loop's completeness")
            return
        if event is not None:
            self._report(topic, event, sequence, max(missing, steps), stamp)
        if topic == self.diagnostics_topic:
            self._plant_status(data)

    def _report(self, topic, event, sequence, missing, stamp):
        """Log a first message (from which message and step), a restart or a gap."""
        dt = self.completeness.steps.dt
        where = ""
        if stamp is not None:
            where = f" (state t = {stamp * 1e-9:.6g} s" + (f", step {round(stamp * 1e-9 / dt)})" if dt else ")")
        log = self.get_logger()
        if event == "first" and not missing:
            log.info(f"{topic}: recording from the publisher's first message{where}")
        elif event == "first":
            log.warning(f"{topic}: recording from the publisher's message #{sequence}{where}; the {missing} "
                        f"it sent before were not received")
        elif event == "another" and not missing:
            log.info(f"{topic}: one more publisher, from its first message{where}")
        elif event == "another":
            log.warning(f"{topic}: one more publisher, from its message #{sequence}{where}; the {missing} it sent "
                        "before were not received")
        elif event == "restart":
            log.warning(f"{topic}: a new publisher from its message #{sequence}{where} (a restarted plant, or "
                        f"another publisher)" + (f"; its {missing} messages before were not received"
                                                 if missing else ""))
        else:
            self._gap_log.warning(f"{topic}: {missing} message(s) lost before #{sequence}{where}")

    def _plant_status(self, data):
        """The plant's final t from its /diagnostics (mode finished), for the missing tail."""
        try:
            msg = deserialize_message(data, DiagnosticArray)
        except Exception:  # noqa: BLE001 - not ours to judge; it is recorded as it came
            return
        values = plant_values(msg, self.plant_node)
        if values is not None:
            self.completeness.steps.final_t = float(values["t"]) if values.get("mode") == "finished" else None

    def _callback(self, topic, type_name):
        stats = self.stats[topic] = TopicStats(topic, type_name)
        write, account = self.log.write, self._account

        def on_message(data, info):
            stats.received += 1
            sequence = info.get("publication_sequence_number") or 0
            account(topic, data, sequence)
            if self.stop_ns is not None and info["source_timestamp"] < self.stop_ns:
                self.sent_before_stop += 1
            if self.log.broken is not None:
                return
            if stats.channel_id is None:
                stats.channel_id = self._register(stats)
            try:
                write(stats.channel_id, info["received_timestamp"], data, info["source_timestamp"], sequence)
            except RecorderError as exc:
                self._failed(exc)
                return
            stats.written += 1
        return on_message

    def serve(self):
        """Composed layout: write the messages already delivered (no executor turn); their count."""
        from . import topics

        callbacks = self.finder.callbacks
        return sum(topics.serve(sub, callbacks[topic]) for topic, sub in list(self.subs.items()))

    def finish(self):
        """Write the completeness record, summary and footer, close the file, print the counts."""
        if self.finished:
            return
        self.finished = True
        size = None
        lines = self.completeness.lines()
        try:
            if self.log.broken is None:
                self.log.add_metadata("pitch_sim_completeness", {"report": json.dumps(self.completeness.report()),
                                                                 "lines": "\n".join(lines)})
            size = self.log.finish()
            for stats in self.stats.values():
                stats.on_disk = stats.written
        except RecorderError as exc:  # (before OSError, its base: not its text wrapped in another)
            self._failed(exc)
        except OSError as exc:
            self._failed(self.log.failure(exc, "finishing"))
            self._close_quietly()
        # The context may already be shut down (signal): report on stdout, not rosout.
        for s in self.stats.values():
            account = self.completeness.topics.get(s.topic)
            missing = (f"missing {account.missing} (before the first {account.before_first}, gaps {account.gaps})"
                       if account else "none of this loop's (only other loops', below)" if s.received
                       else "nothing received")
            print(f"[recorder] {s.topic}: received {s.received}, written {s.on_disk}, "
                  f"dropped {s.received - s.on_disk}, {missing}", flush=True)
        for line in lines[len(self.completeness.topics):]:  # (the per-topic lines are printed above)
            print(f"[recorder] {line}", flush=True)
        total_r = sum(s.received for s in self.stats.values())
        total_w = sum(s.on_disk for s in self.stats.values())
        if self.log.broken is not None:  # (the counts of the summary below, not those when it broke)
            self.log.broken = RecorderError(f"{self.log.reason or self.log.broken}; {total_w} of the {total_r} "
                                            "messages received reached the file (up to its last flush): the log "
                                            "is incomplete, pitch-sim analyze salvages it")
            print(f"[recorder] error: {self.log.broken}", flush=True)
        if not total_r:
            print(f"[recorder] {self.nothing_received()}", flush=True)
        print(f"[recorder] closed {self.path.resolve()}: received {total_r}, written {total_w}, "
              f"missing {self.completeness.missing()}, {size if size is not None else '?'} bytes"
              + (" (incomplete)" if self.log.broken is not None else ""), flush=True)

    def nothing_received(self):
        """One line for a recording that received nothing: why, and what to do."""
        import os

        where = f"ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID') or 0}, namespace {self.get_namespace()}"
        if not self.subs:
            return (f"received nothing: no publisher of {', '.join(self.wanted)} appeared ({where}) while it ran; "
                    "the loop ran in another domain or namespace, or ended before this recorder started (a plant "
                    "stays its linger, 5 s, after a run): start the recorder before the loop or within the linger, "
                    "with the loop's ROS_DOMAIN_ID and -r __ns:=NS")
        return (f"received nothing: subscribed to {', '.join(self.subs)} ({where}), but their publishers sent "
                "nothing it could receive (a volatile publisher sends only what comes after the match; "
                "pitch_sim's nodes offer their history): start the recorder before the loop")

    def _close_quietly(self):
        try:
            self.log.file.close()
        except OSError:
            pass


def spin_until_stopped(node, stop, drain_timeout=DRAIN_TIMEOUT):
    """Take messages as a ``topics.Observer`` (all delivered messages at once, an executor turn
    only for timers and services) until a stop request; then keep taking them until none that
    was sent before the request came for ``node.drain_idle`` s (or ``drain_timeout`` s passed),
    so everything sent before the signal, including samples the transport repairs late, is
    written. A drain that lasts says what it waits for."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from . import topics

    executor = SingleThreadedExecutor()
    executor.add_node(node)
    observer = topics.Observer(node, lambda: node.subs.values(), node.serve)
    while not stop.requested and rclpy.ok() and node.failure is None:
        observer.spin(executor, 0.1)
    node.stop_ns = time.time_ns()
    if node.failure is not None:  # nothing more can be written
        executor.remove_node(node)
        return
    start = time.monotonic()
    deadline = start + drain_timeout
    idle_since, seen, said = start, node.sent_before_stop, False
    while rclpy.ok() and time.monotonic() < deadline and time.monotonic() - idle_since < node.drain_idle:
        observer.spin(executor, 0.02)
        node.serve()
        if node.sent_before_stop != seen:
            idle_since, seen = time.monotonic(), node.sent_before_stop
        if not said and time.monotonic() - start > DRAIN_NOTICE:
            said = True
            print(f"[recorder] stopping: still receiving messages sent before the stop ({seen} so far); "
                  f"writing them until none comes for {node.drain_idle:g} s (at most {drain_timeout:g} s)",
                  flush=True)
    executor.remove_node(node)


def main(args=None):
    """``ros2 run pitch_sim recorder [--ros-args -p output:=run.mcap ...]``; returns the exit code."""
    import rclpy

    stop = begin(list(sys.argv if args is None else args), "recorder", __doc__.split("\n\n")[0],
                 parameters.RECORDER)
    if stop is None:
        return 0
    node = None
    code = 0
    try:
        if not stop.requested:
            node = Recorder()
            spin_until_stopped(node, stop)
    except ParameterError as exc:
        print(f"recorder: error: {exc}", file=sys.stderr, flush=True)
        code = 2
    except RecorderError as exc:  # (it could not open or start its file)
        print(f"recorder: error: {exc}", file=sys.stderr, flush=True)
        code = 2
    finally:
        if node is not None:
            node.finish()
            if node.failure is not None:
                print(f"recorder: error: {node.failure}", file=sys.stderr, flush=True)
                code = 2
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_from_now()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
