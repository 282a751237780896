"""The plant node's ROS-free parts: the simulation (state, time, step) and the command gate."""

import math

import numpy as np
import pytest

from pitch_sim.base.validation import ParameterError
from pitch_sim.core import parameters
from pitch_sim.core.inputs import Step
from pitch_sim.core.model import PitchPlant
from pitch_sim.sim.command_gate import CommandGate
from pitch_sim.sim.engine import simulate
from pitch_sim.sim.plant import PlantSimulation


def plant_values(**changes):
    return {**parameters.defaults(parameters.PLANT), **changes}


def test_simulation_steps_like_the_engine_open_loop():
    values = plant_values(**{"input.type": "step", "input.time": 0.5, "duration": 2.0, "theta0": 0.1})
    sim = PlantSimulation(values)
    theta = [sim.theta]
    while not sim.finished:
        sim.step(0.0)
        theta.append(sim.theta)
    run = simulate(PitchPlant(1.0, 0.5, 2.0), Step(0.5, 1.0), None, theta0=0.1, dt=0.001, duration=2.0)
    assert sim.n == sim.end == 2000 and sim.t == pytest.approx(2.0, abs=1e-12)
    assert theta == run.theta.tolist()  # bit for bit
    assert sim.last_moment == 1.0


def test_simulation_dt_change_keeps_time_and_invalid_change_keeps_everything():
    values = plant_values(duration=1.0)
    sim = PlantSimulation(values)
    for _ in range(100):
        sim.step(0.0)
    sim.configure({**values, "dt": 0.002}, {"dt"})
    assert sim.t == pytest.approx(0.1) and sim.end == 100 + 450
    sim.step(0.0)
    assert sim.t == pytest.approx(0.102)
    before = (sim.stepper, sim.values)
    with pytest.raises(ParameterError, match="dt"):
        sim.configure({**sim.values, "stiffness": 1e6, "dt": 0.01}, {"stiffness", "dt"})
    assert (sim.stepper, sim.values) == before
    with pytest.raises(ParameterError, match="inertia"):
        sim.configure({**sim.values, "inertia": -1.0}, {"inertia"})
    sim.reset()
    assert (sim.n, sim.t, sim.theta, sim.last_moment) == (0, 0.0, 0.0, 0.0)


def test_simulation_control_instants():
    sim = PlantSimulation(plant_values(control_period=4))
    instants = []
    for _ in range(9):
        instants.append(sim.control_instant())
        sim.step(0.0)
    assert instants == [True, False, False, False, True, False, False, False, True]


def gate(**changes):
    return CommandGate(plant_values(**changes))


def test_gate_refuses_non_finite_and_over_limit_with_the_policy_moment():
    g = gate(moment_limit=2.0)
    assert g.check(1.5) == (1.5, True, None)
    g.use(1.5)
    moment, valid, problem = g.check(math.nan)
    assert (moment, valid) == (1.5, False) and "not finite" in problem  # hold: last command used
    moment, valid, problem = g.check(-3.0)
    assert (moment, valid) == (1.5, False) and "moment_limit 2.0" in problem
    g.use(moment, valid)
    assert (g.counts["rejected"], g.counts["over_limit"], g.last_command) == (2, 1, 1.5)
    g = gate(moment_limit=2.0, limit_policy="clamp", timeout_policy="zero")
    assert g.check(-3.0) == (-2.0, True, None)
    g.use(-2.0)
    assert g.last_command == -2.0
    assert g.check(math.inf)[0] == 0.0  # zero policy
    assert g.timeout() == 0.0 and g.counts["timeouts"] == 1


def test_latency_percentiles_within_one_percent_in_constant_memory():
    from pitch_sim.nodes.plant_diagnostics import LatencyStats

    rng = np.random.default_rng(1)
    samples = rng.lognormal(np.log(4e-4), 0.6, 200_000)
    stats = LatencyStats()
    size = len(stats._counts)
    for x in samples:
        stats.record(float(x))
    p50, p99 = stats.percentiles()
    assert p50 == pytest.approx(np.percentile(samples, 50), rel=0.01)
    assert p99 == pytest.approx(np.percentile(samples, 99), rel=0.01)
    assert len(stats._counts) == size and stats.count == samples.size


def test_a_refused_physics_change_names_the_parameter_that_changed_not_dt():
    values = plant_values(dt=0.01)
    sim = PlantSimulation(values)
    with pytest.raises(ParameterError) as refused:
        sim.configure({**values, "stiffness": 1e6}, {"stiffness"})
    assert refused.value.name == "stiffness"
    assert str(refused.value).startswith("stiffness=1000000.0 is invalid: with dt=0.01 s (unchanged) it makes "
                                         "RK4 unstable: dt must be <= 0.00282896 s")
    assert sim.stepper.plant.stiffness == 2.0  # nothing changed
    with pytest.raises(ParameterError, match=r"^dt=0\.01 is invalid"):
        sim.configure({**values, "stiffness": 1e6}, {"stiffness", "dt"})


