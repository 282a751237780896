"""Faults the loop survives on one host, real processes: the plant restarted under a running
controller and recorder, and a burst of foreign publishers on pitch/moment while the
legitimate controller commands on its own input (command_inputs, allowed_controllers).
(The controller killed and restarted: test_nodes; link cuts and loss: test_network.)"""

import signal
import sys
import time

import numpy as np
import pytest
import yaml
from conftest import wait_for
from loop_checks import assert_in_phase, recorded
from test_nodes import Probe

from pitch_sim.analysis.recorded_run import load_run
from pitch_sim.core.scenario import Scenario
from pitch_sim.runs.plan import node_command, recorder_params
from pitch_sim.sim.engine import simulate_scenario

#: ``python - N SECONDS TOPIC``: N nodes intruder_0.. in one process, each publishing 100 N·m
#: on TOPIC every millisecond for SECONDS.
INTRUDERS = r'''
import sys, time, rclpy
from std_msgs.msg import Float64
from pitch_sim.nodes import topics
n, seconds, topic = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
period = float(sys.argv[4]) if len(sys.argv) > 4 else 0.001
rclpy.init()
nodes = [rclpy.create_node(f"intruder_{i}") for i in range(n)]
pubs = [node.create_publisher(Float64, topic, topics.qos()) for node in nodes]
end = time.monotonic() + seconds
while time.monotonic() < end:
    for pub in pubs:
        pub.publish(Float64(data=100.0))
    time.sleep(period)
'''


def scenario_file(tmp_path, duration, **plant):
    values = {"inertia": 1.0, "damping": 0.5, "stiffness": 2.0, "dt": 0.001, "duration": duration,
              "theta0": 0.2, "input": {"type": "step", "time": 0.1, "magnitude": 1.0}, **plant}
    path = tmp_path / "faults.yaml"
    path.write_text(yaml.safe_dump({"plant": {"ros__parameters": values},
                                    "pd_controller": {"ros__parameters": {"kp": 4.0, "kd": 1.0}}}))
    return path


@pytest.mark.parametrize("stop", [signal.SIGINT, signal.SIGKILL], ids=["stopped", "killed"])
def test_plant_restarted_under_a_running_controller_and_recorder(processes, ros, tmp_path, stop):
    """Stop (SIGINT) or kill (SIGKILL) the plant mid-run and start a new one: the controller
    (law reset on the stamp going back) and the recorder (same file) carry on. The new run
    has every state; after a clean stop it is exact. After a kill, Fast DDS's shared-memory
    transport may hold the controller's next commands back (the dead reader's buffers): the new
    plant then publishes its first state again (each copy logged with the same stamp), the
    held-back answer is stale, and every step answers its own state."""
    scenario = scenario_file(tmp_path, 0.8, real_time_factor=1.0, state_subscribers=2, qos_depth=100000)
    out = tmp_path / "restart.mcap"
    processes.node("pd_controller", params_file=scenario)
    recorder = processes.start(node_command(
        "recorder", scenario, recorder_params(out, scenario)), name="recorder")
    probe = Probe(ros, name="restart_observer")
    try:
        first = processes.node("plant", params_file=scenario, name="plant_1", params={"state_subscribers": 3})
        # about 300 of 800 steps (paced at real time) seen by an observer, then stop or kill it
        assert probe.spin_until(lambda: len(probe.states) >= 300, timeout=60), first.log_path.read_text()
    finally:
        probe.close()
    processes.stop(first, stop)
    second = processes.node("plant", params_file=scenario, name="plant_2")
    assert wait_for(lambda: "finished at" in second.log_path.read_text(), timeout=30), second.log_path.read_text()
    time.sleep(0.5)
    processes.stop(recorder)
    assert [p.name for p in tmp_path.glob("*.mcap")] == ["restart.mcap"], "one log, never a second or an overwrite"
    t, theta, q, effort, diagnostics = recorded(out)
    restart = np.flatnonzero(np.diff(t) < 0)
    assert restart.size == 1  # one gap: the stamps go back where the new plant began
    k = restart[0] + 1
    assert diagnostics["copies in log"] >= int(diagnostics["states_resent"])  # the new run's re-sent first state
    assert 50 < k < 800 and t.size - k == 801  # part of the first run, then every state of the new one
    offline = simulate_scenario(Scenario.from_yaml(scenario))
    np.testing.assert_array_equal(theta[:k], offline.theta[:k])  # the first run up to its last state
    timeouts = int(diagnostics["command_timeouts"])
    assert int(diagnostics["commands_stale"]) == timeouts
    assert assert_in_phase(t[k:], theta[k:], q[k:], effort[k:], 4.0, 1.0, 0.1) == timeouts
    run = load_run(out)  # analyze reads the last run and says so
    assert run.t.size == 801 and any("2 runs in the log" in note for note in run.notes), run.notes
    np.testing.assert_array_equal(run.theta, theta[k:])
    if stop == signal.SIGINT:
        assert timeouts == 0
        np.testing.assert_array_equal(theta[k:], offline.theta)  # the new run: exact
        np.testing.assert_array_equal(q[k:], offline.q)
        np.testing.assert_array_equal(effort[k + 1:], offline.moment[:-1])


