"""The sampled closed loop as one linear map, against the engine's step-by-step loop."""

import numpy as np
import pytest

from pitch_sim.base.validation import ParameterError
from pitch_sim.core import closed_loop
from pitch_sim.core.control import PDController
from pitch_sim.core.inputs import Step
from pitch_sim.core.integrator import Stepper, rk4_map
from pitch_sim.core.model import PitchPlant
from pitch_sim.sim.engine import simulate


def iterate(big_m, big_n, s0, w, steps):
    s = np.array(s0, float)
    out = [s.copy()]
    for _ in range(steps):
        s = big_m @ s + big_n @ w
        out.append(s.copy())
    return np.array(out)


def test_plant_step_map_is_rk4_map():
    p = PitchPlant(1.7, 0.3, 2.5)
    phi, gamma = closed_loop.plant_step_map(p.inertia, p.damping, p.stiffness, 0.01)
    ref_phi, ref_gamma = rk4_map(*p.state_matrices(), 0.01)
    np.testing.assert_allclose(phi, ref_phi, rtol=1e-15, atol=1e-17)
    np.testing.assert_allclose(gamma, ref_gamma, rtol=1e-15, atol=1e-17)


@pytest.mark.parametrize("kp, kd, ki", [(4.0, 1.0, 0.0), (8.0, 2.0, 1.5), (0.0, 0.0, 0.0)])
def test_map_follows_the_engine(kp, kd, ki):
    plant = PitchPlant(1.0, 0.5, 2.0)
    dt, ref, u0 = 0.001, 0.2, 1.0
    law = PDController(kp=kp, kd=kd, ki=ki, theta_ref=ref)
    run = simulate(plant, Step(0.0, u0), law, theta0=0.1, q0=-0.3, dt=dt, duration=2.0)
    big_m, big_n = closed_loop.loop_map(1.0, 0.5, 2.0, dt, kp, kd, ki)
    # s_0 = [θ0, q0, z_{-1}] with z_{-1} chosen so that z_0 = 0 (the engine's first gap is 0)
    s = iterate(big_m, big_n, [0.1, -0.3, -dt * (ref - 0.1)], np.array([ref, u0]), 2000)
    np.testing.assert_allclose(s[:, 0], run.theta, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s[:, 1], run.q, rtol=0, atol=1e-12)


def test_held_map_is_m_steps_with_the_moment_held():
    p = PitchPlant(1.0, 0.5, 2.0)
    phi, gamma = closed_loop.plant_step_map(1.0, 0.5, 2.0, 0.002)
    phi_m, gamma_m = closed_loop.held_map(phi, gamma, 7)
    step = Stepper(p, 0.002).step
    th, q = 0.3, -0.2
    for _ in range(7):
        th, q = step(th, q, 1.5)
    np.testing.assert_allclose(phi_m @ [0.3, -0.2] + gamma_m * 1.5, [th, q], rtol=1e-13)


def test_dc_gain_is_the_loop_equilibrium():
    g_ref, g_d = closed_loop.dc_gain(1.0, 0.5, 2.0, kp=4.0, kd=1.0)
    assert g_ref == pytest.approx(4.0 / 6.0, rel=1e-15)
    assert g_d == pytest.approx(1.0 / 6.0, rel=1e-15)  # the study's PD: U0 / (k + Kp) = 1/6
    g_ref, g_d = closed_loop.dc_gain(1.0, 0.5, 2.0, kp=4.0, kd=1.0, ki=2.0)
    assert g_ref == pytest.approx(1.0, rel=1e-14) and g_d == pytest.approx(0.0, abs=1e-15)
    g_ref, g_d = closed_loop.dc_gain(1.0, 0.5, 2.0)  # open loop: θ_ss = d / k
    assert g_d == pytest.approx(0.5, rel=1e-15)
    g_ref, g_d = closed_loop.dc_gain(1.0, 0.5, 0.0)  # k = 0, no controller: no equilibrium
    assert np.isnan(g_d)
    # fixed point of the discrete map equals the DC gain (RK4 keeps equilibria)
    big_m, big_n = closed_loop.loop_map(1.0, 0.5, 2.0, 0.01, 4.0, 1.0, 0.0, control_period=5)
    s = np.linalg.solve(np.eye(3) - big_m, big_n @ [0.2, 1.0])
    assert s[0] == pytest.approx(4.0 / 6.0 * 0.2 + 1.0 / 6.0, rel=1e-12)


def test_stability_and_broadcasting():
    kp = np.array([[4.0], [4.0]])
    period = closed_loop.spectral_radius(1.0, 0.5, 2.0, 0.001, kp, [1.0, 2500.0])
    assert period.shape == (2, 2)
    assert period[0, 0] < 1.0  # the study's loop at 1 kHz
    # Kd = 2500 at Δt = 1 ms (Kd·Δt/I > 2): the sampled derivative loop is unstable (continuous loop is not)
    assert period[0, 1] > 1.0
    assert closed_loop.is_stable(1.0, 0.5, 2.0, 0.001, 4.0, 1.0)
    with pytest.raises(ParameterError, match="control_period"):
        closed_loop.loop_map(1.0, 0.5, 2.0, 0.001, 4.0, 1.0, control_period=0)


@pytest.mark.parametrize("period", [1, 10, 37])
def test_engine_control_period_follows_the_map(period):
    """engine.simulate with control_period m: the law every m steps, held in between."""
    plant = PitchPlant(1.0, 0.5, 2.0)
    dt, ref = 0.001, 0.2
    law = PDController(kp=4.0, kd=1.0, ki=0.5, theta_ref=ref)
    run = simulate(plant, Step(0.0, 1.0), law, theta0=0.1, dt=dt, duration=3.7, control_period=period)
    big_m, big_n = closed_loop.loop_map(1.0, 0.5, 2.0, dt, 4.0, 1.0, 0.5, control_period=period)
    tc = period * dt
    s = iterate(big_m, big_n, [0.1, 0.0, -tc * (ref - 0.1)], np.array([ref, 1.0]), 3700 // period)
    np.testing.assert_allclose(s[:, 0], run.theta[::period], rtol=0, atol=1e-12)
    held = run.moment[: (run.moment.size // period) * period].reshape(-1, period)
    assert np.all(held == held[:, :1])  # zero-order hold between control instants


def test_control_period_is_validated():
    plant = PitchPlant()
    for bad in (0, 2.5, True, "x"):
        with pytest.raises(ParameterError, match="control_period"):
            simulate(plant, control_period=bad)
