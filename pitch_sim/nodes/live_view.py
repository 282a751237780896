"""live_view node: the loop's topics, live, over the Foxglove WebSocket protocol (foxglove-sdk).

    ros2 run pitch_sim live_view [--ros-args -r __ns:=/uav1 -p port:=8765 -p decimation:=10]
    # then in Foxglove: Open connection → Foxglove WebSocket → ws://localhost:8765

Each topic of ``topics`` is subscribed raw (serialized CDR) and forwarded unchanged on a channel
of encoding ``cdr`` whose schema is the ROS 2 message definition (``ros2msg``, the text the
recorder stores), so nothing is decoded or re-encoded per message; with no client subscribed to
a channel nothing is sent.

Cost: a topic is subscribed only while a client watches its channel, so a viewer nobody looks at
costs the loop nothing. Pacing: the plant never counts ``live_view`` among the subscribers it
waits for before its first step. The subscriptions are, by default, reliable, as foxglove_bridge
subscribes to reliable publishers, and transient local where the publishers offer it (the loop's
writers do; pitch/reference and any volatile publisher: volatile), so a viewer whose side of a
match comes late, or a client that connects mid-run, still gets the writers' history from the
first message: the DDS layer acknowledges a sample when it arrives in the reader's
keep-last history, not when this node takes it, so a busy viewer does not slow a lockstep loop
(only a viewer *process* that stops answering, e.g. SIGSTOP, would, once ``qos_depth`` of the
plant's samples are unacknowledged, for the plant's acknowledgement timeout). ``reliability:
best_effort`` is never acknowledged at all, so not even that: the price, measured here with six
processes on two cores, is lost samples when the viewer is starved. Either way nothing is lost
silently: the publishers' sequence numbers show every message missing before the first one taken
and every gap (the recorder's accounting, ``logs.completeness``), per topic in the summary on
exit (``decimation`` leaves out messages on purpose and says so).

Watching an as-fast-as-possible lockstep loop: any reader of the loop's topics in another
process costs its writers a delivery per message, and on a small machine its CPU (a plain rclpy
subscriber halves a composed loop's rate here). So by default (``max_rate`` −1, auto), while the
plant announces lockstep, the viewer serves the plant's display copy instead (``display_copy``:
pitch/view/state, pitch/view/truth and pitch/view/moment, at most 60 Hz of wall time, published
only while subscribed) on the pitch/state, pitch/truth and pitch/moment channels, and nothing on
/clock; in realtime every message. ``max_rate`` 0 always serves every message, > 0 always the
copy at most that often. The summary says how many samples of the copy it showed.

The server also offers the live parameters of ``nodes`` and the services ``pitch/reset`` and
``pitch/pause``, through the nodes' own validation (``viewer_controls``).
"""

import threading
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..base.validation import ParameterError
from ..core import parameters
from ..logs.completeness import Completeness, state_stamp
from . import display_copy
from .ros_params import ParameterSet
from .spin import spin_node
from .topic_finder import contract_type, message_class
from .viewer_controls import ViewerControls

#: Topics served decimated.
FAST = ("pitch/state", "pitch/truth", "pitch/moment", "/clock")
#: Messages the server queues per client before it drops (a viewer that stalls for a few seconds
#: of a 1 kHz loop catches up).
BACKLOG = 20000


def viewer_qos(reliability, depth, transient_local=False):
    """Keep-last ``depth``, reliable or best effort, volatile or transient local (module doc)."""
    policy = ReliabilityPolicy.RELIABLE if reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT
    durability = DurabilityPolicy.TRANSIENT_LOCAL if transient_local else DurabilityPolicy.VOLATILE
    return QoSProfile(reliability=policy, history=HistoryPolicy.KEEP_LAST, depth=int(depth), durability=durability)


class Served:
    """Messages of one topic taken (``received``) and sent on (``served``), every ``every``-th."""

    def __init__(self, every):
        self.every, self.received, self.served = every, 0, 0

    def take(self):
        """Count one message; True when it is to be served."""
        self.received += 1
        return (self.received - 1) % self.every == 0


class Sampled:
    """A fast topic's display copy: samples shown, at most one every ``period`` s (wall);
    ``callback`` is its subscription's."""

    def __init__(self):
        self.shown, self._due, self.callback = 0, 0.0, None

    def take(self, period):
        """True when this sample is to be shown."""
        now = time.monotonic()
        if now < self._due:
            return False
        self._due, self.shown = now + period, self.shown + 1
        return True


