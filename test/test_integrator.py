"""RK4: the fixed linear map equals classical k1..k4, convergence order, stability limit."""

import math

import numpy as np
import pytest

from pitch_sim.base.validation import ParameterError
from pitch_sim.core.inputs import Step
from pitch_sim.core.integrator import (
    BatchStepper,
    Stepper,
    check_dt,
    closed_loop_eigenvalues,
    max_stable_dt,
    rk4_amplification,
    rk4_step,
)
from pitch_sim.core.model import PitchPlant
from pitch_sim.sim.convergence import convergence_study
from pitch_sim.sim.engine import simulate

VALIDATION = PitchPlant(1.0, 0.5, 2.0)


@pytest.mark.parametrize("c", [0.2, 0.5, 4.0, 10.0])
@pytest.mark.parametrize("dt", [1e-3, 0.05, 0.3])
def test_linear_map_is_classical_rk4(c, dt):
    p = PitchPlant(1.7, c, 2.0)
    f = lambda t, x, u: p.derivative(x, u)  # noqa: E731
    stepper = Stepper(p, dt)
    rng = np.random.default_rng(1)
    for theta, q, u in rng.normal(size=(20, 3)):
        ref = rk4_step(f, 0.0, [theta, q], u, dt)
        np.testing.assert_allclose(stepper.step(theta, q, u), ref, rtol=1e-14, atol=1e-15)


def test_batch_stepper_equals_scalar_stepper():
    c = np.array([0.2, 0.5, 4.0, 10.0])
    batch = BatchStepper(1.0, c, 2.0, 0.01)
    theta = np.full(4, 0.3)
    q = np.full(4, -0.1)
    u = np.array([1.0, -1.0, 0.5, 2.0])
    batch.step(theta, q, u)
    for i, ci in enumerate(c):
        np.testing.assert_allclose((theta[i], q[i]), Stepper(PitchPlant(1.0, ci, 2.0), 0.01).step(0.3, -0.1, u[i]),
                                   rtol=1e-14, atol=1e-16)


def test_validation_case_error_below_1e_10_over_6_s():
    run = simulate(VALIDATION, None, None, 1.0, 0.0, 1e-3, 6.0)
    theta, q = VALIDATION.free_response(run.t, 1.0, 0.0)
    assert np.max(np.abs(run.theta - theta)) <= 1e-10
    assert np.max(np.abs(run.q - q)) <= 1e-10
    # the paper's eq. (8)
    s, wd = 0.25, VALIDATION.damped_frequency
    eq8 = np.exp(-s * run.t) * (np.cos(wd * run.t) + s / wd * np.sin(wd * run.t))
    assert np.max(np.abs(run.theta - eq8)) <= 1e-10


def test_convergence_slope_is_four():
    result = convergence_study()
    assert result["slope"] == pytest.approx(4.0, abs=0.15)
    assert np.all(np.diff(result["error_at_T"]) < 0)


@pytest.mark.parametrize("c", [2 * math.sqrt(2), 4.0, 10.0])
def test_critical_and_overdamped_rk4_match_closed_forms(c):
    p = PitchPlant(1.0, c, 2.0)
    free = simulate(p, None, None, 1.0, 0.0, 1e-3, 6.0)
    np.testing.assert_allclose(free.theta, p.free_response(free.t, 1.0, 0.0)[0], atol=1e-10)
    step = simulate(p, Step(2.0, 1.0), None, 0.0, 0.0, 1e-3, 6.0)
    theta, q = p.step_response(step.t, 1.0, t_step=2.0)
    np.testing.assert_allclose(step.theta, theta, atol=1e-10)
    np.testing.assert_allclose(step.q, q, atol=1e-10)


def test_step_steady_state_is_u0_over_k():
    run = simulate(PitchPlant(1.0, 4.0, 2.0), Step(2.0, 1.0), None, 0.0, 0.0, 1e-3, 60.0)
    assert run.theta[-1] == pytest.approx(0.5, abs=1e-9)


def test_stability_function_and_real_axis_limit():
    assert rk4_amplification(0) == 1
    assert abs(rk4_amplification(-2.785293563405282)) == pytest.approx(1.0, abs=1e-9)
    # λ = −1: the classical real-axis limit Δt ≈ 2.7853
    assert max_stable_dt([-1.0]) == pytest.approx(2.785293563405282, rel=1e-9)
    # λ = ±i: the imaginary-axis limit 2√2
    assert max_stable_dt([1j, -1j]) == pytest.approx(2 * math.sqrt(2), rel=1e-6)


def test_unstable_dt_is_refused_with_the_limit():
    p = PitchPlant(1.0, 0.5, 2.0)
    limit = check_dt(p, 0.001)
    assert abs(rk4_amplification(closed_loop_eigenvalues(p) * limit)).max() == pytest.approx(1.0, abs=1e-9)
    with pytest.raises(ParameterError, match=r"dt=2\.5 .*must be <="):
        check_dt(p, 2.5)
    # a stiff PD loop tightens the limit
    assert check_dt(p, 0.001, kp=400.0, kd=40.0) < limit
    with pytest.raises(ParameterError, match="dt"):
        check_dt(p, 0.2, kp=400.0, kd=40.0)
    with pytest.raises(ParameterError, match="dt"):
        check_dt(p, -1.0)


def test_rk4_past_the_limit_really_diverges():
    p = PitchPlant(1.0, 0.5, 2.0)
    limit = check_dt(p, 0.001)
    below = simulate(p, None, None, 1.0, 0.0, limit * 0.95, limit * 0.95 * 400)
    above = simulate(p, None, None, 1.0, 0.0, limit * 1.05, limit * 1.05 * 400)
    assert abs(below.theta[-1]) < 1.0 < abs(above.theta[-1])
