"""The loop's messages as CDR bytes (pitch_sim/nodes/wire.py): the plant's serialized states,
/clock and the controller's commands are byte for byte what rclpy's serializer makes of the
same messages (but a state's alignment padding, which CDR leaves unspecified), the controller's reader gives back exactly what was written, follows a new
layout, reads any other JointState as rclpy does, and a message that is no usable JointState
is refused (with a warning) while the controller keeps answering."""

import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("rclpy")

from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64  # noqa: E402

from pitch_sim.logs.cdr_layouts import joint_state_layout  # noqa: E402
from pitch_sim.nodes import topics, wire  # noqa: E402

STAMP = st.integers(0, (2 ** 31 - 1) * 10 ** 9 + 999_999_999)
NUMBER = st.floats(allow_nan=False, width=64) | st.sampled_from([float("inf"), -float("inf"), -0.0])


@settings(max_examples=300, deadline=None)
@given(t=STAMP, theta=NUMBER, q=NUMBER, moment=NUMBER)
def test_written_state_is_rclpys_serialization_and_reads_back_exactly(t, theta, q, moment):
    msg = topics.state_message()
    topics.fill_state(msg, t, theta, q, moment)
    data = wire.StateWriter(topics.state_message()).state(t, theta, q, moment)
    assert _zero_padding(data) == _zero_padding(bytes(serialize_message(msg)))
    assert wire.StateReader().read(data) == (t, theta, q, moment)


def _zero_padding(data):
    """``data`` with its CDR alignment padding zeroed: padding bytes are unspecified (Fast CDR
    leaves what its buffer held, and the writer keeps those of the template rclpy serialized
    for it): one run in a full suite had an 'm' in rclpy's padding after the empty frame_id."""
    _, padding, _ = joint_state_layout(data)
    out = bytearray(data)
    for start, end in padding:
        out[start:end] = bytes(end - start)
    return bytes(out)


@settings(max_examples=100, deadline=None)
@given(t=STAMP, value=NUMBER)
def test_clock_and_command_bytes_are_rclpys_serialization(t, value):
    clock = Clock()
    topics.set_stamp(clock.clock, t)
    assert wire.clock_bytes(t) == bytes(serialize_message(clock))
    assert wire.float64_bytes(value) == bytes(serialize_message(Float64(data=value)))


def test_reader_follows_other_layouts_and_refuses_what_is_no_state():
    reader = wire.StateReader()
    ours = wire.StateWriter(topics.state_message()).state(2_000_000_000, 0.5, -0.25, 1.0)
    assert reader.read(ours) == (2_000_000_000, 0.5, -0.25, 1.0)
    framed = JointState(name=["pitch"], position=[1.5], velocity=[2.5], effort=[3.5])
    framed.header.frame_id = "base_link"  # another size and other fixed bytes: a new layout
    framed.header.stamp.sec = 7
    assert reader.read(bytes(serialize_message(framed))) == (7_000_000_000, 1.5, 2.5, 3.5)
    assert reader.read(ours) == (2_000_000_000, 0.5, -0.25, 1.0)  # and back
    same_size = bytes(serialize_message(JointState(name=["roll!"], position=[1.0], velocity=[2.0], effort=[3.0])))
    assert len(same_size) == len(ours)  # other fixed bytes only: read by its own layout
    assert reader.read(same_size) == (0, 1.0, 2.0, 3.0)
    assert reader.read(ours) == (2_000_000_000, 0.5, -0.25, 1.0)
    shifted = bytes(serialize_message(JointState(name=["pitch"], position=[9.0, 8.0], velocity=[], effort=[3.0])))
    assert len(shifted) == len(ours) and reader.read(shifted) is None  # same size, other counts: no velocity
    two = JointState(name=["roll", "pitch"], position=[1.0, 2.0], velocity=[3.0, 4.0], effort=[5.0, 6.0])
    assert reader.read(bytes(serialize_message(two))) == (0, 1.0, 3.0, 5.0)  # rclpy's reading: the first joint
    no_effort = JointState(position=[1.0], velocity=[2.0])
    assert reader.read(bytes(serialize_message(no_effort)))[1:3] == (1.0, 2.0)
    assert reader.read(bytes(serialize_message(JointState()))) is None
    assert reader.read(b"\x00\x01\x00\x00garbage") is None and reader.read(b"") is None


def test_controller_refuses_a_state_without_values_and_keeps_answering(processes, ros):
    """A JointState without position or velocity on pitch/state: one warning, no answer, and
    the next state is answered as before (the controller used to die of an IndexError)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    node = rclpy.create_node("wire_probe", context=ros, start_parameter_services=False)
    executor = SingleThreadedExecutor(context=ros)
    executor.add_node(node)
    answers = []
    node.create_subscription(Float64, topics.MOMENT, lambda m: answers.append(m.data), topics.qos())
    states = node.create_publisher(JointState, topics.STATE, topics.qos())
    controller = processes.node("pd_controller", params={"kp": 4.0, "kd": 1.0})

    def spin_until(predicate, timeout=30.0):
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.02)
        return predicate()

    try:
        assert spin_until(lambda: states.get_subscription_count() and node.count_publishers(topics.MOMENT))
        states.publish(JointState())
        assert spin_until(lambda: "no JointState with a position" in controller.log_path.read_text(), 10), \
            controller.log_path.read_text()
        states.publish(topics.state_message(0.001, theta=0.5, q=-1.0))
        assert spin_until(lambda: answers, 10)
        assert answers == [4.0 * (0.0 - 0.5) - 1.0 * -1.0] and controller.poll() is None
    finally:
        executor.shutdown()
        node.destroy_node()
