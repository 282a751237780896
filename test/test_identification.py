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
