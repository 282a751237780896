"""recorder node: writes the loop's topics to an MCAP file that rosbag2 (Jazzy) plays.

The loop's contract topics are subscribed at start (their types are known); any other topic
is subscribed as soon as it appears in the ROS graph (its type taken from the graph, so late
topics are recorded too). Subscriptions are ``raw=True``; a topic's channel is registered at
its first message, with the publishers' QoS and type hash, and its CDR bytes are written
unchanged: log_time = receive time [ns], publish_time = source timestamp [ns]. The file has
profile ``ros2``, one ``ros2msg`` schema per type (full definition, rosbag2 layout, see
``pitch_sim.rosbag_schema``), ``cdr`` channels with ``offered_qos_profiles`` and
``topic_type_hash`` metadata, chunks, message indexes, a summary and statistics, and a
``pitch_sim`` metadata record right after the header, written and fsync'ed before any
message: the scenario parameters file (when given), the start time, the topics and a
``crc32`` of the record's other entries (``mcap_records.metadata_crc``), so a file cut short
still says what was run and a damaged record is recognised.

Durability: the open chunk is written and the file flushed every ``flush_interval`` s, so a
SIGKILL loses at most that much; SIGINT/SIGTERM first drain the subscription queues (until
no message sent before the signal came for ``drain_idle`` s, at most 8 s), then write the
summary and footer. Stop the recorder before the publishers: what they still hold is
delivered during the drain. An existing output path is never overwritten.
"""

import importlib
import os
import signal
import time
from datetime import datetime, timezone
from pathlib import Path

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .. import rosbag_schema
from ..mcap_records import MAX_CHUNK_BYTES, metadata_crc
from . import topics
from ..validation import ParameterError

