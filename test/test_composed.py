"""The composed layout (plant, controller, recorder as nodes of one process) and multi-rate
control through the real nodes: same names, parameters and topics, same trajectory."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import DOMAIN_ID, wait_for
from test_nodes import PD, Probe, offline, received

from pitch_sim.commands.run import SELF_CHECK

ROOT = Path(__file__).resolve().parent.parent


def composed(processes, *options, params=None, name="composed"):
    args = [sys.executable, "-m", "pitch_sim.nodes.composed", *options, "--ros-args", "--params-file", str(PD)]
    for key, value in (params or {}).items():
        args += ["-p", f"{key}:={value}"]
    return processes.start(args, name=name)


def test_composed_executable_keeps_node_names_topics_and_exactness(processes, ros, tmp_path):
    """An outside probe sees /plant, /pd_controller, /recorder, sets a plant parameter, receives
    every state (= offline engine); the in-process recorder's log is complete; exit 0 at the end."""
    from pitch_sim.analysis.recorded_run import load_run

    log = tmp_path / "composed.mcap"
    probe = Probe(ros, name="outside_probe")
    try:
        proc = composed(processes, "--record", str(log), "--outside-subscribers", "1",
                        params={"qos_depth": 7000, "start_timeout": 30.0, "linger": 0.0})
        assert probe.spin_until(lambda: {"plant", "pd_controller", "recorder"} <= set(probe.node.get_node_names()),
                                timeout=30), probe.node.get_node_names()
        assert probe.spin_until(lambda: len(probe.states) >= 6001, timeout=60), (len(probe.states), proc.log_path.read_text())
        assert wait_for(lambda: proc.poll() is not None, timeout=30), "composed must exit after a finite scenario"
        assert proc.returncode == 0, proc.log_path.read_text()
    finally:
        probe.close()
    _, ref = offline()
    t, theta, q, effort = received(probe.states[:6001])
    assert np.max(np.abs(theta - ref.theta)) == 0.0 and np.max(np.abs(q - ref.q)) == 0.0
    run = load_run(log)
    assert run.complete and run.t.size == 6001
    assert np.array_equal(run.theta, ref.theta)
    assert "[recorder] /pitch/state: received 6001, written 6001" in proc.log_path.read_text()


def test_composed_with_an_outside_controller(processes, ros):
    """--no-controller: the plant of the composed process waits for an outside controller."""
    probe = Probe(ros, name="test_controller", command=True)
    try:
        composed(processes, "--no-controller", "--stay-up", params={"duration": 0.0, "input.type": "none",
                                                                   "theta0": 0.2, "state_subscribers": 1})
        assert probe.spin_until(lambda: len(probe.states) >= 1 and probe.command.get_subscription_count() > 0,
                                timeout=30)
        for n in range(5):
            probe.send(-1.0)
            assert probe.spin_until(lambda: len(probe.states) >= n + 2, timeout=10)
        assert [s[3] for s in probe.states[1:6]] == [-1.0] * 5  # effort = the outside command
        assert probe.set_parameter("damping", 1.0).successful
    finally:
        probe.close()


@pytest.mark.parametrize("layout", ["processes", "composed"])
def test_control_period_through_the_nodes_equals_the_engine(layout, tmp_path):
    """control_period 10: the controller answers pitch/sample every 10 steps, the plant holds its
    command; the trajectory equals engine.simulate(control_period=10) exactly."""
    from pitch_sim.core.scenario import Scenario, load_params
    from pitch_sim.runs.loop import run_loop
    from pitch_sim.sim.engine import simulate_scenario

    plant_values, controller_values = load_params(PD)
    scenario = Scenario.from_params({**plant_values, "control_period": 10}, controller_values)
    ref = simulate_scenario(scenario)
    result = run_loop(PD, domain_id=DOMAIN_ID, extra_plant_params={"control_period": 10},
                      composed=layout == "composed")
    assert result.complete, result.logs
    assert np.max(np.abs(result.trajectory.theta - ref.theta)) == 0.0
    assert np.array_equal(result.trajectory.moment[:-1], ref.moment[:-1])
    assert result.diagnostics["commands_unexpected"] == "0", result.diagnostics
    assert result.diagnostics["control_period"] == "10"


def test_pitch_sim_run_composed_prints_the_self_check():
    out = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--composed", "--no-record",
                          "--domain", str(DOMAIN_ID)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "max |θ_ros − θ_offline| = 0 rad over 6001 states" in out.stdout
    assert "steps/s" in out.stdout and "exit codes composed=0" in out.stdout
    check = SELF_CHECK.search(out.stdout)  # the pattern the benchmarks and network tests read it with
    assert (check["deviation"], check["states"], check["steps"], check["timeouts"]) == ("0", "6001", "6000", "0")
