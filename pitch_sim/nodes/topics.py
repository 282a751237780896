"""The topic contract of the pitch loop: names, QoS, and JointState <-> (t, θ, q, u).

Relative names, so ``--ros-args -r __ns:=/uav1`` or remaps move the whole loop:

- ``pitch/state``     sensor_msgs/JointState, joint ``pitch``: position [θ rad], velocity [q rad/s],
  effort [u N·m applied over the step that produced the state]; header.stamp = simulation time.
- ``pitch/sample``    the same JointState at the control instants only, when the plant's
  control_period m > 1 (every m-th state); a controller then subscribes to it.
- ``pitch/moment``    std_msgs/Float64, control moment [N·m], positive increases θ.
- ``pitch/reference`` std_msgs/Float64, θ_ref [rad] for the controller.
- ``/clock``          rosgraph_msgs/Clock, the plant's simulation time.
- ``/diagnostics``    diagnostic_msgs/DiagnosticArray from the plant (about 1 Hz).
- ``pitch/parameters`` std_msgs/String, each loop node's current parameters as a params-file
  section (YAML), published at start and after every accepted change (the scenario of a log).
- services ``pitch/reset`` (std_srvs/Trigger) and ``pitch/pause`` (std_srvs/SetBool) on the plant.

QoS: reliable (a lost state or command stalls a lockstep step until the timeout), keep-last
with a configurable depth (bounded memory; the depth is the backlog a slow subscriber may fall
behind, e.g. a recorder during an open-loop run). The loop's writers are **transient local**
(``writer_qos``): two processes discover each other asymmetrically — the plant may have
matched a reader whose side has not matched the plant yet, and a volatile reader drops
what was sent before its own match, measured as 148 of 500 states lost by a recorder on a
lossy link and 3,868 of 6,001 commands by a recorder started before the controller — so an
observer (the recorder, pitch-sim run's collector, ``observer_qos``) subscribes transient
local and receives every sample still in the writer's history, from the first, whenever its
side matches. The loop's inputs (a controller's states, the plant's commands: ``qos``) stay
volatile: a lockstep controller answers every state it receives — the plant's accounting of
which state an answer belongs to relies on it (``sim.command_mux``) — and a controller joining a
running loop must answer the next state, not a history. The one state a late match can cost a
controller, the run's first, the plant publishes again (``nodes.lockstep``). A keep-last writer overwrites the oldest sample when its history is full,
acknowledged or not; ``AckPacer`` keeps a writer from doing so by waiting for its readers'
acknowledgements first (flow control by the slowest reliable subscriber).
"""

import time

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from ..logs.cdr_layouts import JOINT

STATE = "pitch/state"
#: The states of the control instants when control_period > 1 (the controller's input then).
SAMPLE = "pitch/sample"
#: The true state when the sensor model is on (pitch/state is then the measurement).
TRUTH = "pitch/truth"
MOMENT = "pitch/moment"
REFERENCE = "pitch/reference"
CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
#: Each loop node's current parameters (ros_params.Announcement).
PARAMETERS = "pitch/parameters"
RESET = "pitch/reset"
PAUSE = "pitch/pause"

DEFAULT_DEPTH = 10
#: History [messages] of the plant's /diagnostics writer: one hour at its 1 Hz (it publishes from
#: start-up, while waiting for the loop, through a run and its linger), so a recorder that comes
#: late — after the run, within the linger, or an hour into a realtime run — still receives every
#: one; beyond an hour the oldest are overwritten and a late recorder says how many it missed.
DIAGNOSTICS_HISTORY = 3600
#: History [messages] of a node's pitch/parameters writer (``ros_params.Announcement``): every
#: announcement (one at start, one per accepted parameter change), so a late recorder gets a live
#: retune as the sequence it was; beyond 1000 changes the oldest go (and a recorder says so).
PARAMETERS_HISTORY = 1000
#: Longest wait [s] for acknowledgements before a writer goes on (a reader that stopped).
ACK_TIMEOUT = 10.0


def qos(depth=DEFAULT_DEPTH, durability=DurabilityPolicy.VOLATILE):
    """QoS of the loop's inputs (a controller's states, the plant's commands): reliable,
    keep-last ``depth``, volatile unless ``durability`` says otherwise."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=int(depth), durability=durability)


def writer_qos(depth=DEFAULT_DEPTH):
    """QoS of the loop's writers: reliable, keep-last ``depth``, transient local (module doc)."""
    return qos(depth, DurabilityPolicy.TRANSIENT_LOCAL)