DEFAULT_TOPICS = ["pitch/state", "pitch/moment", "pitch/reference", "/clock", "/diagnostics"]
#: Types of the loop's topics (topic contract): subscribed at start, before they appear.
CONTRACT_TYPES = {"/pitch/state": "sensor_msgs/msg/JointState", "/pitch/moment": "std_msgs/msg/Float64",
                  "/pitch/reference": "std_msgs/msg/Float64", "/clock": "rosgraph_msgs/msg/Clock",
                  "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}
COMPRESSIONS = ("zstd", "lz4", "none")
IF_EXISTS = ("error", "suffix")
LIBRARY = "pitch_sim recorder (mcap python)"


class RecorderError(RuntimeError):
    """The recorder cannot (or can no longer) write its file."""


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


def message_class(type_name):
    """The Python message class of 'pkg/msg/Type'."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


class TopicStats:
    """Per-topic counts: received callbacks, written messages, publication sequence gaps."""

    def __init__(self, topic, type_name):
        self.topic, self.type_name = topic, type_name
        self.received = self.written = self.gaps = 0
        self.last_sequence = None
        self.channel_id = None


class Recorder(Node):
    """Record topics (raw CDR) to one MCAP file; see the module doc."""

    def __init__(self, **kwargs):
        super().__init__("recorder", **kwargs)
        d = ParameterDescriptor
        self.declare_parameter("topics", DEFAULT_TOPICS, d(
            description="Topics to record (relative names resolve in the node's namespace)",
            type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True))
        self.declare_parameter("output", "", d(
            description="Output .mcap path; '' = pitch_sim_<UTC time>.mcap in the working folder",
            read_only=True))
        self.declare_parameter("if_exists", "error", d(
            description="When the output exists: error, or suffix (write name_1.mcap, ...)", read_only=True))
        self.declare_parameter("flush_interval", 1.0, d(
            description="Write the open chunk and flush the file every this many wall seconds [s] "
                        "(a SIGKILL loses at most this)",
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=3600.0)], read_only=True))
        self.declare_parameter("compression", "zstd", d(
            description="Chunk compression: zstd, lz4 or none", read_only=True))
        self.declare_parameter("chunk_size", 1 << 20, d(
            description="Uncompressed chunk size that closes a chunk [bytes]",
            integer_range=[IntegerRange(from_value=1024, to_value=MAX_CHUNK_BYTES // 4)], read_only=True))
        self.declare_parameter("qos_depth", 100000, d(
            description="Keep-last depth of the reliable subscriptions: the backlog the recorder may "
                        "fall behind a fast (lockstep) loop without losing messages",
            integer_range=[IntegerRange(from_value=1, to_value=100000)], read_only=True))
        self.declare_parameter("discovery_period", 0.2, d(
            description="How often to look for the topics in the ROS graph [s]",
            floating_point_range=[FloatingPointRange(from_value=0.01, to_value=60.0)], read_only=True))
        self.declare_parameter("scenario", "", d(
            description="Scenario parameters file stored in the log's 'pitch_sim' metadata record "
                        "(used by pitch-sim analyze); '' = none", read_only=True))
        self.declare_parameter("wait_for_publishers", [""], d(
            description="Topics that must have a publisher before gate_topic is subscribed (a plant "
                        "that waits for its state subscribers then starts only when these are recorded)",
            type=ParameterType.PARAMETER_STRING_ARRAY, read_only=True))
        self.declare_parameter("gate_topic", "pitch/state", d(
            description="Topic subscribed last, after wait_for_publishers", read_only=True))
        self.declare_parameter("gate_timeout", 10.0, d(
            description="Subscribe to gate_topic after this long anyway [s]",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=3600.0)], read_only=True))
        self.declare_parameter("drain_idle", 3.5, d(
            description="On SIGINT/SIGTERM keep recording until no message sent before the signal "
                        "came for this long [s]; more than one Fast DDS heartbeat period (3 s), so "
                        "samples the transport dropped under load are repaired before the file closes",
            floating_point_range=[FloatingPointRange(from_value=0.0, to_value=600.0)], read_only=True))
        p = {name: self.get_parameter(name).value for name in (
            "topics", "output", "if_exists", "flush_interval", "compression", "chunk_size",
            "qos_depth", "discovery_period", "scenario", "wait_for_publishers", "gate_topic", "gate_timeout")}
        self.drain_idle = self.get_parameter("drain_idle").value
        self.stop_ns = None
        self.sent_before_stop = 0
        if p["compression"] not in COMPRESSIONS:
            raise ParameterError("compression", p["compression"], f"must be one of {', '.join(COMPRESSIONS)}")
        if p["if_exists"] not in IF_EXISTS:
            raise ParameterError("if_exists", p["if_exists"], f"must be one of {', '.join(IF_EXISTS)}")
        names = [t for t in p["topics"] if t]
        if not names:
            raise ParameterError("topics", p["topics"], "must name at least one topic")
        self.wanted = {self.resolve_topic_name(t): t for t in names}
        self.qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=p["qos_depth"],
                              reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        scenario_text = ""
        if p["scenario"]:
            try:
                scenario_text = Path(p["scenario"]).read_text()
            except OSError as exc:
                raise ParameterError("scenario", p["scenario"], f"cannot be read ({exc.strerror})") from None
        output = p["output"] or datetime.now(timezone.utc).strftime("pitch_sim_%Y%m%d_%H%M%S.mcap")
        self.stats = {}
        self.subs = {}
        self.callbacks = {}
        self.schema_ids = {}
        self.finished = False
        self.file, self.path = open_output(output, p["if_exists"])
        self._start_writer(p, scenario_text)
        try:
            self._start(p)
        except BaseException:  # e.g. SIGINT while starting: still leave a complete file
            self.finish()
            raise

    def _start(self, p):
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.flush_timer = self.create_timer(p["flush_interval"], self.flush, clock=steady)
        self.discovery_timer = self.create_timer(p["discovery_period"], self.discover, clock=steady)
        self.get_logger().info(
            f"recording {', '.join(self.wanted)} to {self.path.resolve()} "
            f"(compression {p['compression']}, flush every {p['flush_interval']:g} s)")
        self.gate = self.resolve_topic_name(p["gate_topic"]) if p["gate_topic"] else None
        self.wait_for = [self.resolve_topic_name(t) for t in p["wait_for_publishers"] if t]
        self.gate_deadline = time.monotonic() + p["gate_timeout"]
        if self.gate not in self.wanted or not self.wait_for:
            self.gate = None
        else:
            self.get_logger().info(f"subscribing to {self.gate} once {', '.join(self.wait_for)} "
                                   f"have a publisher (at most {p['gate_timeout']:g} s)")
        for topic in self.wanted:
            if topic in CONTRACT_TYPES and topic != self.gate:
                self.subscribe(topic, CONTRACT_TYPES[topic])
        self.discover()

    def _start_writer(self, p, scenario_text):
        from mcap.writer import CompressionType, Writer
        compression = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                       "none": CompressionType.NONE}[p["compression"]]
        try:
            # Data-section CRC on (mcap's default is off): readers then also see damage to the
            # bytes no chunk CRC covers (record headers, indexes, metadata).
            self.writer = Writer(self.file, chunk_size=p["chunk_size"], compression=compression,
                                 enable_data_crcs=True)
            self.writer.start(profile="ros2", library=LIBRARY)
            meta = {"recorder": LIBRARY, "started_utc": datetime.now(timezone.utc).isoformat(),
                    "topics": ",".join(self.wanted)}
            if scenario_text:
                meta["scenario_file"] = str(p["scenario"])
                meta["scenario_yaml"] = scenario_text
            meta["crc32"] = metadata_crc(meta)
            self.writer.add_metadata("pitch_sim", meta)
            self.file.flush()
            os.fsync(self.file.fileno())
        except OSError as exc:
            self.file.close()
            raise RecorderError(f"cannot write {self.path}: {exc.strerror}") from None

    def discover(self):
        """Subscribe to each wanted topic that has appeared in the graph (its type from there)."""
        if self.gate is not None:
            matched = all(t in self.subs and self.subs[t].get_publisher_count() > 0 for t in self.wait_for)
            if matched or time.monotonic() > self.gate_deadline:
                if not matched:
                    self.get_logger().warning(f"no publisher on {', '.join(self.wait_for)} yet; "
                                              f"subscribing to {self.gate} anyway")
                gate, self.gate = self.gate, None
                self.subscribe(gate, CONTRACT_TYPES.get(gate) or self._graph_type(gate))
        if len(self.stats) == len(self.wanted):
            self.destroy_timer(self.discovery_timer)
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self.wanted and topic not in self.stats and topic != self.gate and types:
                if len(types) > 1:
                    self.get_logger().warning(f"{topic} has several types {types}; recording {types[0]}")
                self.subscribe(topic, types[0])

    def _graph_type(self, topic):
        types = dict(self.get_topic_names_and_types()).get(topic)
        return types[0] if types else None

    def subscribe(self, topic, type_name):
        """Raw subscription to ``topic``; its channel is registered at the first message."""
        if type_name is None:
            return
        try:
            msg_type = message_class(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self.get_logger().error(f"cannot record {topic} ({type_name}): {exc}")
            return
        stats = self.stats[topic] = TopicStats(topic, type_name)
        callback = self.callbacks[topic] = self._callback(stats)
        self.subs[topic] = self.create_subscription(msg_type, topic, callback, self.qos, raw=True)
        self.get_logger().info(f"subscribed to {topic} [{type_name}]")

    def _register(self, stats):
        """Schema (once per type) and channel of a topic, with its publishers' QoS and type hash."""
        topic, type_name = stats.topic, stats.type_name
        infos = [i for i in self.get_publishers_info_by_topic(topic) if i.topic_type == type_name]
        qos = [rosbag_schema.qos_from_rclpy(i.qos_profile) for i in infos]
        type_hash = rosbag_schema.type_hash_text(infos[0].topic_type_hash) if infos else ""
        schema_id = self.schema_ids.get(type_name)
        if schema_id is None:
            try:
                definition = rosbag_schema.full_definition(type_name)
            except LookupError as exc:
                self.get_logger().error(f"{type_name}: {exc}; its schema is left empty")
                definition = ""
            schema_id = self.writer.register_schema(type_name, "ros2msg", definition.encode())
            self.schema_ids[type_name] = schema_id
        channel_id = self.writer.register_channel(topic, "cdr", schema_id,
                                                  rosbag_schema.channel_metadata(qos, type_hash))
        self.get_logger().info(f"recording {topic} [{type_name}] offered by {len(infos)} publisher(s)")
        return channel_id

    def _callback(self, stats):
        add = self.writer.add_message

        def on_message(data, info):
            stats.received += 1
            sequence = info.get("publication_sequence_number") or 0
            if stats.last_sequence is not None and sequence > stats.last_sequence + 1:
                stats.gaps += sequence - stats.last_sequence - 1
            stats.last_sequence = sequence
            if self.stop_ns is not None and info["source_timestamp"] < self.stop_ns:
                self.sent_before_stop += 1
            try:
                if stats.channel_id is None:
                    stats.channel_id = self._register(stats)
                add(stats.channel_id, info["received_timestamp"], data, info["source_timestamp"],
                    sequence & 0xFFFFFFFF)
            except OSError as exc:
                raise RecorderError(f"writing {self.path} failed: {exc.strerror}") from None
            stats.written += 1
        return on_message

    def serve(self):
        """Composed layout: write the messages already delivered (no executor turn); their count."""
        return sum(topics.serve(sub, self.callbacks[topic]) for topic, sub in list(self.subs.items()))

    def received(self):
        """Messages received so far (all topics)."""
        return sum(st.received for st in self.stats.values())

    def flush(self):
        """Write the open chunk and flush the file to the OS."""
        try:
            self.writer.flush()
        except OSError as exc:
            raise RecorderError(f"flushing {self.path} failed: {exc.strerror}") from None

    def finish(self):
        """Write summary and footer, close the file, log the counts."""
        if self.finished:
            return
        self.finished = True
        try:
            self.writer.finish()
            self.file.close()
        except OSError as exc:
            self.get_logger().error(f"finishing {self.path} failed: {exc.strerror}")
        # The context may already be shut down (signal): report on stdout, not rosout.
        for s in self.stats.values():
            print(
                f"[recorder] {s.topic}: received {s.received}, written {s.written}, "
                f"dropped {s.received - s.written}, publisher sequence gaps {s.gaps}", flush=True)
        total_r = sum(s.received for s in self.stats.values())
        total_w = sum(s.written for s in self.stats.values())
        print(f"[recorder] closed {self.path.resolve()}: received {total_r}, written {total_w}, "
              f"{self.path.stat().st_size} bytes", flush=True)


class StopRequest:
    """SIGINT/SIGTERM handler: ask the spin loop to drain the queues and stop."""

    def __init__(self):
        self.requested = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self)

    def __call__(self, signum, frame):
        self.requested = True


