"""Classical RK4 (study §2.2), its exact linear form for this plant, and its stability.

With the moment u held over a step, one RK4 step of the linear plant x' = A x + B u
is exactly the fixed map x_{n+1} = Φ x_n + Γ u_n with h = Δt,

    Φ = I + hA + (hA)²/2 + (hA)³/6 + (hA)⁴/24,
    Γ = h (I + hA/2 + (hA)²/6 + (hA)³/24) B,

the same numbers as k1..k4 to rounding, with far fewer flops. ``Stepper.step`` is the
one step function: the plant node and the offline engine both call it.
"""

import math

import numpy as np

from ..base.validation import ParameterError, positive


def rk4_step(f, t, x, u, dt):
    """One classical RK4 step of x' = f(t, x, u) with u held over [t, t + dt]."""
    x = np.asarray(x, dtype=float)
    k1 = f(t, x, u)
    k2 = f(t + dt / 2, x + dt / 2 * k1, u)
    k3 = f(t + dt / 2, x + dt / 2 * k2, u)
    k4 = f(t + dt, x + dt * k3, u)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def rk4_amplification(z):
    """Stability function R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 (eq. 6)."""
    z = np.asarray(z, dtype=complex)
    return 1 + z + z ** 2 / 2 + z ** 3 / 6 + z ** 4 / 24


def rk4_map(a, b, dt):
    """(Φ, Γ) of one RK4 step for x' = A x + B u with u held (see module doc)."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ha = dt * a
    eye = np.eye(a.shape[0])
    ha2 = ha @ ha
    ha3 = ha2 @ ha
    phi = eye + ha + ha2 / 2 + ha3 / 6 + ha3 @ ha / 24
    gamma = dt * (eye + ha / 2 + ha2 / 6 + ha3 / 24) @ b
    return phi, gamma


def _ray_limit(lam):
    """Largest h ≥ 0 with |R(λ h)| ≤ 1 on [0, h] for one eigenvalue λ (inf if none binds)."""
    if lam == 0:
        return math.inf
    if lam.real > 0:
        return 0.0
    scale = 1.0 / abs(lam)
    grid = np.linspace(0.0, 3.2 * scale, 3201)[1:]
    bad = np.abs(rk4_amplification(lam * grid)) > 1.0 + 1e-12
    if not bad.any():
        return math.inf
    hi = grid[np.argmax(bad)]
    lo = hi - grid[0]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if abs(rk4_amplification(lam * mid)) > 1.0 + 1e-12:
            hi = mid
        else:
            lo = mid
    return lo


def max_stable_dt(eigenvalues):
    """Largest Δt for which every eigenvalue λ has |R(λ Δt)| ≤ 1 (inf if unbounded).

    Returns 0 when an eigenvalue has Re λ > 0: the ODE itself is unstable, so no Δt is
    stable in this sense; such plants are integrated without a stability limit.
    """
    limits = [_ray_limit(complex(lam)) for lam in np.atleast_1d(eigenvalues)]
    return min(limits) if limits else math.inf


def closed_loop_eigenvalues(plant, kp=0.0, kd=0.0):
    """Eigenvalues of I θ'' + (c + Kd) θ' + (k + Kp) θ = 0 (PD loop, continuous)."""
    return np.roots([plant.inertia, plant.damping + kd, plant.stiffness + kp]).astype(complex)


def check_dt(plant, dt, kp=0.0, kd=0.0):
    """Validate Δt for RK4 on the (closed-loop) eigenvalues; returns the stable limit.

    Raises ParameterError naming ``dt`` when |R(λ Δt)| > 1 for a stable eigenvalue.
    Plants with an unstable eigenvalue (Re λ > 0) are not limited.
    """
    dt = positive("dt", dt)
    eig = closed_loop_eigenvalues(plant, kp, kd)
    if np.any(eig.real > 0):
        return math.inf
    limit = max_stable_dt(eig)
    if dt > limit:
        raise ParameterError(
            "dt", dt,
            f"must be <= {limit:.6g} s: RK4 is unstable (|R(λΔt)| > 1) for eigenvalues "
            f"{', '.join(f'{e:.4g}' for e in eig)}")
    return limit


class Stepper:
    """The one RK4 step of the plant with the moment held: ``step(θ, q, u) -> (θ, q)``."""

    __slots__ = ("plant", "dt", "_c")

    def __init__(self, plant, dt):
        self.plant = plant
        self.dt = positive("dt", dt)
        self._c = tuple(float(v) for v in rk4_coefficients(plant.inertia, plant.damping, plant.stiffness, self.dt))

    def step(self, theta, q, moment):
        """Advance (θ [rad], q [rad/s]) by Δt with moment u [N·m] held."""
        p00, p01, p10, p11, g0, g1 = self._c
        return (p00 * theta + p01 * q + g0 * moment,
                p10 * theta + p11 * q + g1 * moment)


