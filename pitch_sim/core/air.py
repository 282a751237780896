"""The air: a Dryden gust moment plus a white-noise moment on the pitch axis (ROS-free).

Vertical gust velocity w_g [m/s] with the Dryden spectrum of MIL-HDBK-1797 (and MIL-F-8785C
before it), for gust intensity σ_w [m/s], scale length L_w [m] and airspeed V [m/s]:

    Φ_w(ω) = σ_w² (L_w / (π V)) (1 + 3 (L_w ω / V)²) / (1 + (L_w ω / V)²)²,   ∫₀^∞ Φ_w dω = σ_w²,

the output of the shaping filter H(s) = K (1 + √3 τ s) / (1 + τ s)², τ = L_w / V, driven by unit
white noise, with K set so that the stationary variance of w_g is σ_w² (that fixes the spectrum's
level exactly). The filter x' = A x + B w, w_g = C x is sampled exactly on the plant's grid
(Van Loan: x_{n+1} = Φ x_n + L_Q ε_n, Φ = e^{AΔt}, L_Q L_Qᵀ = ∫₀^Δt e^{As} B Bᵀ e^{Aᵀs} ds) and
starts in its stationary distribution (x_0 = L_P ε_0, developed turbulence). The moment is

    d_n = M_w · w_g(t_n) + σ_m e_m(n)    [N·m], held over [t_n, t_{n+1}),

with M_w [N·m/(m/s)] the pitching moment per unit vertical gust (∂M/∂w of the airframe: negative
for a statically stable one; any sign is accepted) and σ_m [N·m] a white moment per step. ε_n
and e_m(n) are the seeded normals of ``noise`` (streams air.gust_0/1, air.moment).
"""

import math

import numpy as np

from .noise import NormalStream

#: The air's plant parameters (``air.<name>``), in table order.
NAMES = ("gust_intensity", "gust_length", "airspeed", "gust_moment", "moment_noise")


def dryden_filter(intensity, length, airspeed):
    """(A, B, C) of the Dryden shaping filter for w_g (module doc); stationary var(C x) = σ_w²."""
    import scipy.linalg  # (only with gusts on: keeps a node's start-up light)

    tau = length / airspeed
    a = np.array([[0.0, 1.0], [-1.0 / tau ** 2, -2.0 / tau]])
    b = np.array([[0.0], [1.0]])
    c = np.array([[1.0 / tau ** 2, math.sqrt(3.0) / tau]])
    p = scipy.linalg.solve_continuous_lyapunov(a, -b @ b.T)
    c = c * (intensity / math.sqrt(float((c @ p @ c.T)[0, 0])))
    return a, b, c


def sampled_dryden(intensity, length, airspeed, dt):
    """(Φ, L_Q, L_P, C): the exact sampled filter, the Cholesky factors of its step noise and of
    its stationary covariance, and the output row (module doc). ParameterError, before any step,
    when the filter of these parameters cannot be sampled on this Δt (``_conditioning``)."""
    import warnings

    import scipy.linalg

    if intensity != 0.0 and not intensity * intensity > 0.0:
        from ..base.validation import ParameterError

        raise ParameterError("air.gust_intensity", intensity, "must be 0 (no gusts) or a number whose square is "
                             "not 0 in floating point (|σ_w| ≥ 1e-154 m/s)")
    try:
        with warnings.catch_warnings(), np.errstate(over="raise", invalid="raise", divide="raise"):
            warnings.simplefilter("error", RuntimeWarning)
            warnings.simplefilter("error", scipy.linalg.LinAlgWarning)  # (an ill-conditioned solve)
            a, b, c = dryden_filter(intensity, length, airspeed)
            n = a.shape[0]
            van_loan = scipy.linalg.expm(np.block([[-a, b @ b.T], [np.zeros((n, n)), a.T]]) * dt)
            phi = van_loan[n:, n:].T
            q = phi @ van_loan[:n, n:]
            q = 0.5 * (q + q.T)
            p = scipy.linalg.solve_discrete_lyapunov(phi, q)
            factors = phi, np.linalg.cholesky(q), np.linalg.cholesky(0.5 * (p + p.T)), c
            variance = float((c @ factors[2] @ factors[2].T @ c.T)[0, 0])
    except (ArithmeticError, ValueError, RuntimeWarning, scipy.linalg.LinAlgWarning, np.linalg.LinAlgError):
        variance = math.nan
    if not (all(np.isfinite(f).all() for f in factors) if math.isfinite(variance) else False) \
            or abs(variance / intensity ** 2 - 1.0) > VARIANCE_RTOL:
        raise _conditioning(length, airspeed, dt)
    return factors


