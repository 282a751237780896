"""pitch-sim analyze: recorded runs give the offline engine's metrics (without rclpy), the
fast decoder agrees with mcap_ros2 on odd layouts and every compression, truncated logs are
salvaged, bad inputs get named errors, --compare tabulates differences."""

import json
import subprocess
import sys

import numpy as np
import pytest

from pitch_sim.base.resources import config_path
from pitch_sim.core.scenario import Scenario
from pitch_sim.logs import rosbag_schema
from pitch_sim.logs.reader import read_log
from pitch_sim.response.evaluation import evaluate
from pitch_sim.sim.engine import simulate_scenario


def analyze(*args):
    """Run ``pitch-sim analyze`` in a subprocess where rclpy cannot be imported."""
    code = ("import sys; sys.modules['rclpy'] = None\n"
            "from pitch_sim.cli import main\n"
            f"sys.exit(main({['analyze', *map(str, args)]!r}))")
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("name", ["pd", "step_c0.5"])
def test_recorded_run_metrics_equal_the_offline_engine_without_rclpy(recorded, tmp_path, name):
    done = analyze(recorded[name], "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "metrics.json").read_text())
    scenario = Scenario.from_yaml(config_path(name))
    expected = evaluate(scenario, simulate_scenario(scenario)).as_dict()
    assert summary["complete"] is True and summary["samples"] == 6001
    assert summary["scenario"]["name"] == name and summary["t_step"] == 2.0
    for key, value in expected.items():
        if isinstance(value, float):
            assert summary["metrics"][key] == pytest.approx(value, rel=1e-12, abs=1e-15), key
        else:
            assert summary["metrics"][key] == value, key
    series = np.loadtxt(tmp_path / "series.csv", delimiter=",", skiprows=1)
    offline = simulate_scenario(scenario)
    np.testing.assert_array_equal(series[:, 1], offline.theta)
    np.testing.assert_array_equal(series[:-1, 3], offline.moment[:-1])  # the last is never applied
    for figure in ("response.png", "phase.png"):
        assert (tmp_path / figure).read_bytes()[:4] == b"\x89PNG"
    assert f"{name}" in done.stdout and "6001 states" in done.stdout


def test_compare_tabulates_differences(recorded, tmp_path):
    done = analyze("--compare", recorded["step_c0.5"], recorded["pd"], "--out", tmp_path, "--no-plots")
    assert done.returncode == 0, done.stderr
    result = json.loads((tmp_path / "compare.json").read_text())
    a, b = result["metrics"]["step_c0.5"], result["metrics"]["pd"]
    diff = result["difference_b_minus_a"]
    for key in ("overshoot", "y_final", "peak", "iae", "effort_abs"):
        assert diff[key] == pytest.approx(b[key] - a[key], rel=1e-12)
    engine = {n: evaluate(s, simulate_scenario(s)).as_dict()
              for n, s in ((n, Scenario.from_yaml(config_path(n))) for n in ("pd", "step_c0.5"))}
    assert a["y_final"] == pytest.approx(engine["step_c0.5"]["y_final"], rel=1e-12)
    assert diff["y_final"] == pytest.approx(engine["pd"]["y_final"] - engine["step_c0.5"]["y_final"], rel=1e-12)
    assert diff["settling_time"] is None  # neither run settles within the 6 s window
    assert "pd − step_c0.5" in done.stdout
    assert (tmp_path / "pd" / "metrics.json").exists() and (tmp_path / "step_c0.5" / "series.csv").exists()


def engine_log(path, scenario, chunk_size=16384, metadata=True, record=None):
    """A log of the offline engine's trajectory as the plant publishes it (state n carries
    effort u_{n-1}; command n on pitch/moment), with the scenario in the 'pitch_sim' record
    (or the mapping ``record`` there; no record when not ``metadata``)."""
    from mcap.writer import CompressionType, Writer
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    tr = simulate_scenario(scenario)
    command = tr.moment - np.asarray(scenario.inputs(tr.t), float)
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="test")
        if metadata:
            w.add_metadata("pitch_sim", record or {"scenario_yaml": scenario.to_yaml(), "scenario_file": "pd.yaml"})
        ids = {}
        for topic, type_name in (("/pitch/state", "sensor_msgs/msg/JointState"), ("/pitch/moment", "std_msgs/msg/Float64")):
            sid = w.register_schema(type_name, "ros2msg", rosbag_schema.full_definition(type_name).encode())
            ids[topic] = w.register_channel(topic, "cdr", sid, rosbag_schema.channel_metadata([rosbag_schema.qos_dict()]))
        for n in range(tr.t.size):
            m = JointState(name=["pitch"], position=[tr.theta[n]], velocity=[tr.q[n]],
                           effort=[tr.moment[n - 1] if n else 0.0])
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(n * 1_000_000, 1_000_000_000)
            w.add_message(ids["/pitch/state"], log_time=10**9 + 2 * n, data=serialize_message(m), publish_time=10**9 + 2 * n)
            w.add_message(ids["/pitch/moment"], log_time=10**9 + 2 * n + 1, data=serialize_message(Float64(data=command[n])),
                          publish_time=10**9 + 2 * n + 1)
        w.finish()
    return tr


