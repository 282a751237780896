"""Which topics the recorder subscribes to, and when: contract topics at once, others when they
appear in the ROS graph, the gate topic last.

The loop's contract topics have known types and are subscribed at start, before any publisher
exists; any other wanted topic is subscribed as soon as the graph shows it (its type from
there), so late topics are recorded. With ``wait_for`` topics, ``gate`` (``pitch/state``) is
subscribed only once those have a matched publisher (or after ``gate_timeout`` s): a plant that
waits for its state subscribers then starts only when /clock and the commands are recorded
too. Subscriptions are ``raw=True`` (CDR bytes), reliable keep-last with the given QoS.
"""

import importlib
import time

#: Types of the loop's topics (topic contract): subscribed at start, before they appear.
CONTRACT_TYPES = {"/pitch/state": "sensor_msgs/msg/JointState", "/pitch/moment": "std_msgs/msg/Float64",
                  "/pitch/reference": "std_msgs/msg/Float64", "/clock": "rosgraph_msgs/msg/Clock",
                  "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}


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

    def __init__(self, node, wanted, qos, callback_for, gate_topic="", wait_for=(), gate_timeout=10.0):
        self.node, self.wanted, self.qos, self.callback_for = node, wanted, qos, callback_for
        self.subs = {}
        self.callbacks = {}
        self.wait_for = list(wait_for)
        self.gate = gate_topic if gate_topic in wanted and self.wait_for else None
        self.gate_deadline = time.monotonic() + gate_timeout
        if self.gate:
            node.get_logger().info(f"subscribing to {self.gate} once {', '.join(self.wait_for)} "
                                   f"have a publisher (at most {gate_timeout:g} s)")
        for topic in wanted:
            known = contract_type(node, topic)
            if known and topic != self.gate:
                self.subscribe(topic, known)
        self.discover()

    @property
    def complete(self):
        """True when every wanted topic is subscribed."""
        return len(self.subs) == len(self.wanted)

    def discover(self):
        """Open the gate when its time came; subscribe to wanted topics that appeared in the graph."""
        node = self.node
        if self.gate is not None:
            matched = all(t in self.subs and self.subs[t].get_publisher_count() > 0 for t in self.wait_for)
            if matched or time.monotonic() > self.gate_deadline:
                if not matched:
                    node.get_logger().warning(f"no publisher on {', '.join(self.wait_for)} yet; "
                                              f"subscribing to {self.gate} anyway")
                gate, self.gate = self.gate, None
                self.subscribe(gate, contract_type(node, gate) or self._graph_type(gate))
        if self.complete:
            return
        for topic, types in node.get_topic_names_and_types():
            if topic in self.wanted and topic not in self.subs and topic != self.gate and types:
                if len(types) > 1:
                    node.get_logger().warning(f"{topic} has several types {types}; recording {types[0]}")
                self.subscribe(topic, types[0])

    def _graph_type(self, topic):
        types = dict(self.node.get_topic_names_and_types()).get(topic)
        return types[0] if types else None

    def subscribe(self, topic, type_name):
        """Raw subscription to ``topic`` with the callback ``callback_for`` gives."""
        if type_name is None:
            return
        try:
            msg_type = message_class(type_name)
        except (ImportError, AttributeError, ValueError) as exc:
            self.node.get_logger().error(f"cannot record {topic} ({type_name}): {exc}")
            return
        callback = self.callbacks[topic] = self.callback_for(topic, type_name)
        self.subs[topic] = self.node.create_subscription(msg_type, topic, callback, self.qos, raw=True)
        self.node.get_logger().info(f"subscribed to {topic} [{type_name}]")
