"""The plant's command inputs wired to ROS: one reliable std_msgs/Float64 subscription per
``command_mux`` input, a private wait set over them (topics.FastWait), the graph facts the mux
needs (matched publishers, their node names against ``allowed_controllers``) and DDS
sample-lost events (counted as ``commands_lost``)."""

import functools
import time

from rclpy.event_handler import SubscriptionEventCallbacks
from std_msgs.msg import Float64

from . import topics

#: rmw's node name of an endpoint whose node is not known yet.
UNKNOWN = "_NODE_NAME_UNKNOWN_"
#: Longest time [s] an input waits for the names of its publishers before judging them.
UNKNOWN_WAIT = 5.0
from .log_rate import RateLimited


class CommandInputs:
    """Subscriptions of the mux's inputs; ``take``/``take_now`` give (input, message, info)."""

    def __init__(self, node, mux, on_command, qos, counts):
        self.node, self.mux, self.counts = node, mux, counts
        self._lost_log = RateLimited(node.get_logger(), 5.0)
        self.subscriptions = []
        self._by_handle = {}
        for source in mux:
            events = SubscriptionEventCallbacks(message_lost=functools.partial(self._lost, source))
            sub = node.create_subscription(Float64, source.topic, functools.partial(on_command, source), qos,
                                           event_callbacks=events)
            self.subscriptions.append(sub)
            self._by_handle[sub.handle.pointer] = source
        self.fast = topics.FastWait(node, self.subscriptions)
        self._several = {}
        self._unknown_since = {}

    def _lost(self, source, info):
        self.counts["commands_lost"] += info.total_count_change
        self._lost_log.warning(f"{info.total_count_change} command(s) on {source.topic} lost by DDS")

    def _tagged(self, taken):
        return None if taken is None else (self._by_handle[taken[0].handle.pointer], taken[1], taken[2])

    def take(self, deadline):
        """(input, message, info) of the next command before ``deadline`` (time.monotonic), or None."""
        return self._tagged(self.fast.take(deadline))

    def take_now(self):
        """(input, message, info) of a command already delivered, or None (no wait)."""
        return self._tagged(self.fast.take_now())

    def publisher_count(self):
        """Matched publishers over every input."""
        return sum(sub.get_publisher_count() for sub in self.subscriptions)

    def refresh(self):
        """Update each input's matched-publisher count (cheap; no graph query); True."""
        for source, sub in zip(self.mux, self.subscriptions):
            source.publishers = sub.get_publisher_count()
        return True

    def check_graph(self, allowed):
        """Publisher names per input against ``allowed`` (node names; empty = any): block or
        unblock inputs, warn about several publishers on one input. A publisher whose node the
        graph does not know by name yet (rmw's ``_NODE_NAME_UNKNOWN_``, for a moment after it
        appears) leaves that input as it was until its name is known, for at most UNKNOWN_WAIT s."""
        logger = self.node.get_logger()
        now = time.monotonic()
        for source, sub in zip(self.mux, self.subscriptions):
            count = sub.get_publisher_count()
            infos = self.node.get_publishers_info_by_topic(sub.topic_name) if count and (allowed or count > 1) else []
            names = [i.node_name for i in infos]
            if UNKNOWN in names:
                since = self._unknown_since.setdefault(sub.topic_name, now)
                if now - since < UNKNOWN_WAIT:
                    continue
                names = [n if n != UNKNOWN else "a node not known by name" for n in names]
            self._unknown_since.pop(sub.topic_name, None)
            if count > 1 and count != self._several.get(sub.topic_name):
                shown = sorted(f"{i.node_namespace.rstrip('/')}/{i.node_name}" if i.node_name != UNKNOWN
                               else "a node not known by name" for i in infos)
                logger.warning(f"{count} publishers on {sub.topic_name}: {', '.join(shown)}")
            self._several[sub.topic_name] = count
            changed = self.mux.set_graph(source, count, names, allowed)
            if changed:
                logger.error(f"publisher(s) not in allowed_controllers on {sub.topic_name}: {changed}; "
                             f"refusing its commands while they are present")
            elif changed == "":
                logger.info(f"only allowed controllers publish on {sub.topic_name} again")

    def several(self):
        """[(topic, publishers)] of the inputs with more than one publisher."""
        return [(topic, n) for topic, n in self._several.items() if n > 1]
