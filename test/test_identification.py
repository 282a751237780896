"""Identification of I, c, k and a moment bias from simulated logs with sensor noise."""

import json

import numpy as np
import pytest

from pitch_sim import cli
from pitch_sim.analysis.identification import Series, check_series, identify
from pitch_sim.analysis.recorded_series import read_csv
from pitch_sim.base.validation import ParameterError
from pitch_sim.core.control import PDController
from pitch_sim.core.inputs import Doublet, Step
from pitch_sim.core.model import PitchPlant
from pitch_sim.sim.engine import simulate
from pitch_sim.sim.trajectory import Trajectory

TRUE = {"inertia": 1.3, "damping": 0.7, "stiffness": 2.4, "bias": 0.05}
NOISE_THETA, NOISE_Q = 1e-3, 2e-3


class Excitation:
    """Step at 1 s plus a doublet at 6 s [N·m], and the constant moment bias b."""

    def __init__(self, bias):
        self.parts = (Step(1.0, 1.0), Doublet(6.0, 1.0, 1.0))
        self.bias = bias

    def __call__(self, t):
        return sum(p(t) for p in self.parts) + self.bias


def noisy_log(seed=1, bias=TRUE["bias"], controller=None, duration=15.0):
    """Log of the plant with recorded u = applied moment − bias and white sensor noise."""
    plant = PitchPlant(TRUE["inertia"], TRUE["damping"], TRUE["stiffness"])
    run = simulate(plant, Excitation(bias), controller, 0.0, 0.0, 0.001, duration)
    rng = np.random.default_rng(seed)
    return Series(run.t, run.theta + rng.normal(0, NOISE_THETA, run.t.size),
                  run.q + rng.normal(0, NOISE_Q, run.t.size), run.moment - bias, "simulated")


@pytest.mark.parametrize("seed", [1, 2])
def test_recovers_parameters_within_one_percent(seed):
    result = identify(noisy_log(seed))
    for name, value in TRUE.items():
        est, se = result.estimates[name], result.standard_errors[name]
        assert est == pytest.approx(value, rel=0.01), name
        assert abs(est - value) < 5 * se + 1e-12, name  # the stated uncertainty is honest
    assert result.noise["theta"] == pytest.approx(NOISE_THETA, rel=0.1)
    assert result.noise["q"] == pytest.approx(NOISE_Q, rel=0.1)
    fit = result.fit
    assert fit["r2_theta"] > 0.9999 and fit["r2_q"] > 0.9999
    assert fit["weighted_residual_variance"] == pytest.approx(1.0, abs=0.1)
    assert fit["nrmse_theta"] < 0.005


def test_closed_loop_log():
    result = identify(noisy_log(3, controller=PDController(kp=4.0, kd=1.0)))
    for name, value in TRUE.items():
        assert result.estimates[name] == pytest.approx(value, rel=0.01), name


def test_noise_free_log_is_exact():
    result = identify(_clean_log())
    for name in ("inertia", "damping", "stiffness"):
        assert result.estimates[name] == pytest.approx(TRUE[name], rel=1e-9)
    assert abs(result.estimates["bias"]) < 1e-9


def _clean_log():
    plant = PitchPlant(TRUE["inertia"], TRUE["damping"], TRUE["stiffness"])
    run = simulate(plant, Excitation(0.0), None, 0.0, 0.0, 0.001, 10.0)
    return Series(run.t, run.theta, run.q, run.moment, "clean")


def test_missing_samples_are_fitted_by_segments():
    log = noisy_log(4)
    keep = np.ones(log.t.size, bool)
    keep[3000:3050] = False
    keep[7000:7003] = False
    gappy = Series(log.t[keep], log.theta[keep], log.q[keep], log.moment[keep], "gappy")
    result = identify(gappy)
    assert result.fit["segments"] == 3 and result.fit["missing_samples"] == 53
    for name, value in TRUE.items():
        assert result.estimates[name] == pytest.approx(value, rel=0.01), name


def test_without_bias_term():
    result = identify(noisy_log(5, bias=0.0), fit_bias=False)
    assert result.estimates["bias"] == 0.0 and result.standard_errors["bias"] == 0.0
    assert result.estimates["stiffness"] == pytest.approx(TRUE["stiffness"], rel=0.01)


def test_constant_moment_is_not_identifiable():
    t = np.arange(2001) * 0.001
    with pytest.raises(ParameterError, match="moment"):
        identify(Series(t, np.cos(t), -np.sin(t), np.zeros_like(t), "free"))