def test_truncated_log_is_salvaged_chunk_by_chunk(tmp_path):
    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk
    scenario = Scenario.from_yaml(config_path("pd"))
    full = tmp_path / "full.mcap"
    tr = engine_log(full, scenario)
    with open(full, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
        counts = []
        for ci in chunks:
            fh.seek(ci.chunk_start_offset + 9)
            counts.append(sum(isinstance(r, Message) for r in breakup_chunk(Chunk.read(ReadDataStream(fh)))))
    keep = int(len(chunks) * 0.7)
    cut = chunks[keep].chunk_start_offset + chunks[keep].chunk_length // 2  # inside chunk `keep`
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(full.read_bytes()[:cut])
    log = read_log(broken)
    assert not log.complete and "ends" in log.problem
    assert log.message_count() == sum(counts[:keep])
    done = analyze(broken, "--out", tmp_path / "out", "--no-plots")
    assert done.returncode == 0, done.stderr
    assert "file incomplete" in done.stdout and f"recovered {sum(counts[:keep])} messages" in done.stdout
    summary = json.loads((tmp_path / "out" / "metrics.json").read_text())
    n = summary["samples"]
    assert summary["complete"] is False and n == log.columns("pitch/state")["position"].size
    from pitch_sim.sim.trajectory import Trajectory
    head = Trajectory(tr.t[:n], tr.theta[:n], tr.q[:n], tr.moment[:n])
    expected = evaluate(scenario, head).as_dict()
    assert summary["metrics"]["overshoot"] == pytest.approx(expected["overshoot"], rel=1e-12)
    assert summary["metrics"]["iae"] == pytest.approx(expected["iae"], rel=1e-12)
    # Cut before the step: analysed, and the table says which metrics do not apply.
    early = tmp_path / "early.mcap"
    early.write_bytes(full.read_bytes()[:chunks[1].chunk_start_offset])
    done = analyze(early, "--no-plots", "--out", tmp_path / "early")
    assert done.returncode == 0 and "file incomplete" in done.stdout, done.stdout + done.stderr
    assert "before the step at 2 s: overshoot, undershoot, peak, rise, settling" in done.stdout
    m = json.loads((tmp_path / "early" / "metrics.json").read_text())["metrics"]
    assert m["overshoot"] is None and m["settling_time"] is None and "do not apply" in m["not_applicable"]
    assert m["y_final"] == pytest.approx(1 / 6) and m["final_value_source"] == "model"


def test_log_without_scenario_gets_an_estimated_final_value(tmp_path):
    """No scenario, so no model: θ_final is the tail fit's, which for the linear PD loop is 1/6."""
    engine_log(tmp_path / "bare.mcap", Scenario.from_yaml(config_path("pd")), metadata=False)
    done = analyze(tmp_path / "bare.mcap", "--no-plots", "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())["metrics"]
    assert m["final_value_source"] == "estimated" and "no scenario" in m["final_value_note"]
    assert m["y_final"] == pytest.approx(1 / 6, rel=1e-9) and m["overshoot"] == pytest.approx(36.4498, abs=1e-4)
    assert "estimated ±" in done.stdout and "note: bare: θ_final estimated" in done.stdout


def test_log_of_a_pulse_response_has_no_step_and_does_not_crash(tmp_path):
    from dataclasses import replace

    from pitch_sim.core.inputs import Pulse
    scenario = replace(Scenario.from_yaml(config_path("step_c0.5")), inputs=Pulse(2.0, 1.0, 0.5))
    engine_log(tmp_path / "pulse.mcap", scenario)
    done = analyze(tmp_path / "pulse.mcap", "--out", tmp_path / "out")
    assert done.returncode == 0, done.stderr
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())["metrics"]
    assert m["step"] is False and m["overshoot"] is None and m["y_final"] == 0.0
    assert m["final_value_source"] == "model" and "no step" in done.stdout


def test_empty_foreign_and_topicless_inputs_get_named_errors(tmp_path):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    done = analyze(empty)
    assert done.returncode == 2 and "empty (0 bytes)" in done.stderr
    foreign = tmp_path / "notes.mcap"
    foreign.write_text("plain text, not a log\n" * 10)
    done = analyze(foreign)
    assert done.returncode == 2 and "not an MCAP file" in done.stderr
    other = tmp_path / "other.mcap"
    write_log(other, [("/chatter", "std_msgs/msg/Float64", [float_cdr(1.0)])])
    done = analyze(other)
    assert done.returncode == 2
    assert "no pitch/state (sensor_msgs/msg/JointState) channel in the log, in any namespace" in done.stderr and "/chatter" in done.stderr
    done = analyze(tmp_path / "missing.mcap")
    assert done.returncode == 2 and "no such file" in done.stderr


def float_cdr(value):
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64
    return serialize_message(Float64(data=value))


def joint_cdr(k, frame_id="", names=("pitch",)):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    m = JointState(name=list(names), position=[k * 0.5] * len(names), velocity=[-k] * len(names),
                   effort=[k / 3] * len(names))
    m.header.frame_id = frame_id
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 1_000_000, 1_000_000_000)
    return serialize_message(m)


