"""One final value everywhere, through the real ROS nodes: for every shipped scenario,
``pitch-sim simulate``, ``pitch-sim run`` (plant + controller + recorder over DDS: one process
each for pd and step_c0.5, composed in one process for the others), ``pitch-sim analyze`` of
the recorded log and ``pitch-sim study`` report the same θ_final, overshoot, peak time and
settling; an external nonlinear controller's recorded run gets an estimated θ_final."""

import json
import subprocess
import sys

import pytest
import yaml
from conftest import recorded_run, ros_environment, wait_for
from test_nodes import EXTERNAL_CONTROLLER, SaturatingLaw

from pitch_sim.base.resources import config_path, shipped_scenarios
from pitch_sim.cli import main
from pitch_sim.core.scenario import Scenario

pytest.importorskip("rclpy")

SCENARIOS = list(shipped_scenarios())
KEYS = ("overshoot", "peak_time", "settling_time")


@pytest.fixture(scope="module")
def study(quick_study):
    return quick_study[2]["studies"]


def study_entries(study, name):
    """{label: metrics} of every place the study reports scenario ``name``."""
    entries = {"study scenarios": study["scenarios"]["metrics"]["cases"][name]["metrics"]}
    for label, case in study["step-vs-pd"]["metrics"]["cases"].items():
        if case["scenario"] == name:
            entries[f"study step-vs-pd {label}"] = case["metrics_window"]
    sc = Scenario.from_yaml(config_path(name))
    if sc.controller is None and name.startswith("step_c"):
        for label, case in study["damping"]["metrics"]["cases"].items():
            if case["damping"] == sc.plant.damping:
                entries[f"study damping {label}"] = case["metrics_window"]
    return entries


def same(a, b, tol=1e-9):
    if a is None or b is None:
        return a is b
    return abs(a - b) <= tol


@pytest.mark.parametrize("name", [pytest.param(name, marks=pytest.mark.long(20)) if name == "pd" else name
                                  for name in SCENARIOS])  # (pd: the first to need the study)
def test_every_command_reports_the_same_metrics(name, study, tmp_path, tmp_path_factory):
    assert main(["simulate", name, "--no-plots", "--out", str(tmp_path / "simulate")]) == 0
    done = recorded_run(tmp_path_factory, name)  # pitch-sim run NAME --record LOG --out DIR
    assert main(["analyze", str(done.log), "--no-plots", "--out", str(tmp_path / "analyze")]) == 0
    reported = {cmd: json.loads((folder / "metrics.json").read_text())["metrics"]
                for cmd, folder in (("simulate", tmp_path / "simulate"), ("run", done.out),
                                    ("analyze", tmp_path / "analyze"))}
    reported.update(study_entries(study, name))
    assert len(reported) >= 4
    base = reported["simulate"]
    assert base["final_value_source"] == "model"
    for where, m in reported.items():
        assert m["final_value_source"] == "model", where
        assert same(m["y_final"], base["y_final"], 1e-12), where
        assert m["settled"] == base["settled"], where
        for key in KEYS:
            assert same(m[key], base[key]), (where, key, m[key], base[key])
    if name == "pd":
        assert base["y_final"] == pytest.approx(1 / 6, rel=1e-14)
        assert base["overshoot"] == pytest.approx(36.4498, abs=1e-4)
        row = next(line for line in done.stdout.splitlines() if line.startswith("pd (ros)"))
        assert "0.16667" in row and "model" in row and "36.45" in row
    if name == "step_c2":
        assert base["settled"] is False and base["settling_time"] is None


@pytest.mark.parametrize("args", [["step_c0.5", "--input", "doublet"], ["pd_track", "--theta-ref", "0"]])
def test_run_and_analyze_of_a_response_without_a_step(args, tmp_path):
    """A doublet returns to θ_final = θ(t_step); regulation at θ0 = θ_ref = 0 never moves: no crash.
    (Composed: the subject is the response, not the layout; a third of the CPU.)"""
    log = tmp_path / "nostep.mcap"
    done = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "run", *args, "--record", str(log),
                           "--out", str(tmp_path / "run"), "--no-plots", "--composed"],
                          capture_output=True, text=True, env=ros_environment(), timeout=240, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "no step" in done.stdout and "Traceback" not in done.stderr
    assert main(["analyze", str(log), "--out", str(tmp_path / "analyze")]) == 0
    for cmd in ("run", "analyze"):
        m = json.loads((tmp_path / cmd / "metrics.json").read_text())["metrics"]
        assert m["step"] is False and m["overshoot"] is None and m["y_final"] == 0.0, cmd


def test_external_nonlinear_controller_log_gets_an_estimated_final_value(processes, tmp_path):
    from pitch_sim.runs.plan import node_command, recorder_params
    from pitch_sim.sim.engine import simulate

    data = yaml.safe_load(config_path("pd").read_text())
    del data["/**/pd_controller"]  # the plant waits for command_publishers = 1 (default): an external loop
    data["/**/plant"]["ros__parameters"]["duration"] = 4.0
    params = tmp_path / "external.yaml"
    params.write_text(yaml.safe_dump(data))
    script = tmp_path / "saturating_controller.py"  # u = −6·tanh(3θ) − 2q
    script.write_text(EXTERNAL_CONTROLLER)
    log = tmp_path / "external.mcap"

    plant = processes.node("plant", params_file=params, params={"state_subscribers": 2, "qos_depth": 5000})
    processes.start([sys.executable, str(script)], name="external")
    recorder = processes.start(node_command("recorder", params, recorder_params(log, params)), name="recorder")
    assert wait_for(lambda: "finished at t=4" in plant.log_path.read_text(), timeout=120), plant.log_path.read_text()
    assert processes.stop(recorder) == 0, recorder.log_path.read_text()

    sc = Scenario.from_yaml(params)
    truth = float(simulate(sc.plant, sc.inputs, SaturatingLaw(), 0.0, 0.0, sc.dt, 120.0).theta[-1])
    assert main(["analyze", str(log), "--no-plots", "--out", str(tmp_path / "a")]) == 0
    summary = json.loads((tmp_path / "a" / "metrics.json").read_text())
    m = summary["metrics"]
    assert summary["samples"] == 4001 and summary["t_end"] == 4.0
    assert m["final_value_source"] == "estimated" and "external controller" in m["final_value_note"]
    assert m["y_final"] == pytest.approx(truth, rel=0.01)
    assert m["final_value_uncertainty"] < 0.005 * truth
    # the last sample is 3 % away from the long-run value: the estimate is what makes it right
    from pitch_sim.analysis.recorded_run import load_run
    assert abs(load_run(log).theta[-1] - truth) > 0.02 * truth

    # The same log analysed under the PD scenario file: its commands are not the PD law's.
    assert main(["analyze", str(log), "--scenario", "pd", "--no-plots", "--out", str(tmp_path / "b")]) == 0
    m_pd = json.loads((tmp_path / "b" / "metrics.json").read_text())["metrics"]
    assert m_pd["final_value_source"] == "estimated"
    assert "differ from the scenario's PD law" in m_pd["final_value_note"]
    assert m_pd["y_final"] == pytest.approx(truth, rel=0.01)