class LiveView(Node):
    """Raw subscriber of the loop's topics and Foxglove WebSocket server (module doc)."""

    def __init__(self, **kwargs):
        super().__init__("live_view", **kwargs)
        from . import topics

        self.params = ParameterSet(self, parameters.LIVE_VIEW, lambda values, changed: None)
        self.channels, self.counts, self.subs, self.callbacks, self.types = {}, {}, {}, {}, {}
        self.samplers, self.following = {}, {}  # fast topic -> Sampled; watched topic -> ("all" or "copy", callback)
        self._watchers, self._watch_lock = {}, threading.Lock()
        self.completeness = Completeness(self.resolve_topic_name(topics.STATE))
        ns = self.get_namespace().rstrip("/")
        self.controls = ViewerControls(self, [n if n.startswith("/") else f"{ns}/{n}" for n in self.params["nodes"]])
        try:
            self.server = self._start_server()
        except RuntimeError as exc:  # (the SDK's FoxgloveError: the port is taken, the address not ours)
            raise ParameterError("port", self.params["port"], f"cannot serve on {self.params['host']}: "
                                 f"{str(exc).replace('FoxgloveError: ', '')}") from None
        self.controls.server = self.server
        self.port = self.server.port
        for topic in self.params["topics"]:
            self._subscribe(self.resolve_topic_name(topic))
        every, max_rate = self.params["decimation"], self.params["max_rate"]
        rate = "every message" if every == 1 else f"every {every}th message of {', '.join(FAST)} (1 kHz -> {1000 / every:g} Hz)"
        copy = "pitch/state, pitch/truth, pitch/moment from the plant's display copy at most"
        if max_rate > 0:
            rate = f"{copy} {min(max_rate, display_copy.RATE):g} Hz, /clock not, the others every message"
        elif max_rate < 0:
            rate += f"; {copy} {display_copy.RATE:g} Hz while the plant runs lockstep (max_rate -1, auto)"
        self.get_logger().info(f"serving {', '.join(self.channels)} on ws://{self.params['host']}:{self.port} "
                               f"(Foxglove WebSocket; {rate})")

    def _start_server(self):
        import foxglove
        from foxglove.websocket import Capability

        return foxglove.start_server(
            name="pitch_sim", host=self.params["host"], port=self.params["port"],
            capabilities=[Capability.Parameters, Capability.Services], server_listener=Listener(self),
            supported_encodings=["json"], services=self.controls.services(), message_backlog_size=BACKLOG)

    # topics ----------------------------------------------------------------------------------
    def _subscribe(self, topic):
        import foxglove

        from ..logs.rosbag_schema import full_definition

        type_name = contract_type(self, topic)
        if type_name is None:
            self.get_logger().warning(f"{topic}: not a topic of the loop's contract; not served")
            return
        schema = foxglove.Schema(name=type_name, encoding="ros2msg", data=full_definition(type_name).encode())
        channel = self.channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="cdr")
        fast = any(topic == self.resolve_topic_name(t) for t in FAST)
        counts = self.counts[topic] = Served(self.params["decimation"] if fast else 1)
        log, take, account, source_of = channel.log, counts.take, self.completeness.add, self.completeness.source_of
        state = topic == self.completeness.state_topic

        def on_message(data, info):
            account(topic, info.get("publication_sequence_number") or 0, state_stamp(data) if state else None,
                    source=source_of(topic, data))
            if take():
                counts.served += 1
                log(data, log_time=info.get("received_timestamp") or time.time_ns())
        self.callbacks[topic] = on_message
        self.types[topic] = type_name
        if fast:
            shown = self.samplers[topic] = Sampled()

            def on_sample(data, info):
                if shown.take(1.0 / max(self.copy_rate(), 1e-9)):
                    log(data, log_time=info.get("received_timestamp") or time.time_ns())
            shown.callback = on_sample

    def copy_rate(self):
        """Rate [Hz] at which the fast topics come from the plant's display copy; 0: every message
        from the topics themselves (``max_rate``; −1 follows the plant's announced mode)."""
        rate = self.params["max_rate"]
        if rate >= 0:
            return min(rate, display_copy.RATE)
        return display_copy.RATE if self.controls.plant_mode == "lockstep" else 0.0

    def _kind(self, topic):
        return "copy" if topic in self.samplers and self.copy_rate() > 0 else "all"

    def _follow(self, topic, kind):
        """Subscribe to ``topic`` (``kind`` "all") or to its display copy ("copy"; /clock has none)
        while a client watches its channel, and only then: a loop nobody watches pays nothing for
        the viewer (its writers have no reader to deliver to)."""
        from . import topics
        callback = self.samplers[topic].callback if kind == "copy" else self.callbacks[topic]
        self.following[topic] = (kind, callback)
        if kind == "copy":
            view = self.display_topic(topic)
            if view is not None:
                self.subs[topic] = self.create_subscription(message_class(self.types[topic]), view, callback,
                                                            display_copy.QOS, raw=True)
        else:
            offered = {i.qos_profile.durability for i in self.get_publishers_info_by_topic(topic)}
            history = (self.params["reliability"] == "reliable" and topic != self.resolve_topic_name(topics.REFERENCE)
                       and DurabilityPolicy.VOLATILE not in offered)
            qos = (topics.observer_qos(10) if topic == self.resolve_topic_name(topics.PARAMETERS)  # (announced once)
                   else viewer_qos(self.params["reliability"], self.params["qos_depth"], history))
            self.subs[topic] = self.create_subscription(message_class(self.types[topic]), topic, callback, qos,
                                                        raw=True)

    def _unfollow(self, topic):
        from . import topics
        _, callback = self.following.pop(topic, (None, None))
        sub = self.subs.pop(topic, None)
        if sub is not None:
            topics.serve(sub, callback)  # (what was delivered still goes out)
            self.destroy_subscription(sub)

    def display_topic(self, topic):
        """The plant's display copy of the resolved ``topic`` (``display_copy.VIEW``), or None."""
        for name, view in display_copy.VIEW.items():
            if topic == self.resolve_topic_name(name):
                return self.resolve_topic_name(view)
        return None

    def watch(self, topic, change):
        """A client subscribed (+1) to or left (−1) the channel of ``topic`` (a server thread)."""
        with self._watch_lock:
            self._watchers[topic] = self._watchers.get(topic, 0) + change

    def follow_clients(self):
        """Subscribe to the topics clients now watch, unsubscribe from the others (between two
        rounds of the observer, never while its wait set holds the subscriptions)."""
        with self._watch_lock:
            watched = {topic: n > 0 for topic, n in self._watchers.items()}
        for topic, on in watched.items():
            kind = self._kind(topic) if on else None
            if kind != self.following.get(topic, (None,))[0]:  # (watched or left, or the plant's mode changed)
                self._unfollow(topic)
                if kind is not None:
                    self._follow(topic, kind)

    def serve(self):
        """Take every message already delivered, per topic, without an executor turn (``topics.Observer``)."""
        from . import topics
        for topic, sub in self.subs.items():
            topics.serve(sub, self.following[topic][1])

    def summary(self):
        """One line per topic: received, served, left out by decimation, lost on the way (the
        recorder's accounting, ``logs.completeness``: before the first message taken, and gaps)."""
        lines = []
        for topic, c in self.counts.items():
            shown = self.samplers[topic].shown if topic in self.samplers else 0
            if shown and not c.received:
                lines.append(f"{topic}: shown {shown} samples of the plant's display copy (at most "
                             f"{display_copy.RATE:g} Hz; max_rate 0 serves every message)")
                continue
            account = self.completeness.topics.get(topic)
            decimated = c.received - c.served if c.every > 1 else 0
            lines.append(f"{topic}: received {c.received}, served {c.served}"
                         + (f", {decimated} left out (decimation {c.every})" if decimated else "")
                         + (f", missing {account.missing} (before the first {account.before_first}, gaps "
                            f"{account.gaps})" if account is not None else ", missing 0")
                         + (f"; and {shown} samples of the plant's display copy" if shown else ""))
        return lines

    def close(self, interrupted=False):
        for line in self.summary():
            self.get_logger().info(line)
        self.server.stop()

