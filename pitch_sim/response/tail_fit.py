"""θ_final estimated from data: the fixed point of a linear model fitted to the decaying tail.

The tail is the part of the post-step window where the input is constant (from ``start``).
It is decimated to about FIT_SAMPLES block means per fit (blocks of s samples, step h = s·Δt)
so that one step changes the state by a well-resolved amount and sensor noise averages down
(block means of a linear recursion obey the same recursion with Φ^s), and fitted by least
squares with the model

    x_{k+1} = Σ_{i<p} Φ_i x_{k−i} + c,   x = [θ, q],   order p = 1, else 2,

which is exact for a linear loop with a constant input when p = 1 (p = 2 absorbs one more
state, e.g. an integrator in an external controller). Its fixed point x* = (I − ΣΦ_i)⁻¹ c
gives θ*. A nonlinear loop is linear near its equilibrium, so the tail fit finds it too.

Fits on the last half (the estimate), the whole and the last quarter of the tail. The
uncertainty [rad] is max(σ_δ, the spread of θ* over the three fits), σ_δ the delta-method
standard error of θ* from the residual covariance. Trusted when, for every fit, the
fitted loop decays (companion-matrix spectral radius < 1), the residual of θ is at most
RESIDUAL_LIMIT of the RMS one-step change of θ, and the uncertainty is at most
TRUST_FRACTION of the response's size max(|θ* − θ(start)|, max|θ − θ*|): half the 2 %
settling band, so the band around θ* is where the data put it. A tail already constant to
CONSTANT_RTOL of that size gives its mean, uncertainty = its range.
"""

import math
from dataclasses import dataclass

import numpy as np

FIT_SAMPLES = 100
MIN_SAMPLES = 12
RESIDUAL_LIMIT = 0.05
TRUST_FRACTION = 0.01
CONSTANT_RTOL = 1e-9


@dataclass(frozen=True)
class TailFit:
    """value θ* [rad], uncertainty [rad], trusted (passes the trust test), a one-line note."""

    value: float
    uncertainty: float
    trusted: bool
    note: str


def _fit(x, order):
    """(θ*, σ_δ, spectral radius, relative θ residual) of the order-p model on states x (n, 2)."""
    n = x.shape[0]
    lags = [x[order - 1 - i:n - 1 - i] for i in range(order)]
    design = np.hstack(lags + [np.ones((n - order, 1))])
    target = x[order:]
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    residual = target - design @ coef
    blocks = [coef[2 * i:2 * i + 2].T for i in range(order)]
    gap = np.eye(2) - sum(blocks)
    fixed = np.linalg.solve(gap, coef[-1])
    companion = np.zeros((2 * order, 2 * order))
    companion[:2] = np.hstack(blocks)
    companion[2:, :-2] = np.eye(2 * (order - 1))
    radius = float(np.max(np.abs(np.linalg.eigvals(companion))))
    # δθ* = wᵀ δB z*, w = (I − ΣΦ)⁻ᵀ e₁, z* = [x*, …, x*, 1]: Var = (wᵀ S w)(z*ᵀ (XᵀX)⁻¹ z*)
    dof = max(1, design.shape[0] - design.shape[1])
    cov = residual.T @ residual / dof
    w = np.linalg.solve(gap.T, [1.0, 0.0])
    z = np.concatenate([fixed] * order + [[1.0]])
    var = float(w @ cov @ w) * float(z @ np.linalg.pinv(design.T @ design) @ z)
    change = math.sqrt(float(np.mean(np.diff(x[:, 0]) ** 2)))
    rel_residual = math.sqrt(float(np.mean(residual[:, 0] ** 2))) / change if change > 0 else math.inf
    return float(fixed[0]), math.sqrt(max(var, 0.0)), radius, rel_residual


def estimate(t, theta, q, start):
    """TailFit of θ* from the samples with t ≥ start (module doc)."""
    t, theta, q = (np.asarray(v, float) for v in (t, theta, q))
    keep = t >= start - 1e-9
    th, qq = theta[keep], q[keep]
    n = th.size
    if n < 2 * MIN_SAMPLES:
        return TailFit(float(theta[-1]), math.inf, False, f"{n} samples after the input is constant, too few to fit")
    size = float(np.max(np.abs(th - th[-1])))
    half = th[n // 2:]
    spread = float(np.max(half) - np.min(half))
    if spread <= CONSTANT_RTOL * max(size, 1e-300):
        return TailFit(float(np.mean(half)), spread, True,
                       f"tail constant to {spread:.2g} rad over its last {t[-1] - t[keep][n // 2]:.3g} s: its mean")
    stride = max(1, (n // 2) // FIT_SAMPLES)
    windows = {"half": n // 2, "whole": 0, "quarter": 3 * n // 4}
    problem = "the fitted tail is not a decaying linear response"
    for order in (1, 2):
        fits = {}
        try:
            for name, first in windows.items():
                blocks = (n - first) // stride
                x = np.column_stack([th[first:first + blocks * stride], qq[first:first + blocks * stride]])
                x = x.reshape(blocks, stride, 2).mean(axis=1)
                if x.shape[0] < MIN_SAMPLES + order:
                    break
                fits[name] = _fit(x, order)
        except np.linalg.LinAlgError:
            continue
        if len(fits) < len(windows):
            problem = f"too few samples at stride {stride}"
            break
        value, sigma = fits["half"][0], fits["half"][1]
        values = [f[0] for f in fits.values()]
        uncertainty = max(sigma, max(values) - min(values))
        scale = max(abs(value - float(th[0])), float(np.max(np.abs(th - value))))
        radius = max(f[2] for f in fits.values())
        residual = max(f[3] for f in fits.values())
        note = (f"tail fit from t = {t[keep][0]:.6g} s (order {order}, step {stride * (t[1] - t[0]):.3g} s, "
                f"spectral radius {radius:.4f}, residual {residual:.1e}): θ* = {value:.6g} ± {uncertainty:.2g} rad")
        if radius < 1.0 and residual <= RESIDUAL_LIMIT and uncertainty <= TRUST_FRACTION * scale:
            return TailFit(value, uncertainty, True, note)
        problem = note + (", not decaying" if radius >= 1.0 else ", residual too large" if residual > RESIDUAL_LIMIT
                          else f", uncertainty over {TRUST_FRACTION:.0%} of the response")
    return TailFit(float(theta[-1]), math.inf, False, problem)
