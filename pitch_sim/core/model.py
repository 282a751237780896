"""Pitch-axis plant ``I·θ'' + c·θ' + k·θ = u`` and its closed-form solutions.

Units (SI, used everywhere in pitch_sim): θ in rad, q = θ' in rad/s, t in s,
inertia I_yy in kg·m², damping c in N·m·s/rad, stiffness k in N·m/rad,
moment u in N·m. A positive moment increases θ.

Negative damping (c < 0) feeds energy in (dynamic instability, e.g. flutter);
negative stiffness (k < 0) is a statically unstable airframe (relaxed
stability). Both are accepted only with ``allow_unstable`` set.
"""

import math
from dataclasses import dataclass

import numpy as np

from ..base.validation import ParameterError, finite, positive, setting

#: |ζ − 1| at or below this counts as critically damped.
CRITICAL_TOLERANCE = 1e-9

UNDERDAMPED = "underdamped"
CRITICAL = "critically damped"
OVERDAMPED = "overdamped"
MARGINAL = "marginal"
UNSTABLE = "unstable"


@dataclass(frozen=True)
class PitchPlant:
    """Plant parameters: inertia I_yy [kg·m²], damping c [N·m·s/rad], stiffness k [N·m/rad]."""

    inertia: float = 1.0
    damping: float = 0.5
    stiffness: float = 2.0
    allow_unstable: bool = False

    def __post_init__(self):
        object.__setattr__(self, "inertia", positive("inertia", self.inertia))
        object.__setattr__(self, "damping", finite("damping", self.damping))
        object.__setattr__(self, "stiffness", finite("stiffness", self.stiffness))
        if not self.allow_unstable:
            if self.damping < 0.0:
                raise ParameterError(
                    "damping", self.damping,
                    "must be >= 0 (negative damping is dynamically unstable; set allow_unstable "
                    f"to true to simulate it, e.g. {setting('allow_unstable', True)})")
            if self.stiffness < 0.0:
                raise ParameterError(
                    "stiffness", self.stiffness,
                    "must be >= 0 (negative stiffness is statically unstable; set allow_unstable "
                    f"to true to simulate it, e.g. {setting('allow_unstable', True)})")

    @property
    def decay_rate(self):
        """σ = c / (2 I) [1/s]."""
        return self.damping / (2.0 * self.inertia)

    @property
    def natural_frequency(self):
        """ω_n = √(k / I) [rad/s]; NaN when k < 0."""
        return math.sqrt(self.stiffness / self.inertia) if self.stiffness >= 0 else math.nan

    @property
    def critical_damping(self):
        """c_crit = 2 √(I k) [N·m·s/rad]; NaN when k < 0."""
        return 2.0 * math.sqrt(self.inertia * self.stiffness) if self.stiffness >= 0 else math.nan

    @property
    def damping_ratio(self):
        """ζ = c / (2 √(I k)); inf for k = 0 with c > 0, NaN for k < 0."""
        cc = self.critical_damping
        if cc == 0.0:
            return math.inf if self.damping > 0 else math.nan
        return self.damping / cc

    @property
    def damped_frequency(self):
        """ω_d = √(ω_n² − σ²) [rad/s] for ζ < 1, else 0."""
        lam = self.decay_rate ** 2 - self.stiffness / self.inertia
        return math.sqrt(-lam) if lam < 0 else 0.0

    def regime(self, tolerance=CRITICAL_TOLERANCE):
        """One of underdamped / critically damped / overdamped / marginal / unstable."""
        if self.damping < 0 or self.stiffness < 0:
            return UNSTABLE
        if self.stiffness == 0.0:
            return MARGINAL
        zeta = self.damping_ratio
        if abs(zeta - 1.0) <= tolerance:
            return CRITICAL
        return UNDERDAMPED if zeta < 1.0 else OVERDAMPED

    def eigenvalues(self):
        """Roots of I r² + c r + k = 0 (complex array of 2)."""
        return np.roots([self.inertia, self.damping, self.stiffness]).astype(complex)

    def state_matrices(self):
        """(A, B) of x' = A x + B u with x = [θ, q]."""
        a = np.array([[0.0, 1.0],
                      [-self.stiffness / self.inertia, -self.damping / self.inertia]])
        b = np.array([0.0, 1.0 / self.inertia])
        return a, b

    def derivative(self, x, moment):
        """f(x, u) = [q, (u − c q − k θ) / I] (eqs. 2–3); works on arrays."""
        theta, q = x[0], x[1]
        return np.array([q, (moment - self.damping * q - self.stiffness * theta) / self.inertia])

    def steady_state(self, moment):
        """θ_ss = u / k for a constant moment [rad]; requires k != 0."""
        if self.stiffness == 0.0:
            raise ParameterError("stiffness", 0.0, "must be non-zero for a steady state under a constant moment")
        return moment / self.stiffness

    def _modes(self, t):
        """e^{-σt} C(t) and e^{-σt} S(t), with C' = λ S, S' = C, C(0)=1, S(0)=0, λ = σ² − ω_n²."""
        t = np.asarray(t, dtype=float)
        sigma = self.decay_rate
        lam = sigma * sigma - self.stiffness / self.inertia
        if lam < 0.0:
            wd = math.sqrt(-lam)
            env = np.exp(-sigma * t)
            return env * np.cos(wd * t), env * np.sin(wd * t) / wd
        if lam == 0.0:
            env = np.exp(-sigma * t)
            return env, t * env
        beta = math.sqrt(lam)
        fast = np.exp((-sigma - beta) * t)
        slow = np.exp((-sigma + beta) * t)
        return 0.5 * (slow + fast), slow * (-np.expm1(-2.0 * beta * t)) / (2.0 * beta)

    def free_response(self, t, theta0, q0):
        """Closed-form (θ(t), q(t)) for u = 0 from (θ0, q0) at t = 0, any regime."""
        sigma = self.decay_rate
        wn2 = self.stiffness / self.inertia
        ec, es = self._modes(t)
        theta = theta0 * ec + (q0 + sigma * theta0) * es
        q = q0 * ec - (sigma * q0 + wn2 * theta0) * es
        return theta, q

    def step_response(self, t, moment, t_step=0.0, theta0=0.0, q0=0.0):
        """Closed-form (θ(t), q(t)) for u = moment·1(t ≥ t_step) from (θ0, q0) at t = 0."""
        t = np.asarray(t, dtype=float)
        before_theta, before_q = self.free_response(np.minimum(t, t_step), theta0, q0)
        theta_s, q_s = self.free_response(t_step, theta0, q0)
        theta_ss = self.steady_state(moment)
        tau = np.maximum(t - t_step, 0.0)
        after_theta, after_q = self.free_response(tau, float(theta_s) - theta_ss, float(q_s))
        after = t >= t_step
        return (np.where(after, after_theta + theta_ss, before_theta),
                np.where(after, after_q, before_q))
