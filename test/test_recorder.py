"""recorder node: a recorded lockstep run read back (layout, values, three decoders), late
topics, never overwriting, SIGTERM → complete file, SIGKILL → salvage. Real processes."""

import json
import signal
import sys
import time

import numpy as np
import pytest
import yaml
from conftest import recorded_run, wait_for

from pitch_sim.base.validation import LogError
from pitch_sim.logs import rosbag_schema
from pitch_sim.logs.reader import read_log

#: A test publisher process: JointState on pitch/state and Float64 on pitch/moment, message k
#: carries position k, velocity -k, effort k/2, stamp = its wall publish time; optionally a
#: std_msgs/String on /late starting after ``late_after`` messages. Prints each 100th k.
PUBLISHER = r'''
import sys, time, rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, String
count, period, late_after = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
rclpy.init()
node = Node("test_publisher")
ps = node.create_publisher(JointState, "pitch/state", 1000)
pm = node.create_publisher(Float64, "pitch/moment", 1000)
pl = None
deadline = time.monotonic() + 20
while (ps.get_subscription_count() < 1 or pm.get_subscription_count() < 1) and time.monotonic() < deadline:
    time.sleep(0.02)
time.sleep(0.3)
t0 = time.perf_counter()
for k in range(count):
    if k == late_after:
        pl = node.create_publisher(String, "/late", 10)
        end = time.monotonic() + 10
        while pl.get_subscription_count() < 1 and time.monotonic() < end:
            time.sleep(0.02)
    now = time.time_ns()
    m = JointState(name=["pitch"], position=[float(k)], velocity=[-float(k)], effort=[k / 2])
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(now, 1_000_000_000)
    ps.publish(m)
    pm.publish(Float64(data=k * 0.25))
    if pl is not None:
        pl.publish(String(data=f"late {k}"))
    if k % 100 == 0:
        print(k, flush=True)
    while time.perf_counter() < t0 + (k + 1) * period:
        time.sleep(0.0002)
print("done", flush=True)
time.sleep(2.0)
'''


@pytest.fixture
def publisher_script(tmp_path):
    path = tmp_path / "publisher.py"
    path.write_text(PUBLISHER)
    return path


def start_publisher(processes, script, count, period=0.002, late_after=-1):
    return processes.start([sys.executable, str(script), str(count), str(period), str(late_after)],
                           name="publisher")


def log_text(proc):
    return proc.log_path.read_text(errors="replace")


def written_counts(text):
    """{topic: (received, written)} from the recorder's exit report."""
    out = {}
    for line in text.splitlines():
        if line.startswith("[recorder] /") and "received" in line:
            topic = line.split()[1].rstrip(":")
            parts = line.replace(",", "").split()
            out[topic] = (int(parts[parts.index("received") + 1]), int(parts[parts.index("written") + 1]))
    return out


@pytest.fixture(scope="module")
def lockstep_log(tmp_path_factory):
    """The PD scenario run in lockstep through plant + controller + recorder processes
    (``pitch-sim run pd``, which prints the recorder's own report)."""
    run = recorded_run(tmp_path_factory, "pd")
    assert "exit codes recorder=0, pd_controller=0, plant=0" in run.stdout, run.stdout
    return run.log, run