def observer_qos(depth=DEFAULT_DEPTH):
    """QoS of a reader that must see every sample from the first (recorder, collector):
    reliable, keep-last ``depth``, transient local."""
    return qos(depth, DurabilityPolicy.TRANSIENT_LOCAL)


#: Nodes that watch the loop without taking part: never waited for before the first step.
VIEWERS = ("live_view",)


def loop_subscribers(node, publisher):
    """Subscribers of ``publisher``'s topic that take part in the loop: reliable ones of nodes other
    than the VIEWERS (a best-effort reader is never acknowledged; a viewer only watches)."""
    count = publisher.get_subscription_count()  # (matched now: the graph's list may run ahead of it)
    if not count:
        return 0
    return min(count, sum(info.qos_profile.reliability == ReliabilityPolicy.RELIABLE and info.node_name not in VIEWERS
                          for info in node.get_subscriptions_info_by_topic(publisher.topic_name)))


def to_nanoseconds(t):
    """Simulation time t [s] as integer nanoseconds (rounded)."""
    return int(round(t * 1e9))


def stamp_nanoseconds(stamp):
    """builtin_interfaces/Time as integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def set_stamp(stamp, nanoseconds):
    """Write integer nanoseconds into a builtin_interfaces/Time in place."""
    stamp.sec, stamp.nanosec = divmod(int(nanoseconds), 1_000_000_000)


def state_message(t=0.0, theta=0.0, q=0.0, moment=0.0):
    """A new JointState for the contract (one joint ``pitch``)."""
    msg = JointState(name=[JOINT], position=[float(theta)], velocity=[float(q)], effort=[float(moment)])
    set_stamp(msg.header.stamp, to_nanoseconds(t))
    return msg


def fill_state(msg, nanoseconds, theta, q, moment):
    """Overwrite a message made by ``state_message`` in place (no reallocation)."""
    set_stamp(msg.header.stamp, nanoseconds)
    msg.position[0] = theta
    msg.velocity[0] = q
    msg.effort[0] = moment


def from_state(msg):
    """(t [s], θ [rad], q [rad/s], u [N·m]) of a contract JointState; u is NaN if absent."""
    try:
        i = list(msg.name).index(JOINT)
    except ValueError:
        raise ValueError(f"JointState has no joint named {JOINT!r}: {list(msg.name)}") from None
    effort = msg.effort[i] if len(msg.effort) > i else float("nan")
    return stamp_nanoseconds(msg.header.stamp) / 1e9, msg.position[i], msg.velocity[i], effort


def wait_acknowledged(publishers, timeout):
    """Wait until every reliable reader acknowledged what ``publishers`` sent, for at most
    ``timeout`` s in all; returns the topic names still not acknowledged (empty: all delivered)."""
    from rclpy.duration import Duration

    deadline = time.monotonic() + timeout
    pending = []
    for pub in publishers:
        remaining = max(0.0, deadline - time.monotonic())
        if not pub.wait_for_all_acked(Duration(nanoseconds=int(remaining * 1e9))):
            pending.append(pub.topic_name)
    return pending


class AckPacer:
    """Keeps reliable keep-last writers from overwriting a sample a reader has not acknowledged.

    Call ``published()`` after each publication of the pacing writer (the others publish at
    most as often). Every ``check_every`` publications it asks, without waiting, whether every
    reliable reader acknowledged everything; if so the count of possibly unacknowledged samples
    restarts at 0. When that count would exceed the history ``depth`` before the next check, it
    waits (at most ``timeout`` s) for the acknowledgements. So the writer never drops a sample
    a matched reader has not received, and the caller is paced by the slowest reader only when
    it falls ``depth`` samples behind. Fast DDS readers acknowledge when the writer's heartbeat
    asks (piggybacked or periodic), so a small depth means frequent, slow waits (see
    doc/recorder.md for the measured cost). ``waits``, ``wait_time`` [s] and ``timeouts`` count
    what it did; ``pending`` names the topics still unacknowledged after a timeout.
    """

    def __init__(self, publishers, depth, check_every=64, timeout=ACK_TIMEOUT):
        from rclpy.duration import Duration

        self.publishers = [p for p in publishers if p is not None]
        self.depth = int(depth)
        self.check_every = max(1, min(int(check_every), self.depth // 4))
        self.timeout = timeout
        self.sent = 0  # publications since every reader last acknowledged everything
        self.waits = self.timeouts = 0
        self.wait_time = 0.0
        self.pending = []
        self._now = Duration(nanoseconds=0)

    def all_acked(self):
        """True when every reliable reader acknowledged every sample (no wait)."""
        return all(p.wait_for_all_acked(self._now) for p in self.publishers)

    def published(self):
        self.sent += 1
        if self.sent % self.check_every:
            return
        if self.all_acked():
            self.sent = 0
        elif self.sent + self.check_every > self.depth:
            start = time.monotonic()
            self.pending = wait_acknowledged(self.publishers, self.timeout)
            self.wait_time += time.monotonic() - start
            self.waits += 1
            self.timeouts += bool(self.pending)
            self.sent = 0


def serve(subscription, callback, limit=None):
    """Take the messages already delivered to ``subscription`` (at most ``limit``) and hand
    each to ``callback(message, info)``; no executor turn, no wait. Returns the count taken."""
    handle, msg_type, raw = subscription.handle, subscription.msg_type, subscription.raw
    count = 0
    while limit is None or count < limit:
        taken = handle.take_message(msg_type, raw)
        if taken is None:
            break
        callback(*taken)
        count += 1
    return count


class FastWait:
    """Take the next message of a few subscriptions directly from a private wait set.

    The nodes answer a burst of lockstep messages this way, without a full executor turn
    per message (rclpy rebuilds its wait set from every entity of the node on each turn),
    and return to the executor at a deadline so services, parameters and timers still run.
    """

    def __init__(self, node, subscriptions):
        self.context = node.context
        self.subscriptions = tuple(subscriptions)
        self.wait_set = _rclpy.WaitSet(len(self.subscriptions), 0, 0, 0, 0, 0, self.context.handle)

    def take_now(self):
        """(subscription, message, info) of a message already delivered, or None (no wait)."""
        for sub in self.subscriptions:
            taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is not None:
                return sub, taken[0], taken[1]
        return None

    def wait(self, timeout):
        """Block until a message is delivered to any of the subscriptions, at most ``timeout`` s;
        True when one is (take it with ``serve``)."""
        wait_set = self.wait_set
        wait_set.clear_entities()
        for sub in self.subscriptions:
            wait_set.add_subscription(sub.handle)
        wait_set.wait(int(max(0.0, timeout) * 1e9))
        return bool(wait_set.get_ready_entities("subscription"))

    def take(self, deadline):
        """(subscription, message, info) of the next message before ``deadline`` (time.monotonic), or None."""
        wait_set = self.wait_set
        while self.context.ok():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            wait_set.clear_entities()
            for sub in self.subscriptions:
                wait_set.add_subscription(sub.handle)
            wait_set.wait(int(remaining * 1e9))
            ready = wait_set.get_ready_entities("subscription")
            for sub in self.subscriptions:
                if sub.handle.pointer in ready:
                    taken = sub.handle.take_message(sub.msg_type, sub.raw)
                    if taken is not None:
                        return sub, taken[0], taken[1]
        return None


#: An observer that is woken by a message waits this long [s] for more before it takes them all:
#: it is not in the loop, so a few milliseconds of latency cost nothing and save an executor
#: turn (≈ 0.1–0.3 ms of Python) per message.
BATCH = 0.002


class Observer:
    """How a node that only listens (recorder, collector) takes its messages: a private wait set
    over its subscriptions, then every delivered message at once (``serve``), with an executor
    turn only every ``turn`` s for its timers and services. ``subscriptions()`` gives the current
    subscriptions (a recorder adds some as topics appear); ``serve()`` takes what was delivered."""

    def __init__(self, node, subscriptions, serve, turn=0.05):
        self.node, self.subscriptions, self.serve, self.turn = node, subscriptions, serve, turn
        self._subs = None
        self._fast = None

    def spin(self, executor, timeout):
        """One round: timers and services that are due, then messages for at most ``timeout`` s."""
        executor.spin_once(timeout_sec=0.0)
        subs = tuple(self.subscriptions())
        if subs != self._subs:
            self._subs, self._fast = subs, FastWait(self.node, subs) if subs else None
        deadline = time.monotonic() + min(timeout, self.turn)
        if self._fast is None:
            executor.spin_once(timeout_sec=max(0.0, deadline - time.monotonic()))
            return
        while time.monotonic() < deadline and self.node.context.ok():
            if self._fast.wait(deadline - time.monotonic()):
                time.sleep(BATCH)
                self.serve()