def write_log(path, topics, compression="zstd", chunk_size=4096):
    """A ros2-profile log with [(topic, type, [cdr payloads])], messages 1 ms apart."""
    from mcap.writer import CompressionType, Writer
    kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=chunk_size, compression=kinds[compression])
        w.start(profile="ros2", library="test")
        ids = []
        for topic, type_name, _ in topics:
            sid = w.register_schema(type_name, "ros2msg", rosbag_schema.full_definition(type_name).encode())
            ids.append(w.register_channel(topic, "cdr", sid, rosbag_schema.channel_metadata([rosbag_schema.qos_dict()])))
        for cid, (_, _, payloads) in zip(ids, topics):
            for k, data in enumerate(payloads):
                w.add_message(cid, log_time=1_000_000 * k + cid, data=data, publish_time=1_000_000 * k)
        w.finish()


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_fast_decoder_equals_mcap_ros2_with_odd_messages(tmp_path, compression):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    payloads = [joint_cdr(k, frame_id="base_link") for k in range(3000)]
    payloads[100] = joint_cdr(100, frame_id="x")          # another size
    payloads[200] = joint_cdr(200, frame_id="base_lInk")  # same size, other bytes
    payloads[300] = joint_cdr(300, names=("pitch", "roll"))
    path = tmp_path / f"odd_{compression}.mcap"
    write_log(path, [("/pitch/state", "sensor_msgs/msg/JointState", payloads),
                     ("/pitch/moment", "std_msgs/msg/Float64", [float_cdr(k / 7) for k in range(3000)])],
              compression=compression)
    log = read_log(path)
    cols = log.columns("/pitch/state")
    assert log.series[log.channel("/pitch/state").id].fallback == 3
    with open(path, "rb") as fh:
        ref = [(m.log_time, d.position[0], d.velocity[0], d.effort[0], d.header.stamp.nanosec)
               for _, _, m, d in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                   topics=["/pitch/state"])]
    ref = np.array(ref, dtype=float)
    ours = np.column_stack([cols["log_time"], cols["position"], cols["velocity"], cols["effort"], cols["nanosec"]])
    np.testing.assert_array_equal(ours, ref)
    np.testing.assert_array_equal(log.columns("/pitch/moment")["data"], np.arange(3000) / 7)


