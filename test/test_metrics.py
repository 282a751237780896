"""Tests of pitch_sim.response.metrics against closed-form pitch-axis responses and hand sums."""

import contextlib
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import solve_continuous_lyapunov
from scipy.optimize import brentq

from pitch_sim.base.validation import ParameterError
from pitch_sim.core.model import PitchPlant
from pitch_sim.response import metrics
from pitch_sim.response.metrics import StepMetrics, step_metrics, step_metrics_batch

DT = 1e-3
T_STEP = 2.0
U0 = 1.0


def grid(t_end, dt=DT):
    """t = arange(n)·dt covering [0, t_end] [s]."""
    return np.arange(int(round(t_end / dt)) + 1) * dt


def step_data(plant, t_end, t_step=T_STEP, moment=U0, dt=DT):
    t = grid(t_end, dt)
    theta, _ = plant.step_response(t, moment, t_step)
    return t, theta


def closed_form(plant, moment=U0):
    """θ(τ) [rad] τ seconds after a step of `moment` from rest."""
    return lambda tau: float(plant.step_response(tau, moment, 0.0)[0])


class TestUnderdamped:
    plant = PitchPlant(inertia=1.0, damping=0.5, stiffness=2.0)
    final = U0 / 2.0

    @pytest.fixture(scope="class")
    def result(self):
        t, theta = step_data(self.plant, 60.0)
        return step_metrics(t, theta, T_STEP, final_value=self.final)

    def test_overshoot_and_peak_match_theory(self, result):
        zeta = self.plant.damping_ratio
        expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta * zeta))
        assert result.overshoot == pytest.approx(expected, rel=1e-3)
        assert result.peak_time == pytest.approx(math.pi / self.plant.damped_frequency, rel=1e-3)
        assert result.peak == pytest.approx(self.final * (1.0 + expected / 100.0), rel=1e-6)
        assert result.undershoot == 0.0

    def test_final_value_and_step(self, result):
        assert result.y_initial == 0.0
        assert result.y_final == self.final
        assert result.step_size == self.final
        assert result.steady_state_error is None

    def test_rise_time_matches_root_finding(self, result):
        f = closed_form(self.plant)
        t_peak = math.pi / self.plant.damped_frequency
        t10 = brentq(lambda tau: f(tau) - 0.1 * self.final, 1e-9, t_peak, xtol=1e-14)
        t90 = brentq(lambda tau: f(tau) - 0.9 * self.final, 1e-9, t_peak, xtol=1e-14)
        assert abs(result.rise_time - (t90 - t10)) < 1e-6

    def test_settling_time_matches_last_band_exit(self, result):
        f = closed_form(self.plant)
        half_width = 0.02 * self.final

        def excess(tau):
            return abs(f(tau) - self.final) - half_width

        coarse = np.arange(0.0, 58.0, 0.01)
        values = np.array([excess(tau) for tau in coarse])
        i = np.nonzero(values > 0)[0][-1]
        exit_time = brentq(excess, coarse[i], coarse[i + 1], xtol=1e-14)
        assert result.settled
        assert abs(result.settling_time - exit_time) < 1e-6

    def test_ise_matches_lyapunov(self, result):
        a, _ = self.plant.state_matrices()
        p = solve_continuous_lyapunov(a.T, -np.diag([1.0, 0.0]))
        x0 = np.array([-self.final, 0.0])
        assert result.ise == pytest.approx(x0 @ p @ x0, rel=1e-6)


@pytest.mark.parametrize("damping", [4.0, 10.0, 2.0 * math.sqrt(2.0)])
def test_no_overshoot_without_oscillation(damping):
    t, theta = step_data(PitchPlant(1.0, damping, 2.0), T_STEP + 60.0)
    result = step_metrics(t, theta, T_STEP)
    assert result.overshoot == pytest.approx(0.0, abs=1e-9)
    assert result.undershoot == pytest.approx(0.0, abs=1e-9)
    assert result.settled
    assert result.settling_time is not None and 0.0 < result.settling_time < 30.0
    assert result.rise_time is not None


def test_slow_overdamped_short_window_is_not_settled():
    t, theta = step_data(PitchPlant(1.0, 10.0, 2.0), T_STEP + 4.0)
    result = step_metrics(t, theta, T_STEP)
    assert result.overshoot == 0.0
    assert not result.settled
    assert result.settling_time is None
    assert result.peak == theta[-1]
    assert result.peak_time == pytest.approx(4.0, abs=1e-9)
    assert step_metrics(t, theta, T_STEP, final_value=0.5).rise_time is None


