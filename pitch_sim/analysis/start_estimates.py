"""Start values of (I, c, k, b) for ``identification``'s output-error fit, by linear least squares.

Two regressions, each a start only (both are biased by sensor noise on θ and q, the regressors;
the output-error fit that follows is not):

* the discrete-time equation error (``discrete_map``): the sampled map x_{n+1} = Φ x_n + Γ u_n
  (+ g) at the log's Δt, converted to I, c, k, b through the inverse of the RK4 polynomial —
  exact on noise-free data of the model, whatever the plant's speed;
* the continuous equation error (``equation_error``): u = I q̇ + c q + k θ − b with q̇ from a
  smoothed central difference (``smoothed_derivative``), whose 0.02 s smoothing blurs a plant
  whose period is a few tens of samples.

``start_candidates`` lists those that give a plant. Units: I [kg·m²], c [N·m·s/rad],
k [N·m/rad], b [N·m]. ROS-free (numpy only).
"""

import math

import numpy as np

#: Largest direct moving-average sum (samples × window) of ``smoothed_derivative``.
CONVOLVE_OPS = 1 << 30


def smoothed_derivative(x, dt, half_width):
    """Central difference over ±half_width samples of a moving average (same length). The
    window is at most the data (half_width ≤ (len(x) − 1) // 2: a wider one only repeats the
    edge values); a window whose direct sum would cost more than CONVOLVE_OPS operations is a
    difference of cumulative sums (O(len(x)) whatever the width; the same average to rounding)."""
    x = np.asarray(x, float)
    w = max(1, min(int(half_width), (x.size - 1) // 2))
    padded = np.pad(x, w, mode="edge")
    if x.size * (2 * w + 1) <= CONVOLVE_OPS:
        xs = np.convolve(padded, np.ones(2 * w + 1) / (2 * w + 1), mode="valid")
    else:
        sums = np.concatenate([[0.0], np.cumsum(padded)])
        xs = (sums[2 * w + 1:] - sums[:-2 * w - 1]) / (2 * w + 1)
    d = np.empty_like(xs)
    d[w:-w] = (xs[2 * w:] - xs[:-2 * w]) / (2 * w * dt)
    d[:w] = d[w]
    d[-w:] = d[-w - 1]
    return xs, d


def regression_half_width(n, dt):
    """Half width [samples] of the start regression's smoothing: 0.02 s, at least 2 samples and
    at most (n − 1) // 8, so that the regression keeps at least half of the n samples (a 6000-
    sample log at Δt = 1e-7 s would otherwise ask for a window of 400,001 samples)."""
    return max(2, min(int(round(min(0.02 / dt, float(n)))), (n - 1) // 8))


def equation_error(series, fit_bias=True):
    """Start values (I, c, k, b) from u = I q̇ + c q + k θ − b (linear least squares)."""
    dt = series.dt
    w = regression_half_width(series.t.size, dt)
    q_s, qdot = smoothed_derivative(series.q, dt, w)
    th_s, _ = smoothed_derivative(series.theta, dt, w)
    u_s, _ = smoothed_derivative(series.moment[:-1], dt, w)
    sl = slice(2 * w, series.t.size - 1 - 2 * w)
    cols = [qdot[sl], q_s[sl], th_s[sl]]
    if fit_bias:
        cols.append(-np.ones(qdot[sl].size))
    x, *_ = np.linalg.lstsq(np.column_stack(cols), u_s[sl], rcond=None)
    return {"inertia": float(x[0]), "damping": float(x[1]), "stiffness": float(x[2]),
            "bias": float(x[3]) if fit_bias else 0.0}


def _rk4_inverse(phi):
    """Z with Φ = I + Z + Z²/2 + Z³/6 + Z⁴/24 (one RK4 step of x' = (Z/h) x), the branch nearest
    the matrix logarithm, through the eigen-decomposition of Φ; None when Φ has none that is
    usable (a defective or singular Φ, a Z that is not real)."""
    mu, vec = np.linalg.eig(phi)
    if not np.all(np.isfinite(mu)) or np.any(mu == 0) or np.linalg.cond(vec) > 1e8:
        return None
    z = []
    for m in mu:
        roots = np.roots([1 / 24, 1 / 6, 1 / 2, 1.0, 1.0 - m])
        z.append(roots[np.argmin(np.abs(roots - np.log(complex(m))))])
    big = vec @ np.diag(z) @ np.linalg.inv(vec)
    if np.max(np.abs(big.imag)) > 1e-6 * max(np.max(np.abs(big.real)), 1e-300):
        return None
    return big.real


def discrete_map(parts, dt, fit_bias=True):
    """Start values (I, c, k, b) from the sampled map x_{n+1} = Φ x_n + Γ u_n (+ g) fitted by
    linear least squares over the consecutive samples of ``parts`` (in state units scaled to 1),
    then Z = h A from the inverse of the RK4 polynomial (``_rk4_inverse``), A's last row
    −(k, c)/I, 1/I from Γ = h (I + Z/2 + Z²/6 + Z³/24) B/I and b from g = Γ b. Exact on noise-free
    data of the model at its Δt; biased by sensor noise (errors in the regressors), so a start
    only. None when the regression gives no plant (I ≤ 0, a non-finite value)."""
    xs = [np.column_stack([p.theta[:-1], p.q[:-1], p.moment[:-1]]) for p in parts]
    ys = [np.column_stack([p.theta[1:], p.q[1:]]) for p in parts]
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    if fit_bias:
        x = np.column_stack([x, np.ones(x.shape[0])])
    scale = np.max(np.abs(x), axis=0)
    scale[:2] = np.maximum(scale[:2], np.max(np.abs(y), axis=0))
    if not np.all(np.isfinite(scale)) or np.any(scale[:3] == 0) or x.shape[0] < 2 * x.shape[1]:
        return None
    scale[scale == 0] = 1.0
    with np.errstate(all="ignore"):
        coef, *_ = np.linalg.lstsq(x / scale, y / scale[:2], rcond=None)
        # In the scaled state x̃ = D⁻¹ x (D = diag of the θ, q scales): x̃' = Φ̃ x̃ + ..., Φ̃ = D⁻¹ Φ D.
        phi_s = coef[:2].T
        z_s = _rk4_inverse(phi_s) if np.all(np.isfinite(phi_s)) else None
        if z_s is None:
            return None
        d = scale[:2]
        z = z_s * d[:, None] / d[None, :]  # Z = D Z̃ D⁻¹
        a = z / dt
        gamma = coef[2] * d / scale[2]  # Γ in state units per N·m
        s_col = dt * (np.eye(2) + z / 2 + z @ z / 6 + z @ z @ z / 24) @ np.array([0.0, 1.0])
        inv_i = float(np.dot(s_col / d, gamma / d) / np.dot(s_col / d, s_col / d))
        if not (math.isfinite(inv_i) and inv_i > 0):
            return None
        inertia = 1.0 / inv_i
        start = {"inertia": inertia, "damping": float(-a[1, 1] * inertia), "stiffness": float(-a[1, 0] * inertia),
                 "bias": 0.0}
        if fit_bias:
            g = coef[3] * d
            start["bias"] = float(np.dot(g / d, gamma / d) / np.dot(gamma / d, gamma / d))
    return start if all(math.isfinite(v) for v in start.values()) else None


#: The start when no regression gives one: the study's plant.
DEFAULT_START = {"inertia": 1.0, "damping": 0.5, "stiffness": 2.0, "bias": 0.0}


def start_candidates(parts, dt, fit_bias):
    """[(method, {I, c, k, b})] the fit may start from: the discrete map over all runs
    (``discrete_map``), the continuous regression on the longest run (``equation_error``, from 60
    samples), and the study's plant when neither gives a plant (I > 0, finite values)."""
    out = []
    start = discrete_map(parts, dt, fit_bias)
    if start is not None and start["inertia"] > 1e-9:
        out.append(("discrete map", start))
    longest = max(parts, key=lambda p: p.t.size)
    if longest.t.size >= 60:
        with np.errstate(all="ignore"):
            start = equation_error(longest, fit_bias)
        if all(math.isfinite(v) for v in start.values()) and start["inertia"] > 1e-9:
            out.append(("continuous regression", start))
    if not out:
        out.append(("the study's plant", dict(DEFAULT_START)))
    return out