def test_t_step_option_overrides_the_scenario_step(recorded):
    from pitch_sim.analysis import recorded_run
    default = recorded_run.run_metrics(recorded_run.load_run(recorded["pd"])).as_dict()
    same = recorded_run.run_metrics(recorded_run.load_run(recorded["pd"], t_step=2.0)).as_dict()
    assert same == default  # the override path computes what evaluate() does
    later = recorded_run.load_run(recorded["pd"], t_step=2.5)
    assert later.t_step == 2.5 and recorded_run.run_metrics(later).peak_time == pytest.approx(default["peak_time"] - 0.5)


def test_fast_decoder_ignores_cdr_padding_bytes(tmp_path):
    """Serializers leave alignment padding uninitialised: it must not send messages to the slow path."""
    from pitch_sim.logs.cdr_layouts import joint_state_layout
    payloads = []
    for k in range(500):
        data = bytearray(joint_cdr(k, frame_id="base_link"))
        _, padding, _ = joint_state_layout(bytes(data))
        for start, end in padding:
            data[start:end] = bytes((k * 37 + i) % 256 for i in range(start, end))
        payloads.append(bytes(data))
    path = tmp_path / "padding.mcap"
    write_log(path, [("/pitch/state", "sensor_msgs/msg/JointState", payloads)])
    log = read_log(path)
    assert log.series[log.channel("/pitch/state").id].fallback == 0
    np.testing.assert_array_equal(log.columns("/pitch/state")["position"], np.arange(500) * 0.5)


def test_scenario_recorded_in_a_log_is_checked_like_a_scenario_file(tmp_path):
    """A typo in the recorded scenario is refused with the known keys listed (exit 2, the log
    and its record named; --scenario replaces it); a recorded scenario whose record fails
    its crc32 is not used, and the note says so."""
    from pitch_sim.logs.mcap_records import metadata_crc
    scenario = Scenario.from_yaml(config_path("pd"))
    typo = {"scenario_yaml": scenario.to_yaml().replace("damping:", "dampnig:"), "scenario_file": "pd.yaml"}
    typo["crc32"] = metadata_crc(typo)
    path = tmp_path / "typo.mcap"
    engine_log(path, scenario, record=typo)
    done = analyze(path, "--no-plots", "--out", tmp_path / "typo")
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1
    assert f"{path}: the scenario recorded in the log is invalid (plant.dampnig=0.5 is invalid: is not a " \
           "parameter of the plant node (known: actuator.delay_steps," in done.stderr and "--scenario" in done.stderr
    done = analyze(path, "--no-plots", "--out", tmp_path / "given", "--scenario", "pd")
    assert done.returncode == 0, done.stderr
    damaged = dict(typo, scenario_yaml=scenario.to_yaml().replace("damping: 0.5", "damping: 0.7"))
    engine_log(tmp_path / "crc.mcap", scenario, record=damaged)
    done = analyze(tmp_path / "crc.mcap", "--no-plots", "--out", tmp_path / "crc")
    assert done.returncode == 0, done.stderr
    assert "file damaged (metadata record 'pitch_sim' at byte 33 fails its CRC (damaged); not used)" in done.stdout
    assert "no scenario" in done.stdout


def test_t_step_near_the_end_or_not_finite_is_named(tmp_path):
    """--t-step leaving one sample after it says so (not "the data end before it"); nan is refused in one line."""
    engine_log(tmp_path / "pd.mcap", Scenario.from_yaml(config_path("pd")))
    done = analyze(tmp_path / "pd.mcap", "--t-step", "5.9995", "--no-plots", "--out", tmp_path / "late")
    assert done.returncode == 0, done.stderr
    assert "only 1 sample lies at or after the step at 5.9995 s (t = 6 s; the metrics after the step need " \
           "at least 3): overshoot" in done.stdout, done.stdout
    for bad in ("nan", "inf"):
        done = analyze(tmp_path / "pd.mcap", "--t-step", bad, "--no-plots", "--out", tmp_path / "bad")
        assert done.returncode == 2 and done.stderr.splitlines() == [
            f"pitch-sim analyze: error: t_step={bad} is invalid: must be finite"], done.stderr
    for bad in ("-5", "1e308"):  # (a step the user gives outside the data: issue 17 audit, lesser gaps)
        done = analyze(tmp_path / "pd.mcap", "--t-step", bad, "--no-plots", "--out", tmp_path / "bad")
        assert done.returncode == 2 and done.stderr.splitlines() == [
            f"pitch-sim analyze: error: --t-step={float(bad)!r} is invalid: must lie within the data of pd, "
            "[0, 6] s"], done.stderr


