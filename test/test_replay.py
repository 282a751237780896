"""replay node: a subscriber gets the log's messages in order, byte for byte, with the
recorded timing (span ratio at rate 1 vs 2), topic selection, remap and start offset."""

import time

import numpy as np
import pytest
from conftest import Streams, wait_for

from pitch_sim.logs import rosbag_schema

N = 200
PERIOD_NS = 10_000_000  # 100 Hz for 2 s


def write_log(path):
    """/pitch/state (position k) and /pitch/moment (k/4) every 10 ms, k = 0..N-1."""
    from mcap.writer import Writer
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    payloads = {"state": [], "moment": []}
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=4096)
        w.start(profile="ros2", library="test")
        ids = {}
        for topic, type_name in (("/pitch/state", "sensor_msgs/msg/JointState"), ("/pitch/moment", "std_msgs/msg/Float64")):
            sid = w.register_schema(type_name, "ros2msg", rosbag_schema.full_definition(type_name).encode())
            ids[topic] = w.register_channel(topic, "cdr", sid, rosbag_schema.channel_metadata([rosbag_schema.qos_dict()]))
        for k in range(N):
            state = serialize_message(JointState(name=["pitch"], position=[float(k)], velocity=[0.0], effort=[0.0]))
            moment = serialize_message(Float64(data=k / 4))
            payloads["state"].append(state)
            payloads["moment"].append(moment)
            w.add_message(ids["/pitch/state"], log_time=5 * 10**9 + k * PERIOD_NS, data=state, publish_time=0)
            w.add_message(ids["/pitch/moment"], log_time=5 * 10**9 + k * PERIOD_NS + 1, data=moment, publish_time=0)
        w.finish()
    return payloads


