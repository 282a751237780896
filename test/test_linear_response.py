"""core.linear_response: the blocked evaluation of x_{k+1} = Φ x_k + Γ u_k gives the states of
the step-by-step recursion, to rounding, for stable, lightly damped, critically damped and
unstable RK4 maps and for every length around the block size."""

import math

import numpy as np
import pytest

from pitch_sim.core.integrator import rk4_map
from pitch_sim.core.linear_response import BLOCK, response


def recursion(phi, gamma, x0, u):
    x = [np.asarray(x0, float)]
    for uk in u:
        x.append(phi @ x[-1] + gamma * uk)
    return np.array(x)


def rk4_plant(inertia, damping, stiffness, dt=0.001):
    a = np.array([[0.0, 1.0], [-stiffness / inertia, -damping / inertia]])
    return rk4_map(a, np.array([0.0, 1.0 / inertia]), dt)


PLANTS = {"study": (1.0, 0.5, 2.0), "lightly damped": (1.0, 0.01, 50.0),
          "critically damped": (2.0, 2 * math.sqrt(2.0 * 3.0), 3.0), "unstable": (1.0, -0.3, 2.0)}


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("n", [0, 1, 2, BLOCK - 1, BLOCK, BLOCK + 1, 3 * BLOCK, 10_000])
def test_blocked_response_equals_the_recursion(plant, n):
    phi, gamma = rk4_plant(*PLANTS[plant])
    rng = np.random.default_rng(n)
    u = rng.normal(size=n) + np.sign(np.sin(0.003 * np.arange(n)))
    x0 = (0.1, -0.2)
    want, got = recursion(phi, gamma, x0, u), response(phi, gamma, x0, u)
    assert got.shape == (n + 1, 2)
    assert np.array_equal(got[0], x0)
    scale = np.max(np.abs(want), axis=0)
    assert np.all(np.abs(got - want) <= 1e-13 * scale), np.max(np.abs(got - want) / scale)


def test_any_block_size_gives_the_same_states():
    phi, gamma = rk4_plant(*PLANTS["study"])
    u = np.random.default_rng(7).normal(size=1000)
    want = recursion(phi, gamma, (0.0, 0.0), u)
    for block in (1, 7, 64, 999, 1000, 5000):
        assert np.allclose(response(phi, gamma, (0.0, 0.0), u, block=block), want, rtol=0, atol=1e-14)