def test_lockstep_run_recorded_with_rosbag2_layout(lockstep_log):
    from mcap.reader import make_reader
    path, result = lockstep_log
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        header = reader.get_header()
        summary = reader.get_summary()
    assert header.profile == "ros2"
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) == {"sensor_msgs/msg/JointState", "std_msgs/msg/Float64", "rosgraph_msgs/msg/Clock",
                            "diagnostic_msgs/msg/DiagnosticArray", "std_msgs/msg/String"}
    for name, schema in schemas.items():
        assert schema.encoding == "ros2msg"
        assert schema.data.decode() == rosbag_schema.full_definition(name)
    js = schemas["sensor_msgs/msg/JointState"].data.decode()
    assert js.count("=" * 80 + "\nMSG: std_msgs/Header\n") == 1
    assert js.count("=" * 80 + "\nMSG: builtin_interfaces/Time\n") == 1
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {"/pitch/state", "/pitch/moment", "/clock", "/diagnostics", "/pitch/parameters"}
    for topic, ch in channels.items():
        assert ch.message_encoding == "cdr"
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert len(qos) == 1 or topic in ("/diagnostics", "/pitch/parameters")  # one QoS entry per publisher
        # the loop's writers are transient local: a recorder whose side matches late still gets everything
        assert qos[0]["reliability"] == "reliable" and qos[0]["durability"] == "transient_local"
        assert qos[0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_") and len(ch.metadata["topic_type_hash"]) == 71
    stats = summary.statistics
    counts = {summary.channels[cid].topic: n for cid, n in stats.channel_message_counts.items()}
    assert counts["/pitch/state"] == counts["/pitch/moment"] == counts["/clock"] == 6001
    assert stats.chunk_count == len(summary.chunk_indexes) > 0
    with open(path, "rb") as fh:  # every chunk CRC checks out
        assert sum(1 for _ in make_reader(fh, validate_crcs=True).iter_messages(log_time_order=False)) == stats.message_count
    assert all(ci.message_index_length > 0 for ci in summary.chunk_indexes)
    # The recorder's report: nothing dropped.
    report = written_counts(result.stdout)
    assert report["/pitch/state"] == (6001, 6001) and report["/pitch/moment"] == (6001, 6001)


def test_recorded_values_equal_published_by_three_decoders(lockstep_log):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState
    path, result = lockstep_log
    published = result.trajectory()  # what pitch-sim run's collector received from the plant
    log = read_log(path)
    fixed = log.columns("pitch/state")
    assert log.complete and log.series[log.channel("pitch/state").id].fallback == 0
    np.testing.assert_array_equal(fixed["position"], published.theta)
    np.testing.assert_array_equal(fixed["velocity"], published.q)
    np.testing.assert_array_equal(fixed["effort"][1:], published.moment[:-1])
    stamp_ns = fixed["sec"].astype(np.int64) * 1_000_000_000 + fixed["nanosec"]
    np.testing.assert_array_equal(stamp_ns / 1e9, published.t)
    assert np.all(fixed["publish_time"] <= fixed["log_time"])  # sent before received
    generic, raw = [], []
    with open(path, "rb") as fh:
        for _, _, message, decoded in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=["/pitch/state"], log_time_order=False):
            generic.append((decoded.position[0], decoded.velocity[0], decoded.effort[0]))
            m = deserialize_message(message.data, JointState)
            raw.append((m.position[0], m.velocity[0], m.effort[0]))
    ours = np.column_stack([fixed["position"], fixed["velocity"], fixed["effort"]])
    np.testing.assert_array_equal(np.array(generic), ours)
    np.testing.assert_array_equal(np.array(raw), ours)


def test_late_topic_recorded_and_counts_match(processes, tmp_path, publisher_script):
    out = tmp_path / "late.mcap"
    rec = processes.node("recorder", params={"output": str(out), "topics": "[pitch/state,pitch/moment,/late]"})
    pub = start_publisher(processes, publisher_script, 600, late_after=300)
    assert wait_for(lambda: "done" in log_text(pub), timeout=60)
    time.sleep(0.5)
    assert processes.stop(rec, signal.SIGINT) == 0
    log = read_log(out)
    assert log.complete
    late = log.decoded("/late")
    assert len(late) == 300 and late[0][2].data == "late 300" and late[-1][2].data == "late 599"
    np.testing.assert_array_equal(log.columns("pitch/state")["position"], np.arange(600.0))
    np.testing.assert_array_equal(log.columns("pitch/moment")["data"], np.arange(600) * 0.25)
    report = written_counts(log_text(rec))
    assert report == {"/pitch/state": (600, 600), "/pitch/moment": (600, 600), "/late": (300, 300)}