#: The sampled gust filter's stationary variance must be σ_w² to this relative tolerance.
VARIANCE_RTOL = 1e-6


def _conditioning(length, airspeed, dt):
    """The refusal of a gust filter that cannot be sampled (one line: the values and the rule)."""
    from ..base.validation import ParameterError

    tau = length / airspeed
    return ParameterError("air.gust_length", length, f"with air.airspeed={airspeed:g} m/s and dt={dt:g} s gives "
                          f"τ = L_w/V = {tau:.3g} s, Δt/τ = {dt / tau:.3g}: the sampled Dryden gust filter must be "
                          "finite, positive definite and well conditioned, with its stationary variance σ_w² to "
                          f"{VARIANCE_RTOL:g}, and is not (at dt = 0.001 s it is for τ from 1e-5 to 1e5 s); change "
                          "the scale length or the airspeed")


class Air:
    """The disturbance moment d_n (module doc); ``moment`` is called once per step, in order."""

    def __init__(self, values, dt, seed):
        self.dt, self.seed = float(dt), int(seed)
        self.intensity = float(values["air.gust_intensity"])
        if self.intensity > 0:
            self.phi, self.lq, self.lp, c = sampled_dryden(self.intensity, float(values["air.gust_length"]),
                                                           float(values["air.airspeed"]), dt)
            self.c_unit = (c / self.intensity).ravel()
            self.phi_list, self.lq_list = self.phi.tolist(), self.lq.tolist()
        self.configure(values)
        self.reset()

    @staticmethod
    def wanted(values):
        """True when there is a gust or a moment noise."""
        return values.get("air.gust_intensity", 0.0) != 0 or values.get("air.moment_noise", 0.0) != 0

    def configure(self, values):
        """Take a new moment per unit gust and moment noise (live)."""
        self.gust_moment = float(values["air.gust_moment"])
        self.moment_noise = float(values["air.moment_noise"])

    def reset(self):
        """Back to step 0 (the gust filter in its stationary start of this seed)."""
        self._g0, self._g1 = NormalStream(self.seed, "air.gust_0"), NormalStream(self.seed, "air.gust_1")
        self._m = NormalStream(self.seed, "air.moment")
        self.k = 0
        if self.intensity > 0:
            e0, e1 = self._g0.at(0), self._g1.at(0)
            (l00, _), (l10, l11) = self.lp.tolist()
            self.x = [l00 * e0, l10 * e0 + l11 * e1]

    def gust(self):
        """w_g(t_k) [m/s] of the current step (0 without gusts)."""
        if self.intensity <= 0:
            return 0.0
        c0, c1 = self.c_unit.tolist()
        return self.intensity * (c0 * self.x[0] + c1 * self.x[1])

    def moment(self):
        """d_k [N·m] of the next step k (0, 1, …), then the gust filter advances to k + 1."""
        k = self.k
        d = self.gust_moment * self.gust() if self.intensity > 0 else 0.0
        if self.moment_noise:
            d += self.moment_noise * self._m.at(k)
        if self.intensity > 0:
            (p00, p01), (p10, p11) = self.phi_list
            (l00, _), (l10, l11) = self.lq_list
            e0, e1 = self._g0.at(k + 1), self._g1.at(k + 1)
            x0, x1 = self.x
            self.x = [p00 * x0 + p01 * x1 + l00 * e0, p10 * x0 + p11 * x1 + l10 * e0 + l11 * e1]
        self.k = k + 1
        return d
