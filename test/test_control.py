"""PD law of eq. (4): values, closed-loop ζ and steady state, saturation, feed-forward, integral."""

import math

import numpy as np
import pytest

from pitch_sim.base.validation import ParameterError
from pitch_sim.core.control import PDController
from pitch_sim.core.inputs import Step
from pitch_sim.core.model import PitchPlant
from pitch_sim.response.metrics import step_metrics
from pitch_sim.sim.engine import simulate

PLANT = PitchPlant(1.0, 0.5, 2.0)


def test_eq4_value():
    law = PDController(kp=4.0, kd=1.0, theta_ref=0.2)
    assert law.moment(0.05, -0.3) == pytest.approx(4.0 * 0.15 + 0.3, rel=1e-15)


def test_closed_loop_damping_ratio_and_offset():
    law = PDController(kp=4.0, kd=1.0, theta_ref=0.2)
    zeta, wn, gain = law.closed_loop(PLANT)
    assert zeta == pytest.approx((0.5 + 1.0) / (2 * math.sqrt(1.0 * (2.0 + 4.0))), rel=1e-15)
    assert wn == pytest.approx(math.sqrt(6.0), rel=1e-15)
    assert gain == pytest.approx(4.0 / 6.0, rel=1e-15)


def test_pd_tracking_overshoot_and_plain_pd_offset():
    """θ_ref step: OS matches exp(−ζ_cl π/√(1−ζ_cl²)) and θ_ss = Kp θ_ref/(k + Kp)."""
    law = PDController(kp=4.0, kd=1.0, theta_ref=0.2)
    zeta, wn, _ = law.closed_loop(PLANT)
    run = simulate(PLANT, None, law, 0.0, 0.0, 1e-4, 40.0)
    theta_ss = 4.0 * 0.2 / (2.0 + 4.0)
    assert run.theta[-1] == pytest.approx(theta_ss, abs=1e-9)
    m = step_metrics(run.t, run.theta, 0.0, reference=0.2)
    assert m.steady_state_error == pytest.approx(0.2 - theta_ss, abs=1e-9)
    # u is held over each step (zero-order hold): the sampled loop is within O(Δt) of continuous.
    assert m.overshoot == pytest.approx(100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)), rel=2e-3)
    assert m.peak_time == pytest.approx(math.pi / (wn * math.sqrt(1 - zeta ** 2)), rel=2e-3)


def test_feedforward_removes_the_offset():
    law = PDController(kp=4.0, kd=1.0, theta_ref=0.2, feedforward_stiffness=PLANT.stiffness)
    run = simulate(PLANT, None, law, 0.0, 0.0, 1e-3, 40.0)
    assert run.theta[-1] == pytest.approx(0.2, abs=1e-9)


def test_pd_rejects_step_disturbance_with_offset_u0_over_k_plus_kp():
    run = simulate(PLANT, Step(2.0, 1.0), PDController(4.0, 1.0), 0.0, 0.0, 1e-3, 40.0)
    assert run.theta[-1] == pytest.approx(1.0 / 6.0, abs=1e-9)


def test_saturation_bounds_the_moment():
    law = PDController(kp=100.0, kd=0.0, theta_ref=1.0, moment_limit=2.5)
    assert law.moment(0.0, 0.0) == 2.5
    assert law.moment(2.0, 0.0) == -2.5
    run = simulate(PLANT, None, law, 0.0, 0.0, 1e-3, 5.0)
    assert np.max(np.abs(run.moment)) == 2.5


def test_integral_removes_offset_and_antiwindup_limits_it():
    law = PDController(kp=4.0, kd=2.0, theta_ref=0.2, ki=2.0)
    run = simulate(PLANT, None, law, 0.0, 0.0, 1e-3, 60.0)
    assert run.theta[-1] == pytest.approx(0.2, abs=1e-6)
    clamped = PDController(kp=4.0, kd=2.0, theta_ref=0.2, ki=2.0, integral_limit=0.1)
    simulate(PLANT, None, clamped, 0.0, 0.0, 1e-3, 60.0)
    assert abs(clamped.ki * clamped.integral) == pytest.approx(0.1, rel=1e-12)


def test_conditional_integration_freezes_while_saturated():
    law = PDController(kp=1.0, kd=0.0, theta_ref=10.0, ki=1.0, moment_limit=1.0)
    for _ in range(100):
        law.moment(0.0, 0.0, 0.01)
    assert law.integral == 0.0


def test_configure_is_all_or_nothing():
    law = PDController(4.0, 1.0)
    with pytest.raises(ParameterError, match="ki=-1"):
        law.configure(kp=9.0, ki=-1.0)
    assert law.kp == 4.0 and law.ki == 0.0
    with pytest.raises(ParameterError, match="moment_limit"):
        PDController(moment_limit=0.0)
    with pytest.raises(ParameterError, match="kd"):
        PDController(kd=math.nan)
