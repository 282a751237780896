"""The final value rule (model → estimated → last sample) and what the metrics do with it, offline."""

import json
from dataclasses import replace

import numpy as np
import pytest
import yaml
from test_nodes import SaturatingLaw  # u = −6·tanh(3θ) − 2q, a law pitch_sim does not know

from pitch_sim.analysis.tables import metrics_table
from pitch_sim.base.resources import config_path
from pitch_sim.cli import main
from pitch_sim.core.control import PDController
from pitch_sim.core.inputs import Doublet, Pulse, Sine, Step, make_input
from pitch_sim.core.model import PitchPlant
from pitch_sim.core.scenario import Scenario
from pitch_sim.response.evaluation import evaluate
from pitch_sim.response.final_value import final_value, model_final_value
from pitch_sim.sim.engine import simulate, simulate_scenario

PD = Scenario.from_yaml(config_path("pd"))


def external_scenario(tmp_path, duration=4.0):
    """pd.yaml's plant with no pd_controller section (command_publishers left at its default 1)."""
    data = yaml.safe_load(config_path("pd").read_text())
    del data["/**/pd_controller"]
    data["/**/plant"]["ros__parameters"]["duration"] = duration
    path = tmp_path / "external.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def long_run_value(scenario, law, duration=120.0):
    return float(simulate(scenario.plant, scenario.inputs, law, scenario.theta0, scenario.q0,
                          scenario.dt, duration).theta[-1])


def test_inputs_final_moment_and_constant_from():
    assert Step(2.0, 1.5).final_moment() == 1.5 and Step(2.0, 1.5).constant_from() == 2.0
    assert Pulse(2.0, 1.0, 0.5).final_moment() == 0.0 and Pulse(2.0, 1.0, 0.5).constant_from() == 2.5
    assert Doublet(2.0, 1.0, 0.5).constant_from() == 3.0
    assert make_input({"type": "chirp", "time": 1.0, "duration": 3.0}).constant_from() == 4.0
    assert make_input({"type": "none"}).final_moment() == 0.0
    assert Sine(0.0, 1.0, 2.0).final_moment() is None and Sine(0.0, 1.0, 2.0).constant_from() is None
    assert Sine(0.0, 1.0, 0.0).final_moment() == 0.0


def test_pd_overshoot_is_against_the_model_final_value():
    m = evaluate(PD, simulate_scenario(PD))
    assert m.final_value_source == "model" and m.final_value_uncertainty == 0.0
    assert m.y_final == pytest.approx(1 / 6, rel=1e-14)
    assert m.overshoot == pytest.approx(36.45, abs=0.005)
    assert m.peak == pytest.approx(0.2274, abs=1e-4)
    # the last-sample value (the old bug) is 0.1747 and gives 30.18 %
    assert abs(m.overshoot - 30.18) > 6


def test_pd_matches_python_control_step_info():
    control = pytest.importorskip("control")
    from pitch_sim.core import closed_loop
    big_m, big_n = closed_loop.loop_map(1.0, 0.5, 2.0, 0.001, 4.0, 1.0)
    sys = control.ss(big_m, big_n[:, 1:], [[1.0, 0.0, 0.0]], [[0.0]], 0.001)
    info = control.step_info(sys, T=np.arange(6001) * 0.001)
    m = evaluate(replace(PD, inputs=Step(0.0, 1.0)), simulate_scenario(replace(PD, inputs=Step(0.0, 1.0))))
    assert info["Overshoot"] == pytest.approx(m.overshoot, abs=1e-3)
    assert info["SteadyStateValue"] == pytest.approx(m.y_final, rel=1e-9)


def test_step_c2_is_not_settled_in_its_window():
    sc = Scenario.from_yaml(config_path("step_c2"))
    m = evaluate(sc, simulate_scenario(sc))
    assert m.y_final == 0.5 and m.final_value_source == "model"
    assert m.settled is False and m.settling_time is None  # needs 4.22 s after the step, the window has 4
    long = replace(sc, duration=12.0)
    assert evaluate(long, simulate_scenario(long)).settling_time == pytest.approx(4.216, abs=1e-3)


