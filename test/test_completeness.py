"""The recording accounting (pitch_sim.logs.completeness): sequence numbers per topic, steps of the
states, restarts, the missing tail, and the same numbers from a written log."""

import json

import pytest

from pitch_sim.logs.completeness import Completeness, TopicAccount, account_file

MS = 1_000_000


def feed(acc, steps, seq_offset=1, topic="/pitch/state"):
    for n in steps:
        acc.add(topic, n + seq_offset, n * MS)


def test_late_start_gaps_and_step_labels():
    acc = Completeness(dt=0.001)
    feed(acc, list(range(949, 1200)) + list(range(1300, 30001)))
    state = acc.topics["/pitch/state"]
    assert (state.received, state.before_first, state.gaps, state.missing) == (30001 - 949 - 100, 949, 100, 1049)
    assert state.ranges == [(1201, 1300)]  # sequence numbers n + 1 of steps 1200..1299
    steps = acc.steps.summary()
    assert steps["runs"] == [{"first_step": 949, "last_step": 30000, "missing_inside": 100}]
    assert steps["missing_ranges"] == [{"run": 0, "from_step": 1200, "to_step": 1299}]
    lines = acc.lines()
    assert "recording starts at step 949, steps 0..948 were not recorded" in lines[1]
    assert acc.missing() == 1049 and json.loads(json.dumps(acc.report()))["missing"] == 1049


def test_restart_is_a_new_segment_and_the_tail_comes_from_the_final_time():
    acc = Completeness(dt=0.001)
    feed(acc, range(0, 500))
    events = [acc.add("/pitch/state", 1, 0), acc.add("/pitch/state", 2, MS), acc.add("/pitch/state", 5, 4 * MS)]
    assert [e[0] for e in events] == ["restart", None, "gap"] and events[2][1:] == (2, 2)
    assert acc.topics["/pitch/state"].segments == 2
    assert [r[:2] for r in acc.steps.runs] == [[0, 499], [0, 4]]
    acc.steps.final_t = 0.010
    assert acc.steps.tail() == 6 and acc.missing() == 2 + 6


def test_a_re_sent_first_state_is_counted_once_not_as_a_new_run():
    acc = Completeness(dt=0.001)
    for seq, n in enumerate((0, 0, 0, 1, 2, 3), start=1):  # state 0 published three times
        acc.add("/pitch/state", seq, n * MS)
    assert acc.steps.runs == [[0, 3, 0]] and acc.steps.repeated == 2 and acc.missing() == 0
    assert acc.lines()[-1] == "/pitch/state: 2 state(s) with the previous one's stamp again (re-sent), counted once"


def test_stamp_gap_without_sequence_numbers_and_dt_from_the_first_pair():
    acc = Completeness(dt=None)
    for n in (10, 11, 12, 20, 21):
        event = acc.add("/pitch/state", 0, n * 2 * MS)  # no sequence numbers, dt = 2 ms
    assert event == (None, 0, 0)
    assert acc.steps.dt == pytest.approx(0.002)
    assert acc.steps.runs == [[10, 21, 7]]
    assert acc.topics["/pitch/state"].unnumbered == 5


def test_topic_account_events():
    a = TopicAccount("/x")
    assert [a.add(s) for s in (3, 4, 7, 2)] == [("first", 2), (None, 0), ("gap", 2), ("restart", 1)]
    assert a.summary() == {"received": 4, "missing": 5, "before_first": 3, "gaps": 2, "publishers": 2,
                           "concurrent_publishers": 2, "unnumbered": 0}