def test_lightly_damped_study_window_is_not_settled():
    t, theta = step_data(PitchPlant(1.0, 0.2, 2.0), 6.0)
    result = step_metrics(t, theta, T_STEP)
    assert not result.settled
    assert result.settling_time is None
    assert result.overshoot > 100.0


def test_hand_computed_sample_metrics():
    t = np.arange(8.0)
    y = np.array([0.0, -0.2, -0.1, 0.5, 1.0, 1.1, 1.0, 1.0])
    result = step_metrics(t, y, settle_hold=0.0)
    assert result.undershoot == pytest.approx(20.0)
    assert result.overshoot == pytest.approx(10.0)
    assert result.peak == pytest.approx(1.1)
    assert result.peak_time == pytest.approx(5.0)
    assert result.rise_time == pytest.approx((3.0 + 0.4 / 0.5) - (2.0 + 0.2 / 0.6))
    assert result.settling_time == pytest.approx(5.0 + 0.08 / 0.1)
    assert result.settled
    assert not step_metrics(t, y, settle_hold=0.5).settled


def test_parabolic_peak_refinement_on_uneven_grid():
    t = np.array([0.0, 0.7, 1.9, 2.6, 3.1, 4.0])
    y = 1.0 - (t - 2.3) ** 2
    result = step_metrics(t, y)
    assert result.peak == pytest.approx(1.0, abs=1e-12)
    assert result.peak_time == pytest.approx(2.3, abs=1e-12)


def test_negative_step_uses_step_direction():
    t = np.arange(8.0)
    y = -np.array([0.0, -0.2, -0.1, 0.5, 1.0, 1.1, 1.0, 1.0])
    result = step_metrics(t, y)
    assert result.step_size == -1.0
    assert result.overshoot == pytest.approx(10.0)
    assert result.undershoot == pytest.approx(20.0)
    assert result.peak == pytest.approx(-1.1)


def test_initial_value_interpolated_at_step():
    t = np.arange(6.0)
    y = np.array([0.0, 0.0, 2.0, 4.0, 4.0, 4.0])
    result = step_metrics(t, y, 1.5)
    assert result.y_initial == 1.0
    assert result.step_size == 3.0


def test_error_integrals_with_and_without_reference():
    t = np.arange(5.0)
    y = np.array([0.0, 1.0, 1.0, 1.0, 1.0])
    own = step_metrics(t, y)
    assert (own.iae, own.ise, own.itae) == pytest.approx((0.5, 0.5, 0.0))
    ref = step_metrics(t, y, reference=1.2)
    assert ref.steady_state_error == pytest.approx(0.2)
    assert (ref.iae, ref.ise, ref.itae) == pytest.approx((1.3, 0.86, 1.6))


def test_effort_of_constant_moment():
    t, theta = step_data(PitchPlant(), 3.0, t_step=0.0, moment=2.0)
    result = step_metrics(t, theta, 0.0, u=np.full_like(t, 2.0))
    assert result.effort_abs == pytest.approx(6.0, rel=1e-12)
    assert result.effort_sq == pytest.approx(12.0, rel=1e-12)
    assert result.effort_max == 2.0
    assert step_metrics(t, theta, 0.0).effort_abs is None


def test_effort_is_zero_order_hold_over_window():
    t = np.array([0.0, 0.5, 1.5, 3.0, 3.5])
    y = np.array([0.0, 1.0, 2.0, 2.5, 2.6])
    u = np.array([1.0, -2.0, 3.0, -4.0, 100.0])
    full = step_metrics(t, y, 0.0, u=u)
    assert (full.effort_abs, full.effort_sq, full.effort_max) == pytest.approx((9.0, 26.0, 100.0))
    late = step_metrics(t, y, 0.5, u=u)
    assert (late.effort_abs, late.effort_sq) == pytest.approx((8.5, 25.5))


def _batch_inputs():
    t = grid(8.0)
    dampings = [0.2, 0.5, 2.0 * math.sqrt(2.0), 4.0, 1.0]
    moments = [1.0, -0.5, 2.0, 1.5, -1.0]
    y = np.stack([PitchPlant(1.0, c, 2.0).step_response(t, m, T_STEP)[0]
                  for c, m in zip(dampings, moments)])
    u = np.stack([np.where(t >= T_STEP, m, 0.0) for m in moments])
    return t, y, u, np.array(moments) / 2.0