@pytest.mark.parametrize("allowed", ["[pd_controller]", "['']"], ids=["allowed_controllers", "any"])
def test_foreign_publishers_on_pitch_moment_do_not_disturb_the_controller_on_its_input(
        processes, ros, tmp_path, allowed):
    """The PD commands on pitch/input/pd (highest priority); pitch/moment stays an input of
    lower priority. Five foreign nodes flood pitch/moment mid-run: with allowed_controllers set
    the input is blocked (named in /diagnostics, its commands counted as blocked), else its
    commands are overridden; either way the run is exact and no step times out."""
    scenario = scenario_file(tmp_path, 4.0, real_time_factor=1.0)
    processes.node("pd_controller", "-r", "pitch/moment:=pitch/input/pd", params_file=scenario)
    probe = Probe(ros, name="observer")
    try:
        processes.node("plant", params_file=scenario, params={
            "command_inputs": "[pitch/input/pd,pitch/moment]", "allowed_controllers": allowed,
            "state_subscribers": 2, "qos_depth": 10000})
        assert probe.spin_until(lambda: len(probe.states) > 300, timeout=30)
        script = tmp_path / "intruders.py"
        script.write_text(INTRUDERS)
        # five nodes, 200 commands/s each: as many foreign commands as the loop's own, all the run long
        processes.start([sys.executable, str(script), "5", "8", "pitch/moment", "0.005"], name="intruders")
        assert probe.spin_until(lambda: probe.node.count_publishers("/pitch/moment") == 5, timeout=20)
        # (the burst lasts past the run: the intruders are stopped at teardown)
        seen = set()
        assert probe.spin_until(lambda: seen.add(probe.diagnostics.get("blocked_publishers", ""))
                                or len(probe.states) == 4001, timeout=30)
        assert int(probe.states[-1][0]) == 4, "the burst must overlap the run"
        probe.spin_until(lambda: probe.diagnostics.get("mode") == "finished", timeout=10)
        d = probe.diagnostics
        assert (d["command_timeouts"], d["commands_stale"], d["steps"]) == ("0", "0", "4000"), d
        offline = simulate_scenario(Scenario.from_yaml(scenario))
        np.testing.assert_array_equal(np.array([s[1] for s in probe.states]), offline.theta)
        if allowed != "['']":
            assert "pitch/moment: " + ", ".join(f"intruder_{i}" for i in range(5)) in seen
            assert int(d["commands_blocked"]) > 100
        else:
            assert int(d["commands_overridden"]) > 100 and seen == {""}
    finally:
        probe.close()