def test_topic_account_is_per_publisher():
    """Two publishers on one topic at once (two pd_controllers, two vehicles' plants on
    /diagnostics): each writer's numbers are followed on their own; a new writer when the only
    one went away (publishers = 1) replaces it: a restart; one that joins while fewer are
    open than matched is another publisher."""
    a = TopicAccount("/pitch/moment")
    seqs = [s for k in range(1, 2001) for s in (3000 + k, k)]  # A from #3001, B from #1, interleaved
    events = [a.add(s, publishers=2) for s in seqs]
    assert events[0] == ("first", 3000) and events[1] == ("another", 0)
    assert all(e == (None, 0) for e in events[2:])
    assert (a.gaps, a.before_first, a.segments, a.concurrent) == (0, 3000, 2, 2)
    assert a.add(2005, publishers=2) == ("gap", 4)  # B lost 2001..2004
    b = TopicAccount("/pitch/state")
    assert [b.add(s, publishers=1) for s in (1, 2, 3, 1, 2, 3, 4)] == [
        ("first", 0), (None, 0), (None, 0), ("restart", 0), (None, 0), (None, 0), (None, 0)]
    assert (b.segments, b.concurrent, b.missing) == (2, 1, 0)


def test_the_same_accounting_from_a_written_log(tmp_path):
    from rclpy.serialization import serialize_message

    from pitch_sim.logs.writer import LogWriter
    from pitch_sim.nodes.topics import state_message

    log = LogWriter(tmp_path / "gaps.mcap")
    channel, problem = log.channel("/pitch/state", "sensor_msgs/msg/JointState", [])
    assert problem is None
    live = Completeness(dt=0.001)
    for n in list(range(5, 40)) + list(range(45, 60)):
        data = serialize_message(state_message(t=n * 1e-3))
        live.add("/pitch/state", n + 1, n * MS)
        log.write(channel, n, data, n, n + 1)
    log.finish()
    again = account_file(tmp_path / "gaps.mcap", dt=0.001)
    assert again.report() == live.report()
    assert again.report()["topics"]["/pitch/state"]["missing"] == 5 + 5


def test_diagnostics_of_another_loop_are_recorded_apart_never_missing(tmp_path):
    """/diagnostics is global: a recorder in /uav1 also gets /uav2's plant and other nodes. Only its
    own plant counts toward completeness (a restarted one replaces it); the others are accounted
    apart as another loop's, so /uav2's plant joining at its message #7 is no "missing 6"."""
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import serialize_message

    from pitch_sim.logs.completeness import FOREIGN, diagnostics_plants
    from pitch_sim.logs.writer import LogWriter
    from pitch_sim.nodes.plant_diagnostics import diagnostic_array, status_name

    def plant(ns):
        return serialize_message(diagnostic_array(status_name(f"{ns}/plant"), {"mode": "lockstep", "t": 1.5}, [],
                                                  Time(sec=3)))

    foreign = serialize_message(DiagnosticArray(status=[DiagnosticStatus(name="battery", hardware_id="bms",
                                                                         values=[KeyValue(key="v", value="12")])]))
    assert diagnostics_plants(plant("/uav2")) == ["/uav2/plant"] and diagnostics_plants(foreign) == []
    assert diagnostics_plants(plant("/uav2")[:-9]) is None and diagnostics_plants(b"\x00") is None
    messages = [(plant("/uav2"), 7), (plant("/uav1"), 1), (foreign, 3), (plant("/uav2"), 8), (plant("/uav1"), 2),
                (plant("/uav1"), 1), (plant("/uav1"), 2)]  # (the last two: uav1's plant restarted)
    live = Completeness("/uav1/pitch/state", dt=0.001)
    log = LogWriter(tmp_path / "uav1.mcap")
    channel, _ = log.channel("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", [])
    for k, (data, sequence) in enumerate(messages):
        source = live.source_of("/diagnostics", data)
        live.add("/diagnostics", sequence, publishers=3, source=source)
        log.write(channel, k, data, k, sequence)
    log.finish()
    own = live.topics["/diagnostics"]
    assert (own.received, own.missing, own.segments) == (4, 0, 2) and live.missing() == 0
    assert sorted(live.others) == sorted([f"/diagnostics from {FOREIGN}", "/diagnostics from /uav2/plant"])
    assert live.others["/diagnostics from /uav2/plant"].received == 2
    assert ("/diagnostics from /uav2/plant: another loop's, 2 message(s); recorded, not counted toward this loop's "
            "completeness") in live.lines()
    again = account_file(tmp_path / "uav1.mcap", dt=0.001, state_topic="/uav1/pitch/state")
    assert again.report() == live.report() and again.missing() == 0
