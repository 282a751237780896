"""``pitch-sim simulate``: outputs, numbers equal to the engine's, errors with exit status 2."""

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from pitch_sim.base.resources import config_path
from pitch_sim.cli import main
from pitch_sim.core.scenario import Scenario
from pitch_sim.response.evaluation import evaluate
from pitch_sim.sim.engine import simulate_scenario


def test_simulate_writes_csv_json_figures_matching_the_engine(tmp_path, capsys):
    assert main(["simulate", "pd", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    scenario = Scenario.from_yaml(config_path("pd"))
    run = simulate_scenario(scenario)
    expected = evaluate(scenario, run)
    summary = json.loads((tmp_path / "metrics.json").read_text())
    assert summary["metrics"]["overshoot"] == pytest.approx(expected.overshoot, rel=1e-12)
    assert summary["metrics"]["settled"] is False  # ζ_cl = 0.31: not settled 4 s after the step
    assert "not settled" in printed and "PD Kp=4 Kd=1" in printed
    with open(tmp_path / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "theta", "q", "moment"] and len(rows) == 6002
    np.testing.assert_array_equal([float(r[1]) for r in rows[1:]], run.theta)
    for name in ("response.png", "phase.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_flags_override_the_scenario(tmp_path, capsys):
    assert main(["simulate", "step_c0.5", "--damping", "4", "--duration", "30", "--no-plots",
                 "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["plant"]["regime"] == "overdamped" and m["metrics"]["overshoot"] == 0.0
    assert m["metrics"]["y_final"] == pytest.approx(0.5, abs=1e-6)
    assert not (tmp_path / "response.png").exists()


@pytest.mark.parametrize("args, message", [
    (["--damping", "-1"], "damping=-1.0 is invalid: must be >= 0 (negative damping is dynamically unstable; set "
                          "allow_unstable to true to simulate it, e.g. --allow-unstable)"),  # this tool's option
    (["--dt", "3.0", "--duration", "30"], "plant.dt=3.0 is invalid: must be in [1e-07, 1] s"),
    (["--damping", "10", "--dt", "0.5", "--duration", "30"], "dt=0.5 is invalid: must be <= 0.284335 s: RK4"),  # RK4 limit, c = 10
    (["--inertia", "1e-300"], "plant.inertia=1e-300 is invalid: must be in [1e-09, 1e+09] kg·m²"),
    (["--input", "ramp"], "input.type='ramp'"),
    (["--duration", "0.0015"], "whole number of steps"),
])
def test_bad_input_exits_2_with_a_named_error(args, message, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "simulate", "step_c0.5", "--no-plots",
                           "--out", str(tmp_path), *args], capture_output=True, text=True)
    assert proc.returncode == 2
    assert message in proc.stderr and "Traceback" not in proc.stderr


def test_allow_unstable_is_an_option_as_its_advice_says(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "simulate", "step_c0.5", "--damping", "-0.1",
                           "--allow-unstable", "--no-plots", "--out", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["parameters"]["plant"]["allow_unstable"] is True and m["plant"]["regime"] == "unstable"


@pytest.mark.parametrize("duration, why", [
    ("2.001", "only 2 samples lie at or after the step at 2 s (t = 2 … 2.001 s; the metrics after the step need "
              "at least 3)"),
    ("1.5", "the data end at t = 1.5 s, before the step at 2 s"),
])
def test_a_run_without_a_post_step_window_says_the_true_cause(duration, why, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "simulate", "pd", "--duration", duration,
                           "--no-plots", "--out", str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert f"note: pd: {why}: overshoot, undershoot, peak, rise, settling" in proc.stdout, proc.stdout


@pytest.mark.parametrize("value", ["-1e-3", "-1E-3", "-1e-03", "-0.001", "-.001", "-1_0e-4"])
def test_a_negative_number_after_a_space_is_a_value_in_any_float_spelling(value, tmp_path, capsys):
    """Found by bench/fuzz_inputs.py: argparse takes -0.001 for a value but -1e-3 for an unknown
    option (a usage error), though --theta0=-1e-3 works; every spelling float reads is a value."""
    assert main(["simulate", "pd", "--theta0", value, "--no-plots", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "metrics.json").read_text())["parameters"]["plant"]["theta0"] == float(value)
    capsys.readouterr()


@pytest.mark.parametrize("argv, message", [
    (["simulate", "pd", "--theta0", "-inf"], "plant.theta0=-inf is invalid: must be in [-1000, 1000] rad"),
    (["simulate", "pd", "--theta0", "-nan"], "plant.theta0=nan is invalid: must be a number (rad)"),
    (["simulate", "pd", "--q0", "-1E+9"], "plant.q0=-1000000000.0 is invalid: must be in"),
    (["run", "pd", "--real-time-factor", "-1e0"], "--real-time-factor=-1.0 is invalid: must be in [0, 1e6]"),
    (["sweep", "pd", "--kp", "1,2", "--seed", "-1e3"], "--seed='-1e3' is invalid: must be a whole number in [0, 2^53]"),
    (["sweep", "pd", "--theta-ref", "-inf:1:3"], "--theta-ref='-inf:1:3' is invalid"),
])
def test_a_negative_value_in_exponent_or_word_form_reaches_the_options_own_check(argv, message, tmp_path, capsys):
    """-inf, -nan, -1E+9 are the option's value as with '=': its own one-line refusal, not argparse's usage block."""
    code = main(argv + ["--out", str(tmp_path)] if argv[0] != "run" else argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and len(err.splitlines()) == 1, err


def test_a_sweep_range_may_start_at_a_negative_number(tmp_path, capsys):
    assert main(["sweep", "pd", "--theta-ref", "-0.5:0.5:3", "--no-plots", "--scheduler", "sync",
                 "--out", str(tmp_path)]) == 0
    assert "3 members (theta_ref 3)" in capsys.readouterr().out
