"""Engine: single runs, scenarios from files, batch sweeps equal to single runs."""

import math

import numpy as np
import pytest

from pitch_sim.base.resources import config_path
from pitch_sim.base.validation import ParameterError
from pitch_sim.core.control import PDController
from pitch_sim.core.inputs import Step
from pitch_sim.core.integrator import Stepper
from pitch_sim.core.model import PitchPlant
from pitch_sim.core.scenario import Scenario
from pitch_sim.response.evaluation import evaluate
from pitch_sim.response.metrics import step_metrics
from pitch_sim.sim.engine import simulate, simulate_scenario, sweep


def test_simulate_calls_the_step_function_with_the_documented_convention():
    p = PitchPlant(1.0, 0.5, 2.0)
    law = PDController(4.0, 1.0)
    run = simulate(p, Step(0.002, 1.0), law, 0.1, 0.0, 0.001, 0.005)
    stepper = Stepper(p, 0.001)
    th, q = 0.1, 0.0
    for n in range(5):
        u = PDController(4.0, 1.0).moment(th, q) + (1.0 if n >= 2 else 0.0)
        assert run.moment[n] == u and run.theta[n] == th and run.q[n] == q
        th, q = stepper.step(th, q, u)
    assert run.theta[5] == th and len(run.t) == 6


def test_duration_must_be_whole_steps():
    with pytest.raises(ParameterError, match="duration"):
        simulate(PitchPlant(), dt=0.001, duration=0.0015)
    with pytest.raises(ParameterError, match="duration"):
        simulate(PitchPlant(), dt=0.001, duration=0.0)


def test_study_scenarios_from_config():
    pd = Scenario.from_yaml(config_path("pd"))
    assert (pd.plant.damping, pd.controller.kp, pd.controller.kd, pd.dt, pd.duration) == (0.5, 4.0, 1.0, 0.001, 6.0)
    step = Scenario.from_yaml(config_path("step_c4"))
    assert step.controller is None and step.plant.regime() == "overdamped"
    run = simulate_scenario(Scenario.from_yaml(config_path("step_c0.5")))
    assert evaluate(step, run).y_initial == 0.0


def test_scenario_yaml_round_trip_and_bad_names(tmp_path):
    s = Scenario.from_yaml(config_path("pd"))
    path = tmp_path / "again.yaml"
    path.write_text(s.to_yaml())
    again = Scenario.from_yaml(path)
    assert again.plant == s.plant and again.inputs == s.inputs and again.controller.kd == 1.0
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant:\n  ros__parameters:\n    damping_typo: 1.0\n")
    with pytest.raises(ParameterError, match="plant.damping_typo"):
        Scenario.from_yaml(bad)
    with pytest.raises(ParameterError, match="does not exist"):
        Scenario.from_yaml(tmp_path / "missing.yaml")


def test_sweep_trajectories_equal_single_runs():
    c = np.array([0.2, 0.5, 4.0])
    kp = np.array([[0.0], [4.0]])
    out = sweep(damping=c, kp=kp, kd=1.0 * (kp > 0), inputs=Step(2.0, 1.0), duration=6.0, metrics=False)
    assert out["theta"].shape == (2, 3, 6001)
    for i in range(2):
        for j in range(3):
            law = PDController(kp[i, 0], 1.0 * (kp[i, 0] > 0)) if kp[i, 0] else None
            run = simulate(PitchPlant(1.0, c[j], 2.0), Step(2.0, 1.0), law, duration=6.0)
            np.testing.assert_allclose(out["theta"][i, j], run.theta, atol=1e-13)
            np.testing.assert_allclose(out["moment"][i, j], run.moment, atol=1e-13)


def test_sweep_metrics_equal_single_metrics_in_small_blocks():
    c = np.linspace(0.3, 6.0, 7)
    m = sweep(damping=c, inputs=Step(2.0, 1.0), duration=30.0, final_value="theory", memory=3 * 30001 * 16)
    for j, cj in enumerate(c):
        run = simulate(PitchPlant(1.0, cj, 2.0), Step(2.0, 1.0), duration=30.0)
        single = step_metrics(run.t, run.theta, 2.0, u=run.moment, final_value=0.5)
        assert m["overshoot"][j] == pytest.approx(single.overshoot, abs=1e-9)
        assert m["settling_time"][j] == pytest.approx(single.settling_time, abs=1e-9)
    zeta = c / (2 * math.sqrt(2.0))
    under = zeta < 1
    np.testing.assert_allclose(m["overshoot"][under],
                               100 * np.exp(-zeta[under] * np.pi / np.sqrt(1 - zeta[under] ** 2)), rtol=1e-3)