def _same(a, b):
    if a is None or b is None or isinstance(a, (bool, np.bool_)):
        return a == b
    return a == pytest.approx(b, rel=1e-12, abs=1e-15)


def test_single_equals_batch_member_by_member():
    t, y, u, theory = _batch_inputs()
    batch = step_metrics_batch(t, y, T_STEP, u=u, reference=theory)
    record = {"step", "final_value_source", "final_value_uncertainty", "final_value_note", "not_applicable"}
    assert set(batch) == set(StepMetrics.__dataclass_fields__) - record
    assert all(v.shape == (5,) for v in batch.values())
    assert batch["settled"].dtype == bool
    assert not batch["settled"][0] and np.isnan(batch["settling_time"][0])
    for k in range(5):
        single = step_metrics(t, y[k], T_STEP, u=u[k], reference=theory[k]).as_dict()
        assert single["final_value_source"] == "last_sample" and single["step"] is True
        for key in record:
            single.pop(key)
        for key, value in single.items():
            expected = batch[key][k]
            if value is None:
                assert np.isnan(expected), key
            else:
                assert _same(value, expected.item()), key


def test_batch_keeps_leading_shape_and_broadcasts_scalars():
    t, y, u, theory = _batch_inputs()
    flat = step_metrics_batch(t, y, T_STEP, final_value=theory)
    shaped = step_metrics_batch(t, y.reshape(5, 1, -1), T_STEP,
                                final_value=theory.reshape(5, 1), u=u[0])
    assert shaped["overshoot"].shape == (5, 1)
    assert np.allclose(shaped["overshoot"][:, 0], flat["overshoot"], rtol=1e-12)
    assert np.all(shaped["effort_max"] == 1.0)
    assert np.all(np.isnan(flat["effort_abs"])) and np.all(np.isnan(flat["steady_state_error"]))


def test_single_delegates_to_batch(monkeypatch):
    calls = []
    original = metrics.step_metrics_batch

    def spy(t, y, *args, **kwargs):
        calls.append(np.shape(y))
        return original(t, y, *args, **kwargs)

    monkeypatch.setattr(metrics, "step_metrics_batch", spy)
    t, theta = step_data(PitchPlant(), 6.0)
    metrics.step_metrics(t, theta, T_STEP)
    assert calls == [(1, t.size)]


@contextlib.contextmanager
def rejects(name, match=None):
    """Expect a ParameterError for argument `name` whose message names it (and matches)."""
    with pytest.raises(ParameterError, match=match) as info:
        yield
    assert info.value.name == name
    assert str(info.value).startswith(f"{name}=")