def test_existing_output_is_an_error_or_gets_a_suffix(processes, tmp_path):
    out = tmp_path / "taken.mcap"
    out.write_bytes(b"keep me")
    rec = processes.node("recorder", params={"output": str(out)}, name="rec_error")
    assert rec.wait(30) == 2
    assert "output=" in log_text(rec) and "never overwrites" in log_text(rec)
    assert out.read_bytes() == b"keep me"
    rec = processes.node("recorder", params={"output": str(out), "if_exists": "suffix"}, name="rec_suffix")
    assert wait_for(lambda: "recording" in log_text(rec), timeout=30)
    assert processes.stop(rec) == 0
    assert str(tmp_path / "taken_1.mcap") in log_text(rec)
    assert read_log(tmp_path / "taken_1.mcap").complete and out.read_bytes() == b"keep me"
    blocker = tmp_path / "file"
    blocker.write_text("")
    rec = processes.node("recorder", params={"output": str(blocker / "x.mcap")}, name="rec_bad")
    assert rec.wait(30) == 2  # an I/O error: one line, exit 2
    assert f"cannot create folder {blocker}" in log_text(rec)


def test_sigterm_mid_run_leaves_a_complete_file(processes, tmp_path, publisher_script):
    out = tmp_path / "term.mcap"
    rec = processes.node("recorder", params={"output": str(out)})
    pub = start_publisher(processes, publisher_script, 100000, period=0.001)
    assert wait_for(lambda: "\n1000\n" in log_text(pub), timeout=60)
    assert processes.stop(rec, signal.SIGTERM) == 0
    from mcap.reader import make_reader
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    log = read_log(out)
    assert log.complete and summary is not None
    report = written_counts(log_text(rec))
    n = len(log.columns("pitch/state")["position"])
    assert report["/pitch/state"][1] == n == summary.statistics.channel_message_counts[log.channel("pitch/state").id]
    np.testing.assert_array_equal(log.columns("pitch/state")["position"], np.arange(n))


def test_sigkill_mid_run_salvages_all_but_the_last_flush_interval(processes, tmp_path, publisher_script):
    out = tmp_path / "kill.mcap"
    rec = processes.node("recorder", params={"output": str(out), "flush_interval": 0.5})
    pub = start_publisher(processes, publisher_script, 100000, period=0.001)
    assert wait_for(lambda: "\n2000\n" in log_text(pub), timeout=60)
    killed_at = time.time_ns()
    assert processes.stop(rec, signal.SIGKILL) == -signal.SIGKILL
    processes.stop(pub)  # the log is what it is now; the publisher would go on to 100000
    log = read_log(out)
    assert not log.complete and log.problem
    states = log.columns("pitch/state")
    k = states["position"]
    assert k.size > 500
    np.testing.assert_array_equal(k, np.arange(k.size))  # a gap-free prefix of what was sent
    stamp = states["sec"].astype(np.int64) * 1_000_000_000 + states["nanosec"]
    # Everything published more than the flush interval (plus generous slack for a loaded
    # box) before the kill is in the file.
    assert stamp[-1] >= killed_at - int((0.5 + 2.0) * 1e9)


