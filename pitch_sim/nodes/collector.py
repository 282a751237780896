"""collector: the node ``pitch-sim run`` uses to receive every ``pitch/state`` (``pitch/truth``
with the sensor model on: the true state), for ``pitch-sim run --out``'s command column every
``pitch/moment`` (the commands as sent, only then: one more reader of the loop), and the plant's
/diagnostics, in its own process context (cross-process layout) or as a peer of the composed
layout (``serve`` takes what was delivered without an executor turn).

States are taken as serialized CDR (no per-message conversion) and decoded at the end:
by the fixed one-joint layout (``cdr_layouts.joint_state_layout``) with numpy when every
message has it, else one by one with rclpy.serialization. ``trajectory()`` gives the run in
the engine's convention: t from header.stamp [s], θ [rad], q [rad/s], moment[n] = effort of
state n+1 [N·m] (the moment applied from t_n; NaN for the last).
"""

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from ..logs.cdr_layouts import joint_state_layout
from ..logs.completeness import state_stamp
from ..sim.trajectory import Trajectory, command_per_state
from . import topics
from .plant_diagnostics import plant_values


class Collector(Node):
    """Subscriber of pitch/state (depth ``depth``) and /diagnostics that keeps everything; with
    ``commands`` also of pitch/moment."""

    def __init__(self, depth, topic=topics.STATE, commands=False, **kwargs):
        super().__init__("pitch_sim_collector", start_parameter_services=False, **kwargs)
        self.states = []  # CDR bytes of every pitch/state received (a re-sent state once: the
        # plant counts its re-sends as states_resent)
        self.diagnostics = {}
        self.state_sub = self.create_subscription(JointState, topic, self._on_state,
                                                  topics.observer_qos(depth), raw=True)
        # Collecting the truth, it also subscribes pitch/state, the measurement, which counts it
        # among the subscribers the plant waits for and gives the run's measured columns.
        self.measured = []
        self._take_measured = lambda data, info: self.measured.append(data)
        self.counted_sub = (self.create_subscription(JointState, topics.STATE, self.measured.append,
                                                     topics.observer_qos(depth), raw=True)
                            if topic != topics.STATE else None)
        self.commands = []  # CDR bytes of every pitch/moment received (with ``commands``)
        self._take_command = lambda data, info: self.commands.append(data)
        self.command_sub = (self.create_subscription(Float64, topics.MOMENT, self.commands.append,
                                                     topics.observer_qos(depth), raw=True) if commands else None)
        self.diagnostics_sub = self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS,
                                                        self._on_diagnostics, topics.observer_qos(10))
        self._take_state = lambda data, info: self._on_state(data)
        self._decoded = None
        self.most_publishers, self.publisher_names = 0, []
        ns = self.get_namespace().rstrip("/")
        self.plant_node = f"{ns}/plant"

    def others(self):
        """Fully qualified names of the other nodes this process's graph shows on the domain."""
        mine = self.get_fully_qualified_name()
        names = (f"{ns.rstrip('/')}/{name}" for name, ns in self.get_node_names_and_namespaces())
        return sorted(n for n in names if n != mine)

    def watch_publishers(self):
        """Track the most pitch/state publishers seen at once and their node names (a second
        loop on the domain shows as a second publisher)."""
        count = self.state_sub.get_publisher_count()
        if count < 2 or count < self.most_publishers:
            return
        names = sorted("a node not known by name" if i.node_name == "_NODE_NAME_UNKNOWN_" else
                       f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                       for i in self.get_publishers_info_by_topic(self.state_sub.topic_name))
        known = sum(n != "a node not known by name" for n in names)
        if count > self.most_publishers or known > sum(n != "a node not known by name" for n in self.publisher_names):
            self.most_publishers, self.publisher_names = count, names

    def _on_state(self, data):
        if not (self.states and data[4:12] == self.states[-1][4:12]):  # not the same header.stamp again
            self.states.append(data)

    def received(self):
        """States received so far."""
        return len(self.states)

    def decode(self):
        """(stamp [ns], θ, q, effort) arrays of the states received (cached)."""
        if self._decoded is not None and len(self._decoded[0]) == len(self.states):
            return self._decoded
        self._decoded = decode_states(self.states)
        return self._decoded

    def trajectory(self):
        """The received states as an engine Trajectory (module doc), with the measured state
        (pitch/state) in its own columns when the collected states are the truth, and the
        command answering each state (``command_per_state``) when the commands are collected."""
        stamps, theta, q, effort = self.decode()
        moment = np.append(effort[1:], math.nan) if effort.size else effort
        measured_theta = measured_q = None
        if self.counted_sub is not None and self.measured:
            m_stamps, m_theta, m_q, _ = decode_states(self.measured)
            where = np.minimum(np.searchsorted(m_stamps, stamps), m_stamps.size - 1)
            found = m_stamps[where] == stamps
            measured_theta = np.where(found, m_theta[where], np.nan)
            measured_q = np.where(found, m_q[where], np.nan)
        command = (command_per_state(decode_commands(self.commands), theta.size)
                   if self.command_sub is not None else None)
        return Trajectory(stamps.astype(float) / 1e9, theta, q, moment, measured_theta, measured_q, command)


    def _on_diagnostics(self, msg):
        values = plant_values(msg, self.plant_node)
        if values is not None:
            self.diagnostics = values

    def serve(self):
        """Composed layout: take the states already delivered (diagnostics come by the executor)."""
        topics.serve(self.state_sub, self._take_state)
        if self.counted_sub is not None:
            topics.serve(self.counted_sub, self._take_measured)
        if self.command_sub is not None:
            topics.serve(self.command_sub, self._take_command)

    def last_step(self, dt):
        """Index n of the newest state received (None before the first)."""
        if not self.states:
            return None
        return round(state_stamp(self.states[-1]) * 1e-9 / dt)


def decode_states(states):
    """(stamp [ns], θ, q, effort) arrays of serialized JointStates (module doc)."""
    layout = joint_state_layout(states[0]) if states else None
    layout = layout if layout is not None and layout[2] == [topics.JOINT] else None
    size = len(states[0]) if states else 0
    if layout is not None and all(len(d) == size for d in states):
        rows = np.frombuffer(b"".join(states), np.uint8).reshape(len(states), size)
        offsets = layout[0]

        def column(name, dtype):
            start = offsets[name]
            return rows[:, start:start + np.dtype(dtype).itemsize].copy().view(dtype).ravel()
        stamps = column("sec", "<i4").astype(np.int64) * 1_000_000_000 + column("nanosec", "<u4")
        return stamps, column("position", "<f8"), column("velocity", "<f8"), column("effort", "<f8")
    msgs = [topics.from_state(deserialize_message(d, JointState)) for d in states]
    t, theta, q, effort = (np.array(c, float) for c in zip(*msgs)) if msgs else [np.empty(0)] * 4
    return np.rint(t * 1e9).astype(np.int64), theta, q, effort


def decode_commands(commands):
    """The values of serialized Float64 messages (a little-endian CDR header and one double each
    read with numpy, else one by one with rclpy.serialization)."""
    if commands and all(len(d) == 12 and d[:4] == b"\x00\x01\x00\x00" for d in commands):
        return np.frombuffer(b"".join(commands), np.uint8).reshape(len(commands), 12)[:, 4:].copy().view("<f8").ravel()
    return np.array([deserialize_message(d, Float64).data for d in commands], float)
