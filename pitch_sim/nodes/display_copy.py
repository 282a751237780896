"""The plant's display copy: pitch/view/state, pitch/view/truth and pitch/view/moment.

A viewer of an as-fast-as-possible lockstep loop needs tens of states a second, not tens of
thousands; but any reader of pitch/state in another process costs the loop's writers a delivery
per message (bench/results/live_view.md). So the plant offers a copy at most ``RATE`` times a
second of wall time: the newest state (same message, same stamp), the true state when the
sensor model is on, and the command it applied (std_msgs/Float64, as on pitch/moment), each
published only while that topic has a subscriber (best effort, keep-last 1). A loop nobody
watches pays one clock reading a step. live_view serves it with ``max_rate`` > 0.
"""

import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.parameters import LOCKSTEP_VIEW_RATE as RATE  # [Hz, wall clock]
VIEW = {"pitch/state": "pitch/view/state", "pitch/truth": "pitch/view/truth", "pitch/moment": "pitch/view/moment"}
QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=1,
                 durability=DurabilityPolicy.VOLATILE)


class DisplayCopy:
    """The display copy of one plant node (module doc)."""

    def __init__(self, node, state_type, truth):
        from std_msgs.msg import Float64

        self.state = node.create_publisher(state_type, VIEW["pitch/state"], QOS)
        self.truth = node.create_publisher(state_type, VIEW["pitch/truth"], QOS) if truth else None
        self.moment = node.create_publisher(Float64, VIEW["pitch/moment"], QOS)
        self._moment = Float64()
        self._due = 0.0

    def offer(self, state, truth, command):
        """Publish the newest state, true state and command when a display period has passed."""
        now = time.monotonic()
        if now < self._due:
            return
        self._due = now + 1.0 / RATE
        if self.state.get_subscription_count():
            self.state.publish(state)
        if self.truth is not None and self.truth.get_subscription_count():
            self.truth.publish(truth)
        if self.moment.get_subscription_count():
            self._moment.data = float(command)
            self.moment.publish(self._moment)