@pytest.mark.parametrize("controller", [
    PDController(4, 1, 0.2),                               # PD with θ_ref and the step disturbance
    PDController(4, 1, 0.2, feedforward_stiffness=2.0),    # feed-forward
    PDController(4, 1, 0.2, ki=2.0),                       # PID → θ_ref
    PDController(4, 1, 0.2, ki=2.0, integral_limit=0.3),   # integral clamped
    PDController(4, 1, 0.0, moment_limit=0.5),             # saturated equilibrium (U0 − 0.5)/k
    PDController(4, 1, 0.0, moment_limit=0.8),             # saturates in the transient only
])
def test_model_final_value_is_the_long_run_equilibrium(controller):
    sc = replace(PD, controller=controller)
    found, why = model_final_value(sc)
    assert found is not None, why
    assert found.value == pytest.approx(long_run_value(sc, controller, 300.0), abs=1e-9)


@pytest.mark.parametrize("scenario, words", [
    (replace(PD, controller=None, plant=PitchPlant(1.0, 0.0, 2.0)), "not asymptotically stable"),
    (replace(PD, controller=None, plant=PitchPlant(1.0, -0.3, 2.0, True)), "not asymptotically stable"),
    (replace(PD, plant=PitchPlant(1.0, 0.5, -1.0, True), controller=PDController(4, 1, 0, moment_limit=0.5)),
     "plant alone is not stable"),
    (replace(PD, controller=PDController(4, 1, 0.2, ki=2.0, moment_limit=0.5)), "anti-windup"),
    (replace(PD, controller=None, inputs=Sine(2.0, 1.0, 1.0)), "never ends constant"),
])
def test_no_model_value_for_unstable_saturated_or_unending_loops(scenario, words):
    found, why = model_final_value(scenario)
    assert found is None and words in why


def test_unstable_run_falls_back_to_the_last_sample_and_says_so():
    sc = replace(PD, controller=None, plant=PitchPlant(1.0, -0.3, 2.0, True))
    m = evaluate(sc, simulate_scenario(sc))
    assert m.final_value_source == "last_sample" and m.final_value_uncertainty is None
    assert "not asymptotically stable" in m.final_value_note and "no trustworthy estimate" in m.final_value_note
    table = metrics_table({"unstable": m.as_dict()})
    assert "last sample" in table and "note: unstable: θ_final last sample" in table


def test_sine_input_reports_the_last_sample_with_a_note():
    sc = replace(PD, controller=None, inputs=Sine(2.0, 1.0, 1.0))
    m = evaluate(sc, simulate_scenario(sc))
    assert m.final_value_source == "last_sample" and "never ends constant" in m.final_value_note


def test_external_controller_scenario_is_estimated_within_one_percent(tmp_path):
    sc = Scenario.from_yaml(external_scenario(tmp_path))
    assert sc.external_controller and sc.controller is None
    run = simulate(sc.plant, sc.inputs, SaturatingLaw(), sc.theta0, sc.q0, sc.dt, sc.duration)
    truth = long_run_value(sc, SaturatingLaw())
    m = evaluate(sc, run)
    assert m.final_value_source == "estimated" and "external controller" in m.final_value_note
    assert m.y_final == pytest.approx(truth, rel=0.01)
    assert abs(m.y_final - truth) <= m.final_value_uncertainty * 3 + 1e-12
    assert abs(run.theta[-1] - truth) > 0.02 * truth  # the last sample would be 3 % off
    # the same states judged under pd.yaml: the commands are not the PD law's, so estimated too
    checked = evaluate(replace(PD, duration=sc.duration), run, recorded=True)
    assert checked.final_value_source == "estimated" and "differ from the scenario's PD law" in checked.final_value_note
    assert checked.y_final == m.y_final
    # and the PD's own run passes the check: model
    assert evaluate(PD, simulate_scenario(PD), recorded=True).final_value_source == "model"


def test_law_check_follows_the_control_period():
    sc = replace(PD, control_period=5)
    run = simulate_scenario(sc)
    assert evaluate(sc, run, recorded=True).final_value_source == "model"
    # judged as if the law ran every step, 4 of 5 post-step commands are "wrong"
    assert "differ from the scenario's PD law" in evaluate(PD, run, recorded=True).final_value_note


