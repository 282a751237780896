"""Which topics the recorder subscribes to, when, and with which durability.

A wanted topic is subscribed once the ROS graph shows a publisher of it (its type from there,
the contract's type for the loop's topics), with the durability its publishers offer:
transient local when every publisher offers it (the loop's own writers do, ``topics.writer_qos``:
the recorder then receives every sample still in their history, from the first, whenever its
side of the match comes — so a recorder started before, with or after the loop loses nothing
the writers still hold), volatile when any offers volatile (a transient-local reader would
not match it; the recorder says what that costs). A publisher that appears later with a
durability the subscription cannot match is reported once. With ``wait_for`` topics, ``gate``
(``pitch/state``) is subscribed only once those are subscribed and matched (or after
``gate_timeout`` s): a plant that waits for its state subscribers then starts only when /clock
and the commands are recorded too. Subscriptions are ``raw=True`` (CDR bytes), reliable
keep-last ``depth``.
"""

import importlib
import time

from rclpy.qos import DurabilityPolicy

from . import topics

#: Types of the loop's topics (topic contract).
CONTRACT_TYPES = {"/pitch/state": "sensor_msgs/msg/JointState", "/pitch/moment": "std_msgs/msg/Float64",
                  "/pitch/reference": "std_msgs/msg/Float64", "/clock": "rosgraph_msgs/msg/Clock",
                  "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
                  "/pitch/parameters": "std_msgs/msg/String", "/pitch/truth": "sensor_msgs/msg/JointState"}


def message_class(type_name):
    """The Python message class of 'pkg/msg/Type'."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def contract_type(node, topic):
    """Known type of a resolved topic name: the contract's, also inside the node's namespace."""
    ns = node.get_namespace().rstrip("/")
    return CONTRACT_TYPES.get(topic) or CONTRACT_TYPES.get(topic[len(ns):] if ns and topic.startswith(ns + "/") else "")


class TopicFinder:
    """Subscribes ``node`` to the ``wanted`` topics (resolved names; module doc).

    ``callback_for(topic, type_name)`` returns the raw callback ``(data, info)`` of a topic.
    """

    def __init__(self, node, wanted, depth, callback_for, gate_topic="", wait_for=(), gate_timeout=10.0):
        self.node, self.wanted, self.depth, self.callback_for = node, wanted, depth, callback_for
        self.subs = {}
        self.callbacks = {}
        self.durability = {}  # topic -> DurabilityPolicy of its subscription
        self._unmatched = {}  # topic -> publishers the subscription cannot match (reported)
        self.wait_for = list(wait_for)
        self.gate = gate_topic if gate_topic in wanted and self.wait_for else None
        self.gate_deadline = time.monotonic() + gate_timeout
        if self.gate:
            node.get_logger().info(f"subscribing to {self.gate} once {', '.join(self.wait_for)} "
                                   f"are recorded (at most {gate_timeout:g} s)")
        self.discover()

    @property
    def complete(self):
        """True when every wanted topic is subscribed."""
        return len(self.subs) == len(self.wanted)

    def discover(self):
        """Subscribe to wanted topics that have publishers now; open the gate when its time came;
        report publishers a subscription cannot match."""
        node = self.node
        graph = dict(node.get_topic_names_and_types())
        for topic in self.wanted:
            if topic in self.subs:
                self._check_durability(topic)
                continue
            if topic == self.gate or topic not in graph:
                continue
            self._subscribe_offered(topic, graph[topic])
        if self.gate is not None:
            matched = all(t in self.subs and self.subs[t].get_publisher_count() > 0 for t in self.wait_for)
            if matched or time.monotonic() > self.gate_deadline:
                if not matched:
                    node.get_logger().warning(f"no publisher on {', '.join(self.wait_for)} yet; "
                                              f"subscribing to {self.gate} anyway")
                gate, self.gate = self.gate, None
                types = graph.get(gate) or ([contract_type(node, gate)] if contract_type(node, gate) else [])
                self._subscribe_offered(gate, types, anyway=True)

    def _offered(self, topic, type_name):
        """Durabilities the publishers of ``topic`` (of ``type_name``) offer now."""
        return {info.qos_profile.durability for info in self.node.get_publishers_info_by_topic(topic)
                if info.topic_type == type_name}

    def _subscribe_offered(self, topic, types, anyway=False):
        known = contract_type(self.node, topic)
        type_name = known if known in types else (types[0] if types else None)
        if type_name is None:
            return
        if len(types) > 1:
            self.node.get_logger().warning(f"{topic} has several types {types}; recording {type_name}")
        offered = self._offered(topic, type_name)
        if not offered and not anyway:
            return  # (a type in the graph but its publisher's details not yet: next round)
        durability = (DurabilityPolicy.TRANSIENT_LOCAL if offered == {DurabilityPolicy.TRANSIENT_LOCAL}
                      or (not offered and known) else DurabilityPolicy.VOLATILE)
        if DurabilityPolicy.VOLATILE in offered and DurabilityPolicy.TRANSIENT_LOCAL in offered:
            self.node.get_logger().warning(
                f"{topic}: its publishers offer transient local and volatile; recording it volatile, so "
                "what they sent before this recorder matched them is not received")
        self.subscribe(topic, type_name, durability)

    def _check_durability(self, topic):
        """A publisher a transient-local subscription cannot match (it offers volatile): say so once."""
        if self.durability.get(topic) != DurabilityPolicy.TRANSIENT_LOCAL:
            return
        names = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                       for i in self.node.get_publishers_info_by_topic(topic)
                       if i.qos_profile.durability == DurabilityPolicy.VOLATILE)
        if names and names != self._unmatched.get(topic):
            self.node.get_logger().error(
                f"{topic}: publisher(s) {', '.join(names)} offer volatile durability; this recording "
                "subscribed transient local and does not receive them (restart the recorder to record them)")
        self._unmatched[topic] = names

    def subscribe(self, topic, type_name, durability=DurabilityPolicy.TRANSIENT_LOCAL):
        """Raw subscription to ``topic`` with the callback ``callback_for`` gives."""
        try:
            msg_type = message_class(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self.node.get_logger().error(f"cannot record {topic} ({type_name}): {exc}")
            return
        callback = self.callbacks[topic] = self.callback_for(topic, type_name)
        self.durability[topic] = durability
        self.subs[topic] = self.node.create_subscription(msg_type, topic, callback,
                                                         topics.qos(self.depth, durability), raw=True)
        kind = "transient local" if durability == DurabilityPolicy.TRANSIENT_LOCAL else "volatile"
        self.node.get_logger().info(f"subscribed to {topic} [{type_name}] ({kind})")