def spin_until_stopped(node, stop, drain_timeout=8.0):
    """Spin until a stop request; then keep taking messages until none that was sent before
    the request came for ``node.drain_idle`` s (or ``drain_timeout`` s passed), so everything
    sent before the signal, including samples the transport repairs late, is written."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while not stop.requested and rclpy.ok():
        executor.spin_once(timeout_sec=0.1)
    node.stop_ns = time.time_ns()
    deadline = time.monotonic() + drain_timeout
    idle_since, seen = time.monotonic(), node.sent_before_stop
    while rclpy.ok() and time.monotonic() < deadline and time.monotonic() - idle_since < node.drain_idle:
        executor.spin_once(timeout_sec=0.02)
        if node.sent_before_stop != seen:
            idle_since, seen = time.monotonic(), node.sent_before_stop
    executor.remove_node(node)


def main(args=None):
    # The recorder handles SIGINT/SIGTERM itself: it drains its queues before closing the file.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    node = None
    code = 0
    try:
        node = Recorder()
        spin_until_stopped(node, stop)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, RecorderError) as exc:
        print(f"recorder: error: {exc}", flush=True)
        code = 1
    finally:
        if node is not None:
            node.finish()
            node.destroy_node()
        rclpy.try_shutdown()
    if code:
        raise SystemExit(code)


if __name__ == "__main__":
    main()
