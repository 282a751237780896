"""Plant parameters, derived quantities, regimes and closed forms (checked against expm)."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from pitch_sim.base.validation import ParameterError
from pitch_sim.core.model import CRITICAL, MARGINAL, OVERDAMPED, UNDERDAMPED, UNSTABLE, PitchPlant

STUDY_C = (0.2, 0.5, 1.0, 1.5, 2.0, 4.0, 10.0)


def test_derived_quantities_of_study_plant():
    p = PitchPlant(1.0, 0.5, 2.0)
    assert p.natural_frequency == pytest.approx(math.sqrt(2.0), rel=1e-15)
    assert p.damping_ratio == pytest.approx(0.5 / (2 * math.sqrt(2.0)), rel=1e-15)
    assert p.decay_rate == pytest.approx(0.25, rel=1e-15)
    assert p.damped_frequency == pytest.approx(math.sqrt(2.0 - 0.0625), rel=1e-15)
    assert p.critical_damping == pytest.approx(2 * math.sqrt(2.0), rel=1e-15)


@pytest.mark.parametrize("c, regime", [(0.2, UNDERDAMPED), (2.0, UNDERDAMPED), (2 * math.sqrt(2), CRITICAL),
                                       (4.0, OVERDAMPED), (10.0, OVERDAMPED)])
def test_regimes_follow_zeta_not_the_papers_labels(c, regime):
    assert PitchPlant(1.0, c, 2.0).regime() == regime


def test_unstable_and_marginal_regimes_need_permission():
    assert PitchPlant(1.0, -0.1, 2.0, allow_unstable=True).regime() == UNSTABLE
    assert PitchPlant(1.0, 0.5, -2.0, allow_unstable=True).regime() == UNSTABLE
    assert PitchPlant(1.0, 0.5, 0.0).regime() == MARGINAL


@pytest.mark.parametrize("kwargs, name, rule", [
    (dict(inertia=0.0), "inertia", "> 0"),
    (dict(inertia=-1.0), "inertia", "> 0"),
    (dict(inertia=math.nan), "inertia", "finite"),
    (dict(damping=math.inf), "damping", "finite"),
    (dict(damping=-0.5), "damping", "allow_unstable"),
    (dict(stiffness=-2.0), "stiffness", "allow_unstable"),
    (dict(stiffness="abc"), "stiffness", "real number"),
])
def test_bad_parameters_name_parameter_value_and_rule(kwargs, name, rule):
    with pytest.raises(ParameterError) as err:
        PitchPlant(**kwargs)
    assert err.value.name == name
    assert name in str(err.value) and rule in str(err.value)


def _expm_response(p, t, x0, moment=0.0):
    a, b = p.state_matrices()
    xss = np.array([p.steady_state(moment), 0.0]) if moment else np.zeros(2)
    return np.array([expm(a * ti) @ (np.asarray(x0) - xss) + xss for ti in t]).T


@pytest.mark.parametrize("c", STUDY_C + (2 * math.sqrt(2), 0.0))
@pytest.mark.parametrize("x0", [(1.0, 0.0), (0.0, 1.0), (-0.3, 0.7)])
def test_free_response_matches_matrix_exponential(c, x0):
    p = PitchPlant(1.3, c, 2.0)
    t = np.linspace(0.0, 8.0, 41)
    theta, q = p.free_response(t, *x0)
    ref = _expm_response(p, t, x0)
    np.testing.assert_allclose(theta, ref[0], atol=1e-12)
    np.testing.assert_allclose(q, ref[1], atol=1e-12)


@pytest.mark.parametrize("c", [0.5, 2 * math.sqrt(2), 4.0, 10.0])
def test_step_response_is_free_response_then_forced(c):
    p = PitchPlant(1.0, c, 2.0)
    t = np.linspace(0.0, 12.0, 121)
    theta, q = p.step_response(t, 1.0, t_step=2.0, theta0=0.1, q0=-0.2)
    before = t < 2.0
    np.testing.assert_allclose(theta[before], p.free_response(t[before], 0.1, -0.2)[0], atol=1e-14)
    x2 = _expm_response(p, [2.0], (0.1, -0.2))[:, 0]
    after = _expm_response(p, t[~before] - 2.0, x2, moment=1.0)
    np.testing.assert_allclose(theta[~before], after[0], atol=1e-12)
    np.testing.assert_allclose(q[~before], after[1], atol=1e-12)


def test_overdamped_closed_form_is_finite_for_long_times():
    theta, q = PitchPlant(1.0, 10.0, 2.0).free_response(np.array([500.0, 5000.0]), 1.0, 0.0)
    assert np.all(np.isfinite(theta)) and np.all(np.isfinite(q))
    assert theta[0] == pytest.approx(math.exp((-5 + math.sqrt(23)) * 500) * (5 + math.sqrt(23)) / (2 * math.sqrt(23)), rel=1e-9)


def test_steady_state_needs_stiffness():
    assert PitchPlant(1.0, 0.5, 2.0).steady_state(1.0) == 0.5
    with pytest.raises(ParameterError, match="stiffness"):
        PitchPlant(1.0, 0.5, 0.0).steady_state(1.0)
