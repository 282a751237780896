"""PD controller node: eq. (4) through the core's ``PDController``, one command per state.

Event-driven (no timer): every ``pitch/state`` is answered on ``pitch/moment`` with
u = PDController.moment(θ, q, Δt), Δt = time since the previous state's stamp (0 for the
first state, and after a reset, seen as a stamp that goes back). Against a plant that announced
``mode: realtime``, states already waiting behind a newer one are skipped: the newest is
answered (a sampled-data controller acts on the latest measurement; after a link outage DDS
repairs the states the link held back, in order, and answering each would feed the plant
commands computed from states seconds old). Lockstep needs every state answered (the plant
counts answers), so there nothing is skipped. ``pitch/reference``
sets θ_ref live; so do ``ros2 param set`` on the gains. A ``topics.AckPacer`` keeps the
command writer from overwriting a command a subscriber (a recorder) has not acknowledged. The
controller stays up when the plant ends (a restarted plant is answered as before).
"""

import time

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from ..base.validation import ParameterError, finite
from ..core import parameters
from ..core.delayed_loop import instability
from ..core.control import PDController as Law
from . import topics
from .log_rate import RateLimited
from .ros_params import Announcement, LoopPeers, ParameterSet, params_files
from .spin import spin_node
from .wire import StateReader, float64_bytes

#: Longest time [s] the fast path keeps the executor waiting (parameter services stay responsive).
FAST_TURN = 0.02
#: States waiting at once that make a skip worth a warning (fewer: a link that delivers in bursts,
#: as the test lab's relay does; counted, and reported at exit).
BACKLOG = 10
#: Shortest interval [s] between two such warnings (the next one says how many were held back): on a
#: loaded machine a realtime controller falls behind again and again.
BACKLOG_WARNING_PERIOD = 30.0

LAW_PARAMS = tuple(p.name for p in parameters.CONTROLLER if p.name not in ("qos_depth", "allow_unstable"))


class PDController(Node):
    """Answers each pitch state with the PD(+I) moment."""

    def __init__(self, fast_wait=True, **kwargs):
        super().__init__("pd_controller", **kwargs)
        self.fast_wait = fast_wait  # False in the composed layout: the plant serves us inline
        self.law = Law()
        self.announcement = Announcement(self, params_files(kwargs))
        self.params = ParameterSet(self, parameters.CONTROLLER, self._apply, self.announcement.publish)
        qos = topics.qos(self.params["qos_depth"])
        self._previous_ns = None
        self._reader = StateReader()  # states arrive serialized (raw): read at their layout's offsets
        self._refused = RateLimited(self.get_logger(), 5.0)
        self.moment_pub = self.create_publisher(Float64, topics.MOMENT, topics.writer_qos(self.params["qos_depth"]))
        self.pacer = topics.AckPacer([self.moment_pub], self.params["qos_depth"])
        self.state_sub = self.create_subscription(JointState, topics.STATE, self._on_state, qos, raw=True)
        self.reference_sub = self.create_subscription(Float64, topics.REFERENCE, self._on_reference, qos)
        self._fast = topics.FastWait(self, [self.state_sub, self.reference_sub])
        self._answer_taken = lambda msg, info: self._answer(msg)
        self.skipped = 0  # states not answered because a newer one was waiting (realtime plant)
        self._realtime = False  # the plant announced mode: realtime (answer the newest state)
        self._skips = RateLimited(self.get_logger(), BACKLOG_WARNING_PERIOD)
        self.announcement.publish(dict(self.params.values))
        self.plant = LoopPeers(self, "plant", self._plant_announced)
        self.get_logger().info(
            f"pd_controller ready: kp={self.law.kp}, kd={self.law.kd}, θ_ref={self.law.theta_ref} rad")

    def _apply(self, values, changed):
        """Gains and limits, validated all-or-nothing by the core law; a live change that makes the
        loop with the announced plant unstable is refused unless allow_unstable."""
        plant = getattr(self, "plant", None)
        if plant is not None and plant.values is not None and changed != set(values):
            why = instability(plant.values, values, plant.values.get("control_period", 1))
            if why and not values["allow_unstable"]:
                name = sorted(changed)[0]
                raise ParameterError(name, values[name], f"{why} (set allow_unstable:=true to allow it)")
            if why:
                self.get_logger().warning(f"allow_unstable: {why}")
        self.law.configure(**{name: values[name] for name in changed if name in LAW_PARAMS})

    def _plant_announced(self, plant):
        """The plant's parameters arrived (or changed): note its mode; warn when the loop is
        unstable with them."""
        self._realtime = plant.get("mode") == "realtime"
        why = instability(plant, self.params.values, plant.get("control_period", 1))
        if why:
            self.get_logger().warning(f"with the plant's parameters {why}")

    def _on_state(self, msg):
        """Answer this state, then the ones that follow within FAST_TURN s (see topics.FastWait)."""
        self._answer_newest(msg)
        if not self.fast_wait:
            return
        deadline = time.monotonic() + FAST_TURN
        while True:
            taken = self._fast.take(deadline)
            if taken is None:
                return
            if taken[0] is self.state_sub:
                self._answer_newest(taken[1])
            else:
                self._on_reference(taken[1])

    def _answer_newest(self, data):
        """Answer ``data``, or against a realtime plant the newest state already delivered
        after it (module doc); the skipped ones are counted and reported."""
        if self._realtime:
            newest = [data]
            waiting = topics.serve(self.state_sub, lambda msg, info: newest.__setitem__(0, msg))
            data = newest[0]
            self.skipped += waiting
            if waiting >= BACKLOG:
                self._skips.warning(f"answered the newest of {waiting + 1} states waiting on "
                                    f"{self.state_sub.topic_name}: this controller fell behind the plant (its "
                                    "process was stalled or slow, e.g. on a loaded CPU, or the link held the "
                                    f"states back and delivered them at once); {self.skipped} skipped so far")
        self._answer(data)

    def serve(self):
        """Composed layout: answer the state just delivered (no executor turn; references and
        any backlog are handled by the executor between turns)."""
        topics.serve(self.state_sub, self._answer_taken, limit=1)

    def _answer(self, data):
        state = self._reader.read(data)
        if state is None:
            self._refused.warning(f"a message on {self.state_sub.topic_name} is no JointState with a position "
                                  "and a velocity; not answered")
            return
        t_ns, theta, q, _ = state
        previous = self._previous_ns
        if previous is None or t_ns < previous:
            self.law.reset()
            gap = 0.0
        else:
            gap = (t_ns - previous) / 1e9
        self._previous_ns = t_ns
        self.moment_pub.publish(float64_bytes(self.law.moment(theta, q, gap)))
        self.pacer.published()

    def _on_reference(self, msg):
        try:
            theta_ref = finite("theta_ref", msg.data)
        except ParameterError as exc:
            self.get_logger().warning(f"reference refused: {exc}")
            return
        self.law.configure(theta_ref=theta_ref)


    def close(self, interrupted=False):
        """Before the process ends: let subscribers acknowledge the last commands (briefly)."""
        if self.skipped:
            self.get_logger().info(f"skipped {self.skipped} states that waited behind a newer one (realtime plant)")
        topics.wait_acknowledged([self.moment_pub], 2.0)


def main(args=None):
    """``ros2 run pitch_sim pd_controller [--ros-args ...]``."""
    return spin_node(PDController, "pd_controller", args, parameters.CONTROLLER, __doc__.split("\n\n")[0])


if __name__ == "__main__":
    raise SystemExit(main())