class TestBadInput:
    t = np.arange(10.0)
    y = np.linspace(0.0, 1.0, 10)

    @pytest.mark.parametrize("kwargs, name", [
        ({"settling_band": 0.0}, "settling_band"),
        ({"settling_band": 1.0}, "settling_band"),
        ({"settling_band": math.nan}, "settling_band"),
        ({"rise_limits": (0.9, 0.1)}, "rise_limits"),
        ({"rise_limits": (0.0, 0.9)}, "rise_limits"),
        ({"rise_limits": 0.5}, "rise_limits"),
        ({"settle_hold": 1.0}, "settle_hold"),
        ({"settle_hold": -0.1}, "settle_hold"),
        ({"final_value": math.inf}, "final_value"),
        ({"y_initial": [0.0, 1.0]}, "y_initial"),
    ])
    def test_bad_option(self, kwargs, name):
        with rejects(name):
            step_metrics(self.t, self.y, **kwargs)

    def test_constant_signal(self):
        with rejects("y", match="step size is zero"):
            step_metrics(self.t, np.full(10, 3.0))

    def test_zero_step_names_batch_member(self):
        y = np.stack([self.y] * 5)
        y[3] = 0.25
        with rejects("y", match="member 3.*step size is zero"):
            step_metrics_batch(self.t, y)

    def test_nan_data_names_argument_and_index(self):
        y = self.y.copy()
        y[7] = math.nan
        with rejects("y", match=r"y\[7\]"):
            step_metrics(self.t, y)
        with rejects("u", match=r"u\[2\]"):
            step_metrics(self.t, self.y, u=np.where(self.t == 2.0, math.inf, 0.0))
        with rejects("y", match=r"y\[1, 7\]"):
            step_metrics_batch(self.t, np.stack([self.y, y]))

    @pytest.mark.parametrize("t, match", [
        (np.r_[0.0, 2.0, 1.0, 3.0:10.0], "strictly increasing"),
        (np.r_[0.0, 0.0, 2.0:10.0], "strictly increasing"),
        (np.r_[0.0, math.nan, 2.0:10.0], r"t\[1\]"),
        (np.arange(10.0).reshape(2, 5), "1-D"),
    ])
    def test_bad_time(self, t, match):
        with rejects("t", match=match):
            step_metrics(t, self.y)

    def test_length_mismatch(self):
        with rejects("y"):
            step_metrics(self.t, self.y[:-1])
        with rejects("u"):
            step_metrics(self.t, self.y, u=self.y[:-1])
        with rejects("u"):
            step_metrics_batch(self.t, np.stack([self.y] * 2), u=np.stack([self.y] * 3))

    @pytest.mark.parametrize("t_step", [-0.5, 9.0, 12.0, math.nan])
    def test_step_time_outside_data(self, t_step):
        with rejects("t_step"):
            step_metrics(self.t, self.y, t_step)

    def test_too_short_window(self):
        with rejects("t_step", match="at least 3 samples"):
            step_metrics(self.t, self.y, 7.5)

    def test_is_value_error(self):
        with pytest.raises(ValueError):
            step_metrics(self.t, np.zeros(10))


@st.composite
def responses(draw):
    """A closed-form step response on t ∈ [0, 20] s, dt = 10 ms, step in [0, 3] s."""
    inertia = draw(st.floats(0.5, 2.0))
    wn = draw(st.floats(0.5, 3.0))
    zeta = draw(st.floats(0.05, 2.5))
    moment = draw(st.floats(0.1, 2.0)) * draw(st.sampled_from([-1.0, 1.0]))
    t_step = 0.01 * (draw(st.integers(0, 299)) + draw(st.just(0.0) | st.floats(0.01, 0.99)))
    plant = PitchPlant(inertia, 2.0 * zeta * inertia * wn, inertia * wn * wn)
    t = grid(20.0, dt=0.01)
    theta, _ = plant.step_response(t, moment, t_step)
    return t, theta, t_step, np.where(t >= t_step, moment, 0.0)


def _close(a, b, tol=1e-9):
    if a is None or isinstance(a, (bool, str)):
        return a == b
    return b is not None and abs(a - b) <= tol * max(1.0, abs(a))


@settings(max_examples=60, deadline=None)
@given(responses(), st.floats(-100.0, 1000.0))
def test_time_shift_invariance(data, shift):
    t, theta, t_step, u = data
    base = step_metrics(t, theta, t_step, u=u).as_dict()
    moved = step_metrics(t + shift, theta, t_step + shift, u=u).as_dict()
    for key in base:
        assert _close(base[key], moved[key]), (key, base[key], moved[key])


@settings(max_examples=60, deadline=None)
@given(responses(), st.floats(0.1, 10.0), st.sampled_from([-1.0, 1.0]), st.floats(-10.0, 10.0))
def test_amplitude_scaling(data, gain, direction, offset):
    t, theta, t_step, _ = data
    a = gain * direction
    base = step_metrics(t, theta, t_step)
    scaled = step_metrics(t, a * theta + offset, t_step)
    for key in ("overshoot", "undershoot", "rise_time", "settling_time", "settled"):
        assert _close(getattr(base, key), getattr(scaled, key), 1e-8), key
    assert _close(a * base.step_size, scaled.step_size)
    assert _close(a * base.peak + offset, scaled.peak)
    assert _close(gain * base.iae, scaled.iae)
    assert _close(gain * gain * base.ise, scaled.ise)
    assert _close(gain * base.itae, scaled.itae)
    if base.overshoot > 1e-3:
        # the parabola through the peak samples works on differences of θ: an offset much larger
        # than the step costs digits (float64 holds ~16 of them), so the tolerance scales with it
        conditioning = max(1.0, abs(offset) / abs(scaled.step_size))
        assert _close(base.peak_time, scaled.peak_time, 1e-9 * conditioning)