class Probe:
    """In-process raw subscriber recording (wall receive time, bytes) per topic."""

    def __init__(self, topics):
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("replay_probe", context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.got = {t: [] for t in topics}
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        # each message taken as soon as it is delivered (its arrival time is what is checked)
        self.streams = Streams(self.node, [self.node.create_subscription(msg_type, topic, self._cb(topic), qos, raw=True)
                                           for topic, msg_type in topics.items()], gather=0.0)

    def _cb(self, topic):
        return lambda data: self.got[topic].append((time.monotonic(), data))

    def spin_until(self, predicate, timeout):
        return self.streams.spin_until(self.executor, predicate, timeout)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


@pytest.fixture
def log(tmp_path):
    path = tmp_path / "replay_me.mcap"
    return path, write_log(path)


def replay(processes, probe, path, name, expect, topic, **params):
    proc = processes.node("replay", params={"path": str(path), "wait_for_subscribers": 1, **params}, name=name)
    probe.spin_until(lambda: len(probe.got[topic]) >= expect or proc.poll() is not None, timeout=60)
    probe.spin_until(lambda: False, timeout=0.3)  # anything extra would arrive now
    assert wait_for(lambda: proc.poll() is not None, timeout=20) and proc.returncode == 0
    return list(probe.got[topic])


def test_replay_in_order_with_recorded_timing_scaled_by_rate(processes, log):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    path, payloads = log
    spans = {}
    for rate in (1.0, 2.0):
        probe = Probe({"/pitch/state": JointState, "/pitch/moment": Float64})
        try:
            got = replay(processes, probe, path, f"replay_rate{rate:g}", N, "/pitch/state", rate=rate)
            moments = [data for _, data in probe.got["/pitch/moment"]]
        finally:
            probe.close()
        assert [data for _, data in got] == payloads["state"]  # all, in order, byte for byte
        assert moments == payloads["moment"]
        assert "wait_for_subscribers" not in (processes.tmp_path / f"replay_rate{rate:g}.log").read_text()
        spans[rate] = got[-1][0] - got[0][0]
    recorded_span = (N - 1) * PERIOD_NS / 1e9
    assert 0.8 * recorded_span <= spans[1.0] <= 1.5 * recorded_span
    assert spans[1.0] / spans[2.0] == pytest.approx(2.0, rel=0.2)


def test_replay_selected_topic_remapped_from_an_offset(processes, log):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    path, payloads = log
    probe = Probe({"/replayed/moment": Float64, "/pitch/state": JointState})
    try:
        got = replay(processes, probe, path, "replay_select", N // 2, "/replayed/moment", rate=4.0,
                     topics="[pitch/moment]", remap="['pitch/moment:=/replayed/moment']", start_offset=1.0)
        state_count = len(probe.got["/pitch/state"])
    finally:
        probe.close()
    # start_offset 1 s skips k = 0..99; only the selected topic is published, under its new name.
    assert [data for _, data in got] == payloads["moment"][N // 2:]
    assert state_count == 0
    values = np.frombuffer(b"".join(d[4:] for _, d in got), "<f8")
    np.testing.assert_array_equal(values, np.arange(N // 2, N) / 4)


def test_replay_unknown_topic_is_a_named_error(processes, log):
    path, _ = log
    proc = processes.node("replay", params={"path": str(path), "topics": "[/nope]"}, name="replay_bad")
    assert proc.wait(30) == 2
    text = proc.log_path.read_text()
    assert "topics=['/nope']" in text and "not in the log" in text and "/pitch/state" in text
    proc = processes.node("replay", params={"path": str(path), "remap": "['nothere:=/x']"}, name="replay_bad_remap")
    assert proc.wait(30) == 2  # (a remap the replay would not use is refused, not ignored)
    assert proc.log_path.read_text().strip().splitlines() == [
        "replay: error: remap='nothere:=/x' is invalid: /nothere is not in the log (it has: /pitch/moment, /pitch/state)"]


def test_replayed_moment_stream_drives_a_plant_open_loop(processes, tmp_path):
    """Replay only pitch/moment into a realtime plant with other parameters: every moment
    the plant applied is one of the recorded commands, and its states are exactly the
    core's RK4 map of its own parameters driven by those moments (a re-simulation)."""
    from mcap.writer import Writer
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from pitch_sim.core.integrator import Stepper
    from pitch_sim.core.model import PitchPlant

    commands = 0.5 + np.arange(1500) / 1000.0  # distinct values, 1 kHz for 1.5 s
    path = tmp_path / "moments.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=4096)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("std_msgs/msg/Float64", "ros2msg",
                                rosbag_schema.full_definition("std_msgs/msg/Float64").encode())
        cid = w.register_channel("/pitch/moment", "cdr", sid, rosbag_schema.channel_metadata([rosbag_schema.qos_dict()]))
        for k, value in enumerate(commands):
            w.add_message(cid, log_time=10**9 + k * 1_000_000, data=serialize_message(Float64(data=value)),
                          publish_time=0)
        w.finish()
    probe = Probe({"/pitch/state": JointState})
    try:
        plant = processes.node("plant", params={
            "mode": "realtime", "real_time_factor": 1.0, "duration": 0.0, "inertia": 2.0, "damping": 3.0,
            "stiffness": 5.0, "command_publishers": 0, "state_subscribers": 1, "input.type": "none"})
        # the plant steps (zero moment) before the replay starts, so no command comes before it runs
        assert probe.spin_until(lambda: len(probe.got["/pitch/state"]) > 0, timeout=30)
        proc = processes.node("replay", params={"path": str(path), "wait_for_subscribers": 1,
                                                "topics": "[pitch/moment]"}, name="replay_moments")
        probe.spin_until(lambda: proc.poll() is not None, timeout=60)  # keep taking states meanwhile
        probe.spin_until(lambda: False, timeout=0.3)
        assert proc.returncode == 0 and plant.poll() is None, plant.log_path.read_text()
    finally:
        probe.close()
    states = [deserialize(data) for _, data in probe.got["/pitch/state"]]
    theta = np.array([s.position[0] for s in states])
    q = np.array([s.velocity[0] for s in states])
    effort = np.array([s.effort[0] for s in states])
    applied = effort[effort != 0]
    assert applied.size > 100, plant.log_path.read_text()
    assert np.all(np.isin(applied, commands))  # only recorded commands were applied
    assert np.unique(applied).size > 50
    step = Stepper(PitchPlant(2.0, 3.0, 5.0), 0.001).step
    for n in range(len(states) - 1):  # consecutive states received: the plant's own RK4 map
        if states[n + 1].header.stamp.nanosec - states[n].header.stamp.nanosec == 1_000_000:
            assert step(theta[n], q[n], effort[n + 1]) == (theta[n + 1], q[n + 1])


def deserialize(data):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    return deserialize_message(data, JointState)


def test_replay_salvages_a_cut_log_and_refuses_a_non_log_in_one_line(processes, log, tmp_path):
    """A log cut in the middle is replayed as far as it can be read, with a warning saying
    so (exit 0), and a wait for subscribers that timed out says for which topic; a file that is no log is one line ``replay: error: …`` and exit status 2."""
    from sensor_msgs.msg import JointState
    path, payloads = log
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:path.stat().st_size // 2])
    probe = Probe({"/pitch/state": JointState})  # nobody takes /pitch/moment: the wait says so
    try:
        got = replay(processes, probe, cut, "replay_cut", N, "/pitch/state", rate=20.0)
    finally:
        probe.close()
    text = (tmp_path / "replay_cut.log").read_text()
    assert "file incomplete (file ends at byte" in text and "Traceback" not in text
    assert "wait_for_subscribers=1: after 10 s /pitch/moment has 0; replaying anyway" in text
    assert 0 < len(got) < N and [d for _, d in got] == payloads["state"][:len(got)]
    bad = tmp_path / "notes.mcap"
    bad.write_text("not a log\n")
    proc = processes.node("replay", params={"path": str(bad)}, name="replay_text")
    assert proc.wait(30) == 2
    lines = [line for line in proc.log_path.read_text().splitlines() if line.strip()]
    assert lines == [f"replay: error: {bad}: not an MCAP file (the first 8 bytes are not the MCAP magic)"]


@pytest.mark.parametrize("module,arg", [("replay", "path:="), ("replay", "rate:="), ("plant", "duration:=")])
def test_node_argument_rcl_cannot_parse_is_one_line(processes, module, arg):
    """``-p path:=`` (no value) makes rcl refuse to initialise: one line naming the argument and
    the rule, exit 2 (not rclpy's RCLError traceback nor rcl's own log line); every node starts
    through spin.begin."""
    proc = processes.node(module, "-p", arg, name=f"{module}_{arg[:-2]}_empty")
    assert proc.wait(30) == 2
    lines = [line for line in proc.log_path.read_text().splitlines() if line.strip()]
    assert lines == [f"{module}: error: --ros-args -p {arg} is invalid: rcl cannot parse it; a parameter is "
                     "-p NAME:=VALUE with a value (an empty string is -p NAME:=\"''\")"]


@pytest.mark.parametrize("arg", ["remap:=[]", "topics:=[]"])
def test_an_empty_list_parameter_is_the_empty_list(processes, log, arg):
    """``-p remap:=[]``: rcl gives an empty list no type, and reading it raised
    ParameterUninitializedException (a traceback, found by bench/fuzz_inputs.py at seed 11); it is
    the empty list: no remap, or every topic."""
    proc = processes.node("replay", "-p", arg, params={"path": str(log[0]), "rate": 100.0},
                          name=f"replay_{arg[:-5]}_empty")
    assert proc.wait(60) == 0
    text = proc.log_path.read_text()
    assert "Traceback" not in text and "published" in text, text