def test_estimate_of_a_linear_tail_equals_the_model():
    sc = replace(PD, duration=3.5)
    run = simulate_scenario(sc)
    fit = final_value(None, run.t, run.theta, run.q, 2.0)
    assert fit.source == "estimated" and fit.value == pytest.approx(1 / 6, rel=1e-9)
    assert fit.uncertainty < 1e-9


@pytest.mark.parametrize("sigma, source", [(1e-5, "estimated"), (2e-3, "last_sample")])
def test_noisy_tail_is_estimated_or_refused_never_silently_wrong(sigma, source):
    """σ_θ = 10 µrad: estimated within its uncertainty; 2 mrad: no trustworthy fit, said in the note."""
    run = simulate_scenario(replace(PD, duration=4.0))
    for seed in range(3):
        rng = np.random.default_rng(seed)
        theta = run.theta + rng.normal(0.0, sigma, run.t.size)
        q = run.q + rng.normal(0.0, 10 * sigma, run.t.size)
        fv = final_value(None, run.t, theta, q, 2.0)
        assert fv.source == source
        if source == "estimated":
            assert abs(fv.value - 1 / 6) <= 2 * fv.uncertainty and fv.uncertainty < 0.01 / 6
        else:
            assert fv.value == theta[-1] and "no trustworthy estimate" in fv.note


@pytest.mark.parametrize("inputs, theta0, ref", [
    (Pulse(2.0, 1.0, 0.5), 0.0, None), (Doublet(2.0, 1.0, 0.5), 0.0, None),
    (make_input({"type": "none"}), 0.0, 0.0),
])
def test_no_step_responses_report_deviation_metrics(inputs, theta0, ref):
    controller = None if ref is None else PDController(4, 1, ref)
    sc = replace(PD, inputs=inputs, controller=controller, theta0=theta0)
    run = simulate_scenario(sc)
    m = evaluate(sc, run)
    assert m.step is False and m.overshoot is None and m.undershoot is None and m.rise_time is None
    assert m.y_final == 0.0 and m.final_value_source == "model"
    deviation = np.abs(run.theta[run.t >= 2.0 - 1e-9] - m.y_final).max() if ref is None else 0.0
    assert abs(m.peak - m.y_final) == pytest.approx(deviation, rel=1e-3, abs=1e-12)
    assert isinstance(m.settled, bool)
    assert "no step" in metrics_table({"case": m.as_dict()})


@pytest.mark.parametrize("kind", ["pulse", "doublet"])
def test_simulate_a_no_step_response_exits_0(tmp_path, kind, capsys):
    assert main(["simulate", "step_c0.5", "--input", kind, "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())["metrics"]
    assert m["step"] is False and m["overshoot"] is None and m["final_value_source"] == "model"
    assert "no step" in capsys.readouterr().out


def test_simulate_refuses_a_scenario_closed_by_an_external_controller(tmp_path, capsys):
    assert main(["simulate", str(external_scenario(tmp_path)), "--no-plots", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "external controller" in err and "command_publishers=1" in err
    assert main(["simulate", str(external_scenario(tmp_path)), "--open-loop", "--no-plots",
                 "--out", str(tmp_path)]) == 0


def test_open_loop_scenarios_keep_command_publishers_through_yaml(tmp_path):
    sc = Scenario.from_yaml(config_path("step_c0.5"))
    path = tmp_path / "again.yaml"
    path.write_text(sc.to_yaml())
    assert Scenario.from_yaml(path).external_controller is False
    path.write_text(Scenario.from_yaml(external_scenario(tmp_path)).to_yaml())
    assert Scenario.from_yaml(path).external_controller is True


def test_simulate_json_and_table_name_the_final_value(tmp_path, capsys):
    assert main(["simulate", "pd", "--no-plots", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    m = json.loads((tmp_path / "metrics.json").read_text())["metrics"]
    assert m["final_value_source"] == "model" and m["y_final"] == pytest.approx(1 / 6, rel=1e-14)
    assert m["overshoot"] == pytest.approx(36.4498, abs=1e-4) and "DC gain" in m["final_value_note"]
    row = next(line for line in printed.splitlines() if line.startswith("pd "))
    assert "0.16667" in row and "model" in row and "36.45" in row