def test_non_uniform_time_is_rejected():
    t = np.arange(100) * 0.001
    t[50:] += 0.0004
    with pytest.raises(ParameterError, match="^t="):
        check_series(Series(t, t, t, t, "bad"))


def test_cli_identify_csv(tmp_path, capsys):
    log = noisy_log(6)
    path = tmp_path / "series.csv"
    Trajectory(log.t, log.theta, log.q, log.moment).write_csv(path)
    assert read_csv(path).t.size == log.t.size
    out = tmp_path / "id.json"
    code = cli.main(["identify", str(path), "--true", "1.3,0.7,2.4,0.05", "--json", str(out),
                     "--plot", str(tmp_path / "fit")])
    assert code == 0
    data = json.loads(out.read_text())
    for name, value in TRUE.items():
        assert data["estimates"][name] == pytest.approx(value, rel=0.01)
    assert (tmp_path / "fit.png").stat().st_size > 5000
    text = capsys.readouterr().out
    assert "R²(θ)" in text and "inertia" in text


def test_cli_identify_bad_file(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("a,b\n1,2\n")
    assert cli.main(["identify", str(path)]) == 2
    assert "columns t, theta, q, moment" in capsys.readouterr().err


def test_recorded_mcap_log_with_noise(recorded):
    """A PD run through plant + controller + recorder processes, read back from its MCAP log,
    with sensor noise added: the estimates are within 1 % of the scenario's plant."""
    from pitch_sim.analysis.recorded_series import read_mcap

    series = read_mcap(recorded["pd"])
    assert series.t.size > 5000
    rng = np.random.default_rng(7)
    noisy = Series(series.t, series.theta + rng.normal(0, NOISE_THETA, series.t.size),
                   series.q + rng.normal(0, NOISE_Q, series.t.size), series.moment, "pd.mcap")
    result = identify(noisy)
    for name, value in (("inertia", 1.0), ("damping", 0.5), ("stiffness", 2.0)):
        assert result.estimates[name] == pytest.approx(value, rel=0.01), name
    assert abs(result.estimates["bias"]) < 0.01


@pytest.mark.parametrize("dt", [1e-7, 1e-9, 1e-12])
def test_a_tiny_sample_step_costs_what_the_samples_cost(dt, tmp_path, capsys):
    """The start regression's window is 0.02 s but at most an eighth of the data: 6000 samples
    at Δt = 1e-7 s asked for 400,001 (IndexError), at 1e-9 s a convolution of hours, at 1e-12 s
    298 GB. Now a fit or one line, in seconds (issue 17 audit 4)."""
    import time

    t = np.arange(6000) * dt
    u = np.where((np.arange(6000) // 500) % 2, 1.0, -1.0)
    path = tmp_path / "fast.csv"
    theta, q = np.sin(np.arange(6000) * 1e-3), np.cos(np.arange(6000) * 1e-3)
    path.write_text("t,theta,q,moment\n" + "".join(f"{a!r},{b!r},{c!r},{d!r}\n" for a, b, c, d in
                                                   zip(*map(np.ndarray.tolist, (t, theta, q, u)))))
    start = time.monotonic()
    code = cli.main(["identify", str(path)])
    err = capsys.readouterr().err
    assert code in (0, 2) and "Traceback" not in err and len(err.strip().splitlines()) <= 1, err
    assert "is not a number" not in err and "whole multiple" not in err, err  # (the fit was reached)
    assert time.monotonic() - start < 60


def test_the_fit_is_checked_against_the_memory_budget_up_front(tmp_path, capsys, monkeypatch):
    path = tmp_path / "log.csv"
    s = noisy_log(duration=3.0)
    path.write_text("t,theta,q,moment\n" + "".join(f"{a!r},{b!r},{c!r},{d!r}\n" for a, b, c, d in
                                                   zip(*map(np.ndarray.tolist, (s.t, s.theta, s.q, s.moment)))))
    monkeypatch.setenv("PITCH_SIM_MEMORY_BUDGET", "1M")
    assert cli.main(["identify", str(path)]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.strip().endswith("the fit of 3,001 samples (6 unknowns) needs about 3.14 MB of memory; "
                                              "the budget is 1 MB (PITCH_SIM_MEMORY_BUDGET=1M)"), err


def test_epoch_like_times_are_uniform_and_give_the_same_fit():
    """1 kHz samples stamped near 2.1e9 s (the float's spacing there is 4.8e-7 s) were refused as
    non-uniform (issue 17 audit, lesser gaps); they are uniform to that rounding, and Δt is the
    span over the whole steps, so the fit is that of the same samples stamped from 0."""
    s = noisy_log(duration=6.0)
    shifted = Series(2.1e9 + s.t, s.theta, s.q, s.moment, "epoch")
    assert shifted.dt == pytest.approx(0.001, rel=1e-9) and s.dt == float(np.median(np.diff(s.t)))
    a, b = identify(s), identify(shifted)
    for name in ("inertia", "damping", "stiffness", "bias"):
        assert b.estimates[name] == pytest.approx(a.estimates[name], rel=1e-6), name
    with pytest.raises(ParameterError, match="whole multiple of the median"):
        check_series(Series(np.r_[shifted.t[:100], shifted.t[100:] + 3e-4], s.theta, s.q, s.moment, "jitter"))


def rk4_square_log(inertia, damping, stiffness, bias, dt, n, amplitude, period):
    """t, θ, q, u rows of I θ'' = u + b − c q − k θ under a ±amplitude square wave switching every
    ``period`` samples, from rest, one classic RK4 step per sample (input_fuzzing.rk4_held,
    independent of pitch_sim's integrator)."""
    import input_fuzzing

    moments = [amplitude if (j // period) % 2 else -amplitude for j in range(n)]
    rows = input_fuzzing.rk4_held(inertia, damping, stiffness, bias, dt, moments)
    return [(j * dt, theta, q, u) for j, (theta, q, u) in enumerate(rows)]


def write_rows(path, rows):
    path.write_text("t,theta,q,moment\n" + "".join(",".join(repr(float(v)) for v in r) + "\n" for r in rows))
    return path


@pytest.mark.parametrize("plant, period, no_bias", [
    # bench/results/fuzz_inputs.md failure 2 (identify_local_optimum.csv): was I = 0.3985 ± 0.0055
    ((5.935166207276044, 1039.530673014775, 102578.33853421807, 0.0), 44, True),
    # the seed-11 campaign's case 1338 (without its 1e-9 Δt jitter): was I = 0.16 ± 0.003
    ((7.749209677575766, 415.9570075954545, 47616.63901431072, 476.16639014310726), 50, False),
])
def test_a_fast_heavily_damped_plant_is_fitted_at_its_global_optimum(plant, period, no_bias, tmp_path, capsys):
    """Issue 17: a plant whose period is a few tens of samples (ω_n Δt ≈ 0.1, ζ up to 0.66) stopped
    at a wrong local optimum with tight intervals (the continuous regression's 0.02 s smoothing
    blurred it into a bad start). The discrete-map start is exact on such data; the estimate
    (output error from it) is the truth to 1e-9 (measured: ≤ 1e-12), with no misfit note."""
    inertia, damping, stiffness, bias = plant
    path = write_rows(tmp_path / "fast_damped.csv",
                      rk4_square_log(inertia, damping, stiffness, bias, 1e-3, 400, 0.2 * stiffness, period))
    out = tmp_path / "r.json"
    assert cli.main(["identify", str(path), "--json", str(out)] + (["--no-bias"] if no_bias else [])) == 0
    text = capsys.readouterr().out
    assert "does not explain" not in text, text
    data = json.loads(out.read_text())
    for name, value in zip(("inertia", "damping", "stiffness", "bias"), plant):
        assert data["estimates"][name] == pytest.approx(value, rel=1e-9, abs=1e-9 * abs(stiffness) * 0.1), name
    assert data["fit"]["weighted_residual_variance"] < 1e-6 and data["misfit_note"] is None
    assert data["start_method"] == "discrete map"


@pytest.mark.parametrize("dt", [1e-5, 1e-7])
def test_a_fast_plant_at_a_tiny_sample_step_is_not_refused(dt, tmp_path, capsys):
    """Noise-free, well-excited data of a plant scaled so that 8 periods fit in 1000 samples at
    Δt = 10 µs (k = 5e7 N·m/rad) was refused, 'cond(JᵀJ) = 2.4e15', the condition number of the
    unscaled JᵀJ (units, not identifiability); at 100 ns a bias column of finite differences was
    zero. The condition number is now that of the column-normalised JᵀJ and the solver works on
    scaled parameters: the fit is the truth."""
    import math

    w = 8 * 2 * math.pi / (1000 * dt)
    inertia, stiffness = 2.0, 2.0 * w * w
    damping = math.sqrt(stiffness * inertia)  # ζ = 0.5
    path = write_rows(tmp_path / "fast.csv", rk4_square_log(inertia, damping, stiffness, 0.0, dt, 1000,
                                                            0.2 * stiffness, 60))
    out = tmp_path / "r.json"
    assert cli.main(["identify", str(path), "--json", str(out)]) == 0, capsys.readouterr().err
    data = json.loads(out.read_text())
    for name, value in (("inertia", inertia), ("damping", damping), ("stiffness", stiffness)):
        assert data["estimates"][name] == pytest.approx(value, rel=1e-8), name
    assert abs(data["estimates"]["bias"]) < 1e-8 * stiffness
    assert data["fit"]["condition_number"] < 1e8


def _saturated_log():
    """The noisy log's plant driven by its excitation clipped at ±0.8 N·m (a saturated actuator)
    while the log holds the commanded, unclipped moment: no I, c, k, b explain it."""
    plant = PitchPlant(TRUE["inertia"], TRUE["damping"], TRUE["stiffness"])
    excitation = Excitation(0.0)
    run = simulate(plant, lambda t: np.clip(excitation(t), -0.8, 0.8), None, 0.0, 0.0, 0.001, 15.0)
    rng = np.random.default_rng(8)
    return Series(run.t, run.theta + rng.normal(0, NOISE_THETA, run.t.size),
                  run.q + rng.normal(0, NOISE_Q, run.t.size), excitation(run.t), "saturated")


def _shifted_log():
    """The noise-free log with its moment column 5 samples late (a misaligned series)."""
    log = _clean_log()
    moment = np.concatenate([np.full(5, log.moment[0]), log.moment[:-5]])
    return Series(log.t, log.theta, log.q, moment, "shifted")


@pytest.mark.parametrize("make", [_saturated_log, _shifted_log])
def test_a_log_the_model_does_not_explain_is_said_not_given_tight_intervals(make, tmp_path, capsys):
    """Issue 17: a fit whose residual is far above the noise level was printed with tight
    intervals and no word. Above MISFIT_VARIANCE (the rule) identify still prints the estimates
    (exit 0: a real log is never exactly of the model's form) with one line that says the model
    does not explain the log, naming the value and the rule; a log the model explains has none."""
    from pitch_sim.analysis.identification import MISFIT_VARIANCE

    log = make()
    result = identify(log)
    s2 = result.fit["weighted_residual_variance"]
    assert s2 > MISFIT_VARIANCE and result.misfit_note()
    path = tmp_path / "log.csv"
    Trajectory(log.t, log.theta, log.q, log.moment).write_csv(path)
    assert cli.main(["identify", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    notes = [line for line in lines if "does not explain the log" in line]
    assert len(notes) == 1 and notes[0].startswith("  the fitted model does not explain the log: weighted residual "
                                                   f"variance {s2:.3g} > 100"), lines
    assert "MISFIT_VARIANCE" in notes[0]
    assert identify(noisy_log(1)).misfit_note() is None and identify(_clean_log()).misfit_note() is None


def test_the_engines_trajectory_csv_with_flight_models_is_fitted_on_the_true_state(tmp_path, capsys):
    """simulate pd_noisy writes theta_measured, q_measured and command beside t, theta, q, moment;
    identify refused it ('column theta_measured is not known') although its help names the engine's
    trajectory.csv. It fits the true state and the applied moment and says which columns it ignored."""
    assert cli.main(["simulate", "pd_noisy", "--no-plots", "--out", str(tmp_path / "sim")]) == 0
    csv = tmp_path / "sim" / "trajectory.csv"
    assert csv.read_text().split("\n", 1)[0] == "t,theta,q,moment,theta_measured,q_measured,command"
    capsys.readouterr()
    out = tmp_path / "r.json"
    assert cli.main(["identify", str(csv), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert ("  fitted on columns t, theta, q, moment (the true state and the applied moment); ignored: "
            "theta_measured, q_measured, command") in text.splitlines(), text
    est = json.loads(out.read_text())["estimates"]
    for name, value in (("inertia", 1.0), ("damping", 0.5), ("stiffness", 2.0)):
        assert est[name] == pytest.approx(value, rel=1e-9), name