@pytest.mark.long(16)
def test_sigkill_mid_run_leaves_a_log_analysed_like_a_complete_one(processes, tmp_path):
    """Plant, controller and recorder started as ``pitch-sim run`` starts them (lockstep, the
    scenario file given to the recorder); the recorder is SIGKILLed mid-run, after the step and
    the peak. The scenario, its parameters and the start time are read from the start of the
    cut file, and analyze's metrics equal the offline engine's for the states the file holds."""
    import json
    import subprocess
    from datetime import datetime

    from pitch_sim.base.resources import config_path
    from pitch_sim.core.scenario import Scenario
    from pitch_sim.logs import mcap_records
    from pitch_sim.response.evaluation import evaluate
    from pitch_sim.runs.plan import node_command, recorder_params
    from pitch_sim.sim.engine import simulate_scenario
    from pitch_sim.sim.trajectory import Trajectory

    text = config_path("pd").read_text().replace("duration: 6.0", "duration: 30.0")
    assert "duration: 30.0" in text
    scenario_file = tmp_path / "pd_long.yaml"
    scenario_file.write_text(text)
    out = tmp_path / "killed.mcap"
    recorder = {**recorder_params(out, scenario_file), "flush_interval": 0.2}
    before = time.time()
    controller = processes.start(node_command("pd_controller", scenario_file), name="pd_controller")
    rec = processes.start(node_command("recorder", scenario_file, recorder), name="recorder")
    plant = processes.start(node_command("plant", scenario_file,
                                                  {"state_subscribers": 2, "qos_depth": 30001}), name="plant")
    def states_in_file():
        try:
            return len(read_log(out).columns("pitch/state").get("position", ()))
        except LogError:  # not created or still empty
            return 0
    assert wait_for(lambda: states_in_file() >= 5000 or plant.poll() is not None, timeout=90, period=0.2)
    killed = time.time()
    assert processes.stop(rec, signal.SIGKILL) == -signal.SIGKILL
    for proc in (plant, controller):  # the log is what it is now; the loop would step on to t = 30 s
        processes.stop(proc)
    log = read_log(out)
    n = len(log.columns("pitch/state")["position"])
    assert not log.complete and 5000 <= n < 30001, (n, log.problems)
    record = log.metadata["pitch_sim"]  # right after the header, fsync'ed before any message
    assert record["crc32"] == mcap_records.metadata_crc(record)
    assert record["scenario_yaml"] == text and record["scenario_file"] == str(scenario_file)
    assert before < datetime.fromisoformat(record["started_utc"]).timestamp() < killed

    code = ("import sys; sys.modules['rclpy'] = None\nfrom pitch_sim.cli import main\n"
            f"sys.exit(main(['analyze', {str(out)!r}, '--no-plots', '--out', {str(tmp_path / 'out')!r}]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "file incomplete (" in done.stdout and "scenario pd_long" in done.stdout
    summary = json.loads((tmp_path / "out" / "metrics.json").read_text())
    scenario = Scenario.from_yaml(scenario_file)
    assert summary["scenario"]["plant"] == scenario.plant_params() and summary["t_step"] == 2.0
    assert summary["samples"] == n and summary["t_end"] == (n - 1) * scenario.dt
    offline = simulate_scenario(scenario)
    head = Trajectory(offline.t[:n], offline.theta[:n], offline.q[:n], offline.moment[:n])
    series = np.loadtxt(tmp_path / "out" / "series.csv", delimiter=",", skiprows=1)
    np.testing.assert_array_equal(series[:, 1], head.theta)  # lockstep: the engine's states exactly
    for key, value in evaluate(scenario, head).as_dict().items():
        if isinstance(value, float):
            assert summary["metrics"][key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
        else:
            assert summary["metrics"][key] == value, key


def test_a_recorder_that_receives_nothing_says_why_in_one_line(processes, tmp_path):
    """Started where no loop runs (or after the plant exited): one line says so, why and what to do."""
    recorder = processes.node("recorder", "-r", "__ns:=/nobody", params={"output": tmp_path / "nothing.mcap"})
    assert wait_for(lambda: "recording /nobody/pitch/state" in log_text(recorder), timeout=60), log_text(recorder)
    time.sleep(1.0)
    assert processes.stop(recorder) == 0, log_text(recorder)
    lines = [line for line in log_text(recorder).splitlines() if "received nothing" in line]
    assert len(lines) == 1 and lines[0].startswith("[recorder] received nothing: no publisher of /nobody/pitch/state"), \
        log_text(recorder)
    assert "namespace /nobody" in lines[0] and "start the recorder before the loop or within the linger" in lines[0]


def test_a_recorder_in_one_namespace_counts_only_its_own_loops_diagnostics(processes, tmp_path, ros):
    """/diagnostics is global: a recorder in /uav1 also gets /uav2's plant, here from its 5th message
    on (a writer in this test process that keeps 1). Only /uav1's plant counts toward completeness;
    /uav2's is recorded and reported as another loop's, never as missing."""
    import rclpy
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray

    from pitch_sim.analysis.recorded_run import load_run
    from pitch_sim.base.resources import config_path
    from pitch_sim.logs.completeness import account_file
    from pitch_sim.nodes import topics
    from pitch_sim.nodes.plant_diagnostics import diagnostic_array, status_name

    other = rclpy.create_node("plant", namespace="/uav2", context=ros, start_parameter_services=False)
    try:
        pub = other.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.writer_qos(1))
        for _ in range(5):
            pub.publish(diagnostic_array(status_name("/uav2/plant"), {"mode": "realtime", "t": 1.0}, [], Time()))
        out = tmp_path / "uav1.mcap"
        recorder = processes.node("recorder", "-r", "__ns:=/uav1", params={"output": out})
        assert wait_for(lambda: "/diagnostics: also receiving /uav2/plant (another loop's)" in log_text(recorder),
                        timeout=60), log_text(recorder)
        plant = processes.node("plant", "-r", "__ns:=/uav1", params_file=config_path("step_c0.5"),
                               params={"duration": 0.5, "linger": 0.0})
        assert plant.wait(120) == 0, log_text(plant)
        assert processes.stop(recorder) == 0, log_text(recorder)
    finally:
        other.destroy_node()
    text = log_text(recorder)
    own = next(line for line in text.splitlines() if line.startswith("[recorder] /diagnostics: received"))
    assert own.endswith("dropped 0, missing 0 (before the first 0, gaps 0)"), text
    assert ("[recorder] /diagnostics from /uav2/plant: another loop's, 1 message(s); recorded, not counted toward "
            "this loop's completeness") in text, text
    assert "were not received" not in text and ", missing 0, " in text.splitlines()[-1], text
    accounting = account_file(out, state_topic="/uav1/pitch/state")
    assert accounting.missing() == 0 and list(accounting.others) == ["/diagnostics from /uav2/plant"]
    run = load_run(out)
    assert run.recording["report"]["missing"] == 0 and run.t.size == 501


def fly_with_a_live_change(processes, ros, log, node, name, value, at, after_finish=None):
    """The pd run paced at real time, recorded into ``log`` by a recorder started first, with
    ``node``'s parameter ``name`` set to ``value`` ``at`` s after the plant starts (through its
    set_parameters service); ``after_finish()`` runs once the plant says it finished. Every process
    is stopped (exit 0) before it returns the recorder."""
    from test_nodes import Probe

    from pitch_sim.base.resources import config_path

    recorder = processes.node("recorder", params={"output": log}, name="recorder_first")
    assert wait_for(lambda: "recording /pitch/state" in log_text(recorder), timeout=60)
    plant = processes.node("plant", params_file=config_path("pd"), params={"real_time_factor": 1.0})
    controller = processes.node("pd_controller", params_file=config_path("pd"))
    probe = Probe(ros, name="tuner")
    try:
        assert wait_for(lambda: "starting:" in log_text(plant), timeout=60), log_text(plant)
        time.sleep(at)
        result = probe.set_parameter(name, value, node=node)
        assert result.successful, result.reason
        assert wait_for(lambda: "finished at t=6 s" in log_text(plant), timeout=60), log_text(plant)
        if after_finish is not None:
            after_finish()
        assert plant.wait(60) == 0, log_text(plant)
    finally:
        probe.close()
    for proc in (recorder, controller):
        assert processes.stop(proc) == 0, log_text(proc)
    return recorder


@pytest.mark.long(25)
def test_a_live_retune_is_analysed_alike_by_a_recorder_started_first_or_last(processes, tmp_path, ros):
    """`ros2 param set /pd_controller kp 6.0` halfway through a run paced at real time, recorded by
    a recorder started before the loop and by one started after the plant finished (within its
    linger): both logs hold every announcement, and analyze prints the same for both — a retune
    (the commands follow the gains in effect at each step), θ_final the model's with Kp = 6,
    never "another controller"."""
    from pitch_sim.cli import main

    logs = {order: tmp_path / order / "pd.mcap" for order in ("first", "last")}
    recorders = {}

    def late_recorder():
        recorders["last"] = processes.node("recorder", params={"output": logs["last"]}, name="recorder_last")
    recorders["first"] = fly_with_a_live_change(processes, ros, logs["first"], "pd_controller", "kp", 6.0, 3.0,
                                                after_finish=late_recorder)
    assert processes.stop(recorders["last"]) == 0, log_text(recorders["last"])
    printed = {}
    for order, log in logs.items():
        text = log_text(recorders[order])
        line = next(x for x in text.splitlines() if x.startswith("[recorder] /pitch/parameters: received"))
        assert line.startswith("[recorder] /pitch/parameters: received 3,") and line.endswith("missing 0 (before the "
                                                                                           "first 0, gaps 0)"), text
        assert main(["analyze", str(log), "--no-plots", "--out", str(tmp_path / order / "out")]) == 0
        metrics = json.loads((tmp_path / order / "out" / "metrics.json").read_text())
        printed[order] = (metrics["metrics"], metrics["notes"])
    assert printed["first"] == printed["last"]
    m, notes = printed["first"]
    assert any(n.startswith("pd_controller retuned during the run (from t = ") for n in notes), notes
    assert m["final_value_source"] == "model", m["final_value_note"]
    assert m["y_final"] == pytest.approx(1.0 / (2.0 + 6.0), rel=1e-9)


@pytest.mark.long(20)
def test_a_live_plant_change_is_analysed_as_one(processes, tmp_path, ros):
    """`ros2 param set /plant damping 5.0` during the transient of a pd run paced at real time (about
    t = 2.3 s, the step at 2 s, while q is large enough for the one-step check to see the change):
    analyze checks each step against the plant in effect then (the 0.1 s grace around the
    announcement), says in one note that the plant was retuned and when, θ_final from the last plant
    (the model's, 1/(k + Kp): damping moves no equilibrium), never "another plant" — which the same
    log judged against the start's plant alone is."""
    from dataclasses import replace

    from pitch_sim.analysis.recorded_run import load_run, run_metrics
    from pitch_sim.cli import main

    log = tmp_path / "pd.mcap"
    fly_with_a_live_change(processes, ros, log, "plant", "damping", 5.0, 2.3)
    assert main(["analyze", str(log), "--no-plots", "--out", str(tmp_path / "out")]) == 0
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    m, notes = metrics["metrics"], metrics["notes"]
    retuned = [n for n in notes if n.startswith("the plant was retuned at t = ")]
    assert len(retuned) == 1 and ": damping 0.5 → 5.0: each step is checked against the plant in effect then" in \
        retuned[0] and retuned[0].endswith("θ_final from the last (I=1, c=5, k=2, Δt=0.001 s)"), notes
    assert not any("another plant" in n or "another controller" in n for n in notes), notes
    assert "another plant" not in (m["final_value_note"] or "")
    assert m["final_value_source"] == "model", m["final_value_note"]
    assert m["y_final"] == pytest.approx(1.0 / (2.0 + 4.0), rel=1e-9)
    run = load_run(log)
    start_only = replace(run, scenario=replace(run.scenario, plant_retunes=()))
    assert "another plant flew this run" in run_metrics(start_only).final_value_note