def Listener(view):
    """The Foxglove server's callbacks (its threads), handed to the node."""
    from foxglove.websocket import ServerListener

    class _Listener(ServerListener):
        def on_subscribe(self, client, channel):
            view.watch(channel.topic, +1)

        def on_unsubscribe(self, client, channel):
            view.watch(channel.topic, -1)

        def on_get_parameters(self, client, param_names, request_id=None):
            return view.controls.get(param_names)

        def on_set_parameters(self, client, parameters, request_id=None):
            return view.controls.set(parameters)
    return _Listener()


def observe(node, executor, stop):
    """Take messages as the recorder takes them (``topics.Observer``: every delivered message at
    once, an executor turn every 50 ms for the announcements and the parameter and service
    answers) until a stop request."""
    import rclpy

    from . import topics

    observer = topics.Observer(node, lambda: node.subs.values(), node.serve)
    while not stop.requested and rclpy.ok():
        observer.spin(executor, 0.1)
        node.follow_clients()


def main(args=None):
    """``ros2 run pitch_sim live_view [--ros-args ...]``; returns the exit code."""
    return spin_node(LiveView, "live_view", args, parameters.LIVE_VIEW, __doc__.split("\n\n")[0], spin=observe)


if __name__ == "__main__":
    raise SystemExit(main())