def rk4_coefficients(inertia, damping, stiffness, dt):
    """(Φ00, Φ01, Φ10, Φ11, Γ0, Γ1) of one RK4 step, elementwise over broadcast arrays.

    The entries of ``rk4_map`` for A = [[0, 1], [−k/I, −c/I]], B = [0, 1/I], computed entry
    by entry, so a member's coefficients are the same bits whatever batch it is in (the
    scalar Stepper, BatchStepper and the sweep kernel all use this function). ``dt`` [s]
    may be an array too.
    """
    inertia, damping, stiffness, h = np.broadcast_arrays(
        np.asarray(inertia, float), np.asarray(damping, float), np.asarray(stiffness, float),
        np.asarray(dt, float))
    if not np.all(np.isfinite(inertia) & (inertia > 0)):
        raise ParameterError("inertia", inertia[~(np.isfinite(inertia) & (inertia > 0))][0],
                             "must be finite and > 0")
    for name, v in (("damping", damping), ("stiffness", stiffness)):
        if not np.all(np.isfinite(v)):
            raise ParameterError(name, v[~np.isfinite(v)][0], "must be finite")
    if not np.all(np.isfinite(h) & (h > 0)):
        raise ParameterError("dt", h[~(np.isfinite(h) & (h > 0))][0], "must be > 0")
    a10 = -stiffness / inertia
    a11 = -damping / inertia
    b1 = 1.0 / inertia
    # Powers of hA for A = [[0, 1], [a10, a11]], entry by entry.
    m = [np.zeros_like(a10), np.ones_like(a10) * h, h * a10, h * a11]
    p = [np.ones_like(a10), np.zeros_like(a10), np.zeros_like(a10), np.ones_like(a10)]
    s = [np.ones_like(a10), np.zeros_like(a10), np.zeros_like(a10), np.ones_like(a10)]
    power = p
    for cp, cs in ((1.0, 1 / 2), (1 / 2, 1 / 6), (1 / 6, 1 / 24), (1 / 24, 0.0)):
        power = [power[0] * m[0] + power[1] * m[2], power[0] * m[1] + power[1] * m[3],
                 power[2] * m[0] + power[3] * m[2], power[2] * m[1] + power[3] * m[3]]
        p = [pi + cp * wi for pi, wi in zip(p, power)]
        s = [si + cs * wi for si, wi in zip(s, power)]
    return tuple(np.asarray(v, order="C") for v in (*p, h * s[1] * b1, h * s[3] * b1))


class BatchStepper:
    """RK4 map over arrays of plants (same Δt): in-place ``step(θ, q, u)`` on float arrays."""

    def __init__(self, inertia, damping, stiffness, dt):
        self.dt = positive("dt", dt)
        self.p00, self.p01, self.p10, self.p11, self.g0, self.g1 = rk4_coefficients(
            inertia, damping, stiffness, self.dt)
        self.shape = self.p00.shape
        self._tmp = np.empty(self.shape)
        self._tmp2 = np.empty(self.shape)

    #: Members per inner pass: keeps the working set of one pass in cache.
    CHUNK = 8192

    def step(self, theta, q, moment):
        """Advance arrays θ, q in place by Δt with moment array (or scalar) held."""
        n = theta.size
        if n <= self.CHUNK:
            self._step(self.p00, self.p01, self.p10, self.p11, self.g0, self.g1,
                       theta, q, moment, self._tmp, self._tmp2)
            return
        flat = [a.reshape(-1) for a in (self.p00, self.p01, self.p10, self.p11, self.g0, self.g1)]
        th, qq, tmp, tmp2 = theta.reshape(-1), q.reshape(-1), self._tmp.reshape(-1), self._tmp2.reshape(-1)
        u = np.broadcast_to(moment, theta.shape).reshape(-1) if np.ndim(moment) else moment
        for lo in range(0, n, self.CHUNK):
            sl = slice(lo, lo + self.CHUNK)
            self._step(*(a[sl] for a in flat), th[sl], qq[sl], u[sl] if np.ndim(u) else u, tmp[sl], tmp2[sl])

    @staticmethod
    def _step(p00, p01, p10, p11, g0, g1, theta, q, moment, t1, t2):
        np.multiply(p10, theta, out=t1)
        np.multiply(p11, q, out=t2)
        t1 += t2
        np.multiply(g1, moment, out=t2)
        t1 += t2
        theta *= p00
        np.multiply(p01, q, out=t2)
        theta += t2
        np.multiply(g0, moment, out=t2)
        theta += t2
        q[...] = t1