def test_numbers_sent_as_yaml_strings_are_refused_with_the_spelling_that_works():
    from pitch_sim.nodes.ros_params import coerce, descriptor

    table = {p.name: p for p in parameters.PLANT}
    with pytest.raises(ParameterError) as refused:
        coerce(table["stiffness"], "1e6")
    assert str(refused.value) == ("stiffness='1e6' is invalid: must be a number, not the string '1e6' "
                                  "(YAML 1.1 reads that as text: write 1000000.0)")
    with pytest.raises(ParameterError, match=r"write 1\.0e-07\)$"):
        coerce(table["dt"], "1e-7")
    with pytest.raises(ParameterError, match=r"write \.nan\)$"):
        coerce(table["inertia"], "nan")
    # ros2 param set /plant actuator.rate_limit inf: ros2cli reads its value with yaml.safe_load, where
    # 'inf' is the string 'inf' (YAML 1.1 spells infinity .inf), so the plant gets a string for a double
    with pytest.raises(ParameterError) as refused:
        coerce(table["actuator.rate_limit"], "inf")
    assert str(refused.value) == ("actuator.rate_limit='inf' is invalid: must be a number, not the string 'inf' "
                                  "(YAML 1.1 reads that as text: write .inf)")
    assert coerce(table["actuator.rate_limit"], float("inf")) == float("inf")  # what '.inf' arrives as
    recorder = {p.name: p for p in parameters.RECORDER}
    assert descriptor(recorder["compression"]).additional_constraints == "one of: zstd, lz4, none"
    assert descriptor(recorder["if_exists"]).additional_constraints == "one of: error, suffix"


@pytest.mark.parametrize("factor, mode", [(1e-14, "lockstep"), (1e-6, "realtime")])
def test_a_pace_whose_step_takes_longer_than_the_rule_is_refused_before_start(factor, mode, capsys):
    """Issue 17 audit 8: --real-time-factor 1e-14 (in [0, 1e6]) gave the plant a 1e20 ns timer
    (an rclpy TypeError traceback), 1e-6 in realtime a 'stalled' loop after 30 s. The plant's rule
    (parameters.check_pacing) refuses it at start-up and live, and pitch-sim run up front."""
    from pitch_sim.cli import main

    with pytest.raises(ParameterError, match=r"real_time_factor=1e-(14|06) is invalid: with dt=0.001 s makes a step "
                                             r"take 1e\+(11|03) s of wall time; a step's wall time dt / factor must "
                                             r"be at most 10 s \(a factor ≥ 0.0001, or 0: as fast as possible\)"):
        PlantSimulation(plant_values(real_time_factor=factor, mode=mode))
    sim = PlantSimulation(plant_values(real_time_factor=1e-4))  # 10 s a step: the limit
    with pytest.raises(ParameterError, match="real_time_factor=1e-05 is invalid"):
        sim.configure(plant_values(real_time_factor=1e-5), {"real_time_factor"})
    with pytest.raises(ParameterError, match="real_time_factor=0.0001 is invalid: with dt=0.01 s"):
        sim.configure(plant_values(real_time_factor=1e-4, dt=0.01), {"dt"})
    assert sim.dt == 0.001 and sim.values["real_time_factor"] == 1e-4
    assert main(["run", "pd", "--real-time-factor", str(factor), "--mode", mode, "--no-record"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"pitch-sim run: error: --real-time-factor={factor!r} is "
                                                         "invalid: with dt=0.001 s makes a step take"), err


@pytest.mark.parametrize("value", ["!!str 4", "!!float 4", "!!int 4"])
def test_an_explicit_tag_is_refused_by_pitch_sim_and_the_nodes_with_its_line(value, tmp_path, capsys):
    """Issue 17 audit 10: ``kp: !!str 4`` was Kp = 4 for simulate and run, the text '4' for the
    pd_controller node (rcl). Every explicit tag is refused, with its line, by pitch-sim and by
    the plant and pd_controller nodes reading the same file (nodes.ros_params.check_params_files)."""
    import subprocess
    import sys

    from conftest import ros_environment

    from pitch_sim.cli import main

    path = tmp_path / "tagged.yaml"
    path.write_text("/**/plant:\n  ros__parameters:\n    dt: 0.001\n    duration: 6.0\n"
                    f"/**/pd_controller:\n  ros__parameters:\n    kp: {value}\n")
    line = (f"scenario='{path}' is invalid: line 7, column 9: the explicit tag '{value.split()[0]}' may not be "
            "used in a params file")
    assert main(["simulate", str(path), "--no-plots", "--out", str(tmp_path / "o")]) == 2
    assert line in capsys.readouterr().err
    if value != "!!str 4":
        return  # (the nodes: once)
    for node in ("pd_controller", "plant"):
        done = subprocess.run([sys.executable, "-m", f"pitch_sim.nodes.{node}", "--ros-args", "--params-file", str(path)],
                              capture_output=True, text=True, env=ros_environment(), timeout=60)
        err = done.stderr.strip()
        assert done.returncode == 2 and len(err.splitlines()) == 1 and err.startswith(f"{node}: error: {line}"), err
