"""The flight-like loop through ROS (issue 19): ``pitch-sim run pd_noisy`` (noise, bias, delays,
servo lag and gusts on) equals the offline engine to the last bit in both layouts, and its log
holds the true state on pitch/truth and the measured one on pitch/state, each equal to the
engine's, which ``analyze`` reads as such."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import DOMAIN_ID, CliRun, recorded_run

from pitch_sim.base.resources import config_path
from pitch_sim.core.scenario import Scenario
from pitch_sim.logs.reader import read_log
from pitch_sim.response.final_value import model_final_value
from pitch_sim.sim.engine import simulate_scenario

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.long(10)
@pytest.mark.parametrize("layout", ["processes", "composed"])
def test_noisy_run_equals_the_engine_and_logs_truth_and_measurement(layout, tmp_path, tmp_path_factory):
    if layout == "composed":  # the session's composed pd_noisy run (also test_final_value_ros's, test_layouts')
        done = recorded_run(tmp_path_factory, "pd_noisy")
    else:
        folder = tmp_path / "processes"
        folder.mkdir()
        done = CliRun(folder, "pd_noisy", subprocess.run(
            [sys.executable, "-m", "pitch_sim.cli", "run", "pd_noisy", "--record", str(folder / "pd_noisy.mcap"),
             "--out", str(folder / "out"), "--no-plots", "--domain", str(DOMAIN_ID)],
            capture_output=True, text=True, timeout=180, cwd=folder))
    log = done.log
    assert done.returncode == 0, done.stdout + done.stderr
    assert "max |θ_ros − θ_offline| = 0 rad over 6001 states" in done.stdout
    offline = simulate_scenario(Scenario.from_yaml(config_path("pd_noisy")))
    recorded = read_log(log)
    truth, measured = recorded.columns("/pitch/truth"), recorded.columns("/pitch/state")
    np.testing.assert_array_equal(truth["position"], offline.theta)
    np.testing.assert_array_equal(truth["velocity"], offline.q)
    np.testing.assert_array_equal(measured["position"], offline.theta_measured)
    np.testing.assert_array_equal(measured["velocity"], offline.q_measured)
    np.testing.assert_array_equal(truth["effort"][1:], offline.moment[:-1])  # the applied moment
    np.testing.assert_array_equal(recorded.columns("/pitch/moment")["data"][:6000], offline.command[:6000])
    ran = np.genfromtxt(done.out / "trajectory.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(ran["theta"], offline.theta)  # the truth, collected from pitch/truth
    np.testing.assert_array_equal(ran["theta_measured"], offline.theta_measured)
    np.testing.assert_array_equal(ran["q_measured"], offline.q_measured)
    np.testing.assert_array_equal(ran["command"][:6000], offline.command[:6000])  # as sent, from pitch/moment
    assert ran.dtype.names == ("t", "theta", "q", "moment", "theta_measured", "q_measured", "command")
    analyzed = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "analyze", str(log), "--out",
                               str(tmp_path / "a"), "--no-plots"], capture_output=True, text=True, timeout=120,
                              cwd=tmp_path)
    assert analyzed.returncode == 0, analyzed.stderr
    assert "θ, q from /pitch/truth (the true state); /pitch/state (measured) in theta_measured" in analyzed.stdout
    assert "recorded commands differ" not in analyzed.stdout + analyzed.stderr  # the law checked on the measurement
    series = np.genfromtxt(tmp_path / "a" / "series.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(series["theta"], offline.theta)
    np.testing.assert_array_equal(series["q_measured"], offline.q_measured)
    np.testing.assert_array_equal(series["command"][:6000], offline.command[:6000])


def test_a_plant_started_with_an_ideal_sensor_refuses_turning_it_on_live(processes, ros):
    """A real plant process on pd.yaml publishes no pitch/truth, so ``ros2 param set /plant
    sensor.q_noise 0.05`` would make pitch/state a measurement that the recorder and analyze take
    for the truth: it is refused in the plant's one format and nothing changes. A plant started
    with the sensor on changes its live noises (to 0 and back) and keeps publishing the truth."""
    from test_nodes import PD, Probe, _step_once

    probe = Probe(ros, name="test_controller", command=True)
    try:
        plant = processes.node("plant", params_file=PD, params={"duration": 0.0, "input.type": "none",
                                                                "command_timeout": 60.0})
        assert probe.spin_until(lambda: len(probe.states) >= 1), plant.log_path.read_text()
        result = probe.set_parameter("sensor.q_noise", 0.05)
        assert not result.successful
        assert result.reason == ("sensor.q_noise=0.05 is invalid: the plant started with an ideal sensor and publishes "
                                 "no pitch/truth; set sensor.* at start-up (e.g. --ros-args -p sensor.q_noise:=0.05)")
        assert probe.get_parameter("sensor.q_noise") == 0.0
        assert probe.node.count_publishers("/pitch/truth") == 0
        assert probe.set_parameter("sensor.q_noise", 0.0).successful  # staying ideal is no change
        _step_once(probe, 0.0)  # the plant steps on
        processes.stop(plant)
        assert "Traceback" not in plant.log_path.read_text()

        probe.states.clear()
        noisy = processes.node("plant", params_file=PD, name="noisy_plant",
                               params={"duration": 0.0, "input.type": "none", "command_timeout": 60.0,
                                       "sensor.q_noise": 0.01})
        assert probe.spin_until(lambda: len(probe.states) >= 1 and probe.node.count_publishers("/pitch/truth") == 1), \
            noisy.log_path.read_text()
        for value in (0.05, 0.0, 0.02):  # live: stronger, off (the truth still published), on again
            result = probe.set_parameter("sensor.q_noise", value)
            assert result.successful, result.reason
            assert probe.get_parameter("sensor.q_noise") == value
            _step_once(probe, 0.0)
        assert probe.node.count_publishers("/pitch/truth") == 1
    finally:
        probe.close()


def test_the_nodes_stability_check_has_the_delays_and_the_lag(processes, ros):
    """The nodes' destabilising-change check is delayed_loop's one stability test of the sampled
    loop with the plant's sensor and actuator delays and lag (each node learns the other's values
    from pitch/parameters). Real plant and pd_controller processes, the plant held before its
    first step. With the study's PD (Kp = 4, Kd = 1; delay margin 329 steps at Δt = 1 ms) a plant
    started with actuator.delay_steps:=400 makes both nodes warn at start-up with the spectral
    radius and the margin (the delays are start-up parameters: a live change of one is refused as
    such). Against a plant with 300 steps, pd_controller refuses kp 6 (margin 231) and the plant
    refuses dt 0.0012 (300 steps = 0.36 s > 0.329 s) and the lag τ = 0.05 s (margin 281), each in
    the one refusal format; τ = 0.02 s keeps the loop stable and is accepted."""
    from conftest import wait_for
    from test_nodes import PD, Probe

    from pitch_sim.core.delayed_loop import instability

    held = {"duration": 0.0, "state_subscribers": 5, "start_timeout": ".inf"}  # (never steps)
    plant_of = {"inertia": 1.0, "damping": 0.5, "stiffness": 2.0, "dt": 0.001}
    study = {"kp": 4.0, "kd": 1.0}
    probe = Probe(ros, name="stability_probe")
    controller = processes.node("pd_controller", params_file=PD)
    try:
        late = processes.node("plant", params_file=PD, name="plant_400", params={**held, "actuator.delay_steps": 400})
        why = instability({**plant_of, "actuator.delay_steps": 400}, study)
        assert why.endswith("actuator delay 400 steps; the total delay 400 steps ≥ this loop's delay margin 329 "
                            "steps (0.329 s)") and "spectral radius of the sampled loop 1.00015 ≥ 1" in why, why
        assert wait_for(lambda: f"with pd_controller's gains {why}" in late.log_path.read_text(), timeout=60), \
            late.log_path.read_text()
        assert wait_for(lambda: f"with the plant's parameters {why}" in controller.log_path.read_text(), timeout=60), \
            controller.log_path.read_text()
        refused = probe.set_parameter("actuator.delay_steps", 0)
        assert refused.reason == ("actuator.delay_steps=0 is invalid: actuator.delay_steps is a start-up parameter "
                                  "(read-only while the node runs); restart the node with -p actuator.delay_steps:=0")
        processes.stop(late)

        plant = processes.node("plant", params_file=PD, name="plant_300", params={**held, "actuator.delay_steps": 300})
        delayed = {**plant_of, "actuator.delay_steps": 300}
        assert instability(delayed, study) is None

        def refusal(name, value, back, node="plant"):
            """The refusal of ``name`` := ``value`` once the node knows this plant's or pd_controller's
            values (until then the change is accepted, and set back, or judged with the first plant's)."""
            def attempt():
                result = probe.set_parameter(name, value, node=node)
                if result.successful:
                    assert probe.set_parameter(name, back, node=node).successful
                    return None
                return None if "actuator delay 400 steps" in result.reason else result
            return wait_for(attempt, timeout=60, period=0.5)

        gains = refusal("kp", 6.0, 4.0, node="pd_controller")
        assert gains is not None, "kp 6 accepted against a plant with 300 steps of actuator delay"
        assert gains.reason == (f"kp=6.0 is invalid: {instability(delayed, {**study, 'kp': 6.0})} "
                                "(set allow_unstable:=true to allow it)")
        assert "the total delay 300 steps ≥ this loop's delay margin 231 steps (0.231 s)" in gains.reason
        step = refusal("dt", 0.0012, 0.001)
        assert step is not None, "dt 0.0012 accepted with 300 steps of actuator delay"
        assert step.reason == (f"dt=0.0012 is invalid: {instability({**delayed, 'dt': 0.0012}, study)} "
                               "(set allow_unstable:=true to allow it)")
        lag = probe.set_parameter("actuator.time_constant", 0.05)
        assert lag.reason == (f"actuator.time_constant=0.05 is invalid: "
                              f"{instability({**delayed, 'actuator.time_constant': 0.05}, study)} "
                              "(set allow_unstable:=true to allow it)")
        assert "actuator lag τ=0.05 s; the total delay 300 steps ≥ this loop's delay margin 281 steps" in lag.reason
        assert probe.set_parameter("actuator.time_constant", 0.02).successful  # (ρ = 0.99998: stable)
        assert probe.get_parameter("dt") == 0.001 and probe.get_parameter("actuator.time_constant") == 0.02
    finally:
        probe.close()
    text = controller.log_path.read_text() + plant.log_path.read_text()
    assert "parameter change refused: kp=6.0 is invalid: the closed loop would be unstable" in text
    assert "parameter change refused: dt=0.0012 is invalid: the closed loop would be unstable" in text
    assert "Traceback" not in text


def without_truth(log, path):
    """A copy of ``log`` without its /pitch/truth channel (as a recorder told to leave it out writes
    it), every other message and metadata record kept: written with the mcap library."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    with open(log, "rb") as src, open(path, "wb") as dst:
        reader = make_reader(src)
        header = reader.get_header()
        writer = Writer(dst, compression=CompressionType.ZSTD)
        writer.start(profile=header.profile, library="test")
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        schemas, channels = {}, {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic == "/pitch/truth":
                continue
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                               schemas[schema.id], channel.metadata)
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time,
                               message.sequence)
        writer.finish()
    return path


def test_a_log_of_measurements_only_says_analyze_and_identify_judge_the_measurement(tmp_path, tmp_path_factory):
    """pd_noisy recorded without /pitch/truth: analyze reads the measured state (as before) and says in
    one line that it judges the measurement, why that biases the metrics; identify fits the
    measurement and says the sensor's bias, walk and delay bias the estimate beyond its intervals.
    The scenario's plant is checked on the measurement to within what the sensor's noise, rounding
    and bias explain (and the PD law on the measured state the controller saw), so θ_final is the
    model's, not the last noisy sample with 'another plant flew this run'; under a scenario whose
    k is 5 instead of 2 that check fails and says by how much beyond the sensor's tolerance."""
    log = without_truth(recorded_run(tmp_path_factory, "pd_noisy").log, tmp_path / "measured.mcap")
    offline = simulate_scenario(Scenario.from_yaml(config_path("pd_noisy")))
    analyzed = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "analyze", str(log), "--out", str(tmp_path / "a"),
                               "--no-plots"], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert analyzed.returncode == 0, analyzed.stderr
    notes = [line.strip() for line in analyzed.stdout.splitlines() if "the measured state" in line]
    assert notes == [
        "θ, q from /pitch/state, the measured state: the log has no /pitch/truth though the scenario's sensor model "
        "is on (sensor.delay_steps=2, sensor.q_bias=0.0087, sensor.q_bias_walk=3.8785e-05, sensor.q_noise=0.0107, "
        "sensor.quantization=0.00107, sensor.theta_noise=0.002), so the metrics judge the measurement, not the "
        "truth: the noise and rounding on θ lift the peak and the overshoot and can hold θ outside the settling "
        "band; the sensor's delay shifts every time by 0.002 s (2 steps)"], analyzed.stdout
    series = np.genfromtxt(tmp_path / "a" / "series.csv", delimiter=",", names=True)
    np.testing.assert_array_equal(series["theta"], offline.theta_measured)  # what it judged: the measurement
    assert "another plant" not in analyzed.stdout and "another controller" not in analyzed.stdout, analyzed.stdout
    judged = json.loads((tmp_path / "a" / "metrics.json").read_text())["metrics"]
    model, _ = model_final_value(Scenario.from_yaml(config_path("pd_noisy")))
    assert judged["final_value_source"] == "model" and judged["y_final"] == model.value, judged
    stiffer = tmp_path / "stiffer.yaml"
    stiffer.write_text(config_path("pd_noisy").read_text().replace("stiffness: 2.0", "stiffness: 5.0"))
    other = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "analyze", str(log), "--scenario", str(stiffer),
                            "--out", str(tmp_path / "k5"), "--no-plots"], capture_output=True, text=True, timeout=120,
                           cwd=tmp_path)
    assert other.returncode == 0, other.stderr
    note = json.loads((tmp_path / "k5" / "metrics.json").read_text())["metrics"]
    assert note["final_value_source"] != "model", note
    assert note["final_value_note"].startswith(
        "the scenario's plant (I=1, c=0.5, k=5, Δt=0.001 s) does not reproduce the measured states: predicted "), note
    assert ("times the most the scenario's sensor noise, rounding and bias explain (" in note["final_value_note"]
            and "false-alarm probability 1e-09); another plant flew this run" in note["final_value_note"]), note
    identified = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "identify", str(log)], capture_output=True,
                                text=True, timeout=120, cwd=tmp_path)
    assert identified.returncode == 0, identified.stderr
    assert ("  fitted on the measured state (the log has no pitch/truth; the scenario's sensor model is on: "
            "sensor.delay_steps=2, sensor.q_bias=0.0087, sensor.q_bias_walk=3.8785e-05, sensor.q_noise=0.0107, "
            "sensor.quantization=0.00107, sensor.theta_noise=0.002): white noise in θ and q does not bias this "
            "output-error fit (the recorded moment is exact); sensor.q_bias, sensor.q_bias_walk, "
            "sensor.delay_steps are not in its model and bias the estimate: the intervals below do not include "
            "that bias (record pitch/truth for an unbiased fit)") in identified.stdout.splitlines(), identified.stdout
    whole = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "analyze", str(recorded_run(tmp_path_factory,
                            "pd_noisy").log), "--out", str(tmp_path / "b"), "--no-plots"], capture_output=True,
                           text=True, timeout=120, cwd=tmp_path)
    assert whole.returncode == 0 and "the measured state:" not in whole.stdout, whole.stdout  # the truth: no such note


def test_the_measured_fit_note_names_what_biases_the_estimate():
    from pitch_sim.analysis.recorded_series import measured_fit_note

    white = measured_fit_note({"sensor.q_noise": 0.01})
    assert white.endswith("white noise in θ and q does not bias this output-error fit (the recorded moment is "
                          "exact); the intervals below include it")
    assert "sensor.q_bias is not in its model and biases the estimate" in measured_fit_note({"sensor.q_bias": 0.01})


@pytest.mark.parametrize("name", ["pd", "pd_noisy"])
def test_the_runs_trajectory_csv_ends_with_the_moment_simulate_writes(name, tmp_path_factory):
    """The last row's moment is u_N, the one the step after the last state would apply (README's
    sampling convention), in ``pitch-sim run``'s trajectory.csv as in ``simulate``'s: a lockstep run
    that equals the engine in every state and command has the engine's u_N (it held u_{N−1})."""
    done = recorded_run(tmp_path_factory, name)
    ran = np.genfromtxt(done.out / "trajectory.csv", delimiter=",", names=True)
    offline = simulate_scenario(Scenario.from_yaml(config_path(name)))
    np.testing.assert_array_equal(ran["moment"], offline.moment)
    assert ran["moment"][-1] != ran["moment"][-2]