def _jittered(n, dt, jitter, seed, drop=()):
    """Stamps k·dt + U(−jitter, jitter)·dt of states 0…n−1 (the first on the grid), without ``drop``."""
    rng = np.random.default_rng(seed)
    k = np.setdiff1d(np.arange(n), list(drop))
    return (k + np.where(k > 0, rng.uniform(-jitter, jitter, k.size), 0.0)) * dt


@pytest.mark.parametrize("estimated", [False, True])
def test_gaps_in_jittered_stamps_are_counted_on_the_grid_and_in_time_order(estimated):
    """Found by bench/fuzz_inputs.py: on stamps jittered by 40 % of Δt, a spacing of 1.5…1.8 Δt was
    a gap of one state (none is missing) given as t[i] + Δt … t[i+1] − Δt, its end before its start
    ('t = 0.00480966 … 0.00439313 s'). The states are counted on the grid through the stamps;
    without a scenario, on the stamps' own period (the median spacing is off by a few 1e-3)."""
    import re

    from pitch_sim.analysis.stamp_grid import missing_states as _gaps

    dt = 0.001
    grid = np.arange(6001) * dt
    assert _gaps(grid, dt)[1] is None
    holes, text = _gaps(np.delete(grid, list(range(3000, 3005)) + [4000]), dt, estimated)
    assert holes.tolist() == [2999, 3994] and text == "6 states missing in 2 gap(s) (t = 3 … 3.004 s, 4 … 4 s)"
    for seed in range(20):
        t = _jittered(6001, dt, 0.4, seed)
        given = float(np.median(np.diff(t))) if estimated else dt
        holes, text = _gaps(t, given, estimated)
        assert not holes.size and text is None, text
        holes, text = _gaps(_jittered(6001, dt, 0.4, seed, drop=range(3000, 3005)), given, estimated)
        (start, end), = re.findall(r"\(t = (\S+) … (\S+) s\)", text)
        assert holes.tolist() == [2999] and text.startswith("5 states missing in 1 gap(s)"), text
        assert abs(float(start) - 3) < 0.5 * dt and abs(float(end) - 3.004) < 0.5 * dt, text


def test_gaps_in_stamps_on_no_grid_are_the_intervals_between_their_states():
    """Jitter past 45 % of Δt leaves no grid to count on: the gaps are counted from the spacing and
    each is the interval between the two states around it, in time order, and the line says so."""
    import re

    from pitch_sim.analysis.stamp_grid import missing_states as _gaps

    t = _jittered(6001, 0.001, 0.49, 1)
    holes, text = _gaps(t, 0.001)
    assert holes.size and "the stamps are on no 0.001 s grid to within 45 % of it" in text, text
    spans = re.findall(r"between t = (\S+) and (\S+) s", text)
    assert len(spans) == 3 and all(float(a) < float(b) for a, b in spans), text
    assert [(f"{t[i]:g}", f"{t[i + 1]:g}") for i in holes[:3]] == spans


def test_analyze_on_jittered_stamps_finds_the_states_dropped_and_no_others(tmp_path, capsys):
    import random

    import mcap_content

    from pitch_sim.cli import main

    base = mcap_content.Base(Scenario.from_yaml(config_path("pd")))
    for drop in ((), range(3000, 3005)):
        log = mcap_content.Log(base)
        mcap_content.stamps_jitter(log, random.Random(1))
        log.drop_states.update(drop)
        path = tmp_path / f"jitter{len(drop)}.mcap"
        mcap_content.write(path, base, log)
        assert main(["analyze", str(path), "--no-plots", "--out", str(tmp_path / path.stem)]) == 0
        out, err = capsys.readouterr()
        assert "Warning" not in err, err
        if drop:
            assert "/pitch/state: 5 states missing in 1 gap(s) (t = 3 … 3.004 s)" in out + err, out + err
        else:
            assert "missing" not in out + err and "gap" not in out + err, out + err
