"""The sampled PD loop with the flight-like models as one linear map: stability, delay margin and
stationary covariance (ROS-free).

Augmented state z_n = [x_n, x_{n−1} … x_{n−d_s}, c_{n−1} … c_{n−d_a}, a_{n−1}, g_n] (the true
state, the sensor's delay line, the actuator's delay line, the lag's output when τ > 0, the Dryden
filter when there are gusts) and unit white noise w_n = [v_θ, v_q, e_m, ε_0, ε_1]:

    c_n = −Kp θ̃_n − Kd q̃_n,  θ̃_n = θ_{n−d_s} + σ_θ v_θ,  q̃_n = q_{n−d_s} + σ_q v_q,
    a_n = α a_{n−1} + (1 − α) c_{n−d_a},   u_n = a_n + M_w C_g g_n + σ_m e_m,
    x_{n+1} = Φ x_n + Γ u_n,   g_{n+1} = Φ_g g_n + L_Q ε,

so z_{n+1} = A z_n + G w_n and each output y_n = C_y z_n + D_y w_n (θ, q, the applied actuator
moment a_n, the command c_n). This is the loop ``sim.plant`` steps, linearised: the θ_ref and
input offsets move the mean only, moment_limit and rate_limit are left out (the loop is linear
while they do not bind), the gyro bias moves the mean and its random walk has no stationary
covariance (both left out), and quantization δ enters as white noise of variance δ²/12 (valid
when the signal crosses many steps of δ between samples). Control period 1 (the command is
recomputed every step).

* Stable: spectral radius ρ(A) < 1. The loop is single-input single-output, so only the total
  delay d = d_s + d_a matters for stability.
* ``delay_margin``: the smallest total delay d [steps] with ρ(A) ≥ 1.
* ``stationary_covariance``: P = A P Aᵀ + G Gᵀ (discrete Lyapunov equation), and per output
  var(y) = C_y P C_yᵀ + D_y D_yᵀ.
"""

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..base.validation import ParameterError
from .air import sampled_dryden
from .integrator import rk4_map

#: Noise inputs, in the order of w_n.
NOISES = ("theta", "q", "moment", "gust_0", "gust_1")
#: Largest total delay searched by ``delay_margin`` [steps].
MAX_DELAY = 1 << 16


@dataclass(frozen=True)
class FlightLoop:
    """The loop's numbers (module doc): plant I, c, k [SI], Δt [s], gains Kp, Kd, delays [steps],
    lag τ [s], noises σ_θ [rad], σ_q [rad/s], δ [rad, rad/s], σ_m [N·m], gusts σ_w [m/s], L_w [m],
    V [m/s], M_w [N·m/(m/s)]."""

    inertia: float = 1.0
    damping: float = 0.5
    stiffness: float = 2.0
    dt: float = 0.001
    kp: float = 4.0
    kd: float = 1.0
    sensor_delay: int = 0
    actuator_delay: int = 0
    time_constant: float = 0.0
    theta_noise: float = 0.0
    q_noise: float = 0.0
    quantization: float = 0.0
    moment_noise: float = 0.0
    gust_intensity: float = 0.0
    gust_length: float = 533.4
    airspeed: float = 20.0
    gust_moment: float = 0.1

    @classmethod
    def of_scenario(cls, scenario):
        """The loop of a Scenario with a PD controller (Ki = 0, control period 1)."""
        c = scenario.controller
        if c is None or c.ki != 0.0 or scenario.control_period != 1:
            raise ParameterError("scenario", scenario.name, "the delayed-loop theory needs a PD controller "
                                 "(ki = 0) recomputed every step (control_period = 1)")
        from .flight import defaults
        f = {**defaults(), **scenario.flight}
        p = scenario.plant
        return cls(p.inertia, p.damping, p.stiffness, scenario.dt, c.kp, c.kd, int(f["sensor.delay_steps"]),
                   int(f["actuator.delay_steps"]), float(f["actuator.time_constant"]),
                   float(f["sensor.theta_noise"]), float(f["sensor.q_noise"]), float(f["sensor.quantization"]),
                   float(f["air.moment_noise"]), float(f["air.gust_intensity"]), float(f["air.gust_length"]),
                   float(f["air.airspeed"]), float(f["air.gust_moment"]))

    def matrices(self):
        """(A, G, outputs): z_{n+1} = A z_n + G w_n; outputs {name: (C_y, D_y)} for theta, q,
        moment (a_n) and command (c_n)."""
        ds, da = int(self.sensor_delay), int(self.actuator_delay)
        lag, gust = self.time_constant > 0, self.gust_intensity > 0
        ix, s0 = 0, 2
        c0 = s0 + 2 * ds
        ia = c0 + da
        ig = ia + int(lag)
        size = ig + 2 * int(gust)
        w = len(NOISES)

        def unit(i):
            row = np.zeros(size)
            row[i] = 1.0
            return row

        seen = (ix, ix + 1) if ds == 0 else (s0 + 2 * (ds - 1), s0 + 2 * (ds - 1) + 1)
        var_q = self.quantization ** 2 / 12.0
        sig_theta = math.sqrt(self.theta_noise ** 2 + var_q)
        sig_q = math.sqrt(self.q_noise ** 2 + var_q)
        c_row = -self.kp * unit(seen[0]) - self.kd * unit(seen[1])
        c_noise = np.zeros(w)
        c_noise[:2] = (-self.kp * sig_theta, -self.kd * sig_q)
        late_row, late_noise = (c_row, c_noise) if da == 0 else (unit(c0 + da - 1), np.zeros(w))
        alpha = math.exp(-self.dt / self.time_constant) if lag else 0.0
        if lag:
            a_row, a_noise = alpha * unit(ia) + (1 - alpha) * late_row, (1 - alpha) * late_noise
        else:
            a_row, a_noise = late_row, late_noise
        u_row, u_noise = a_row.copy(), a_noise.copy()
        u_noise[2] += self.moment_noise
        if gust:
            phi_g, lq, _, c_g = sampled_dryden(self.gust_intensity, self.gust_length, self.airspeed, self.dt)
            u_row[ig:ig + 2] += self.gust_moment * c_g.ravel()
        a_p, b_p = np.array([[0.0, 1.0], [-self.stiffness / self.inertia, -self.damping / self.inertia]]), \
            np.array([0.0, 1.0 / self.inertia])
        phi, gamma = rk4_map(a_p, b_p, self.dt)
        big_a, big_g = np.zeros((size, size)), np.zeros((size, w))
        big_a[0:2, 0:2] = phi
        big_a[0:2] += np.outer(gamma, u_row)
        big_g[0:2] += np.outer(gamma, u_noise)
        for j in range(ds):  # sensor line: s_1 = x_n, s_j = s_{j−1}
            src = (ix, ix + 1) if j == 0 else (s0 + 2 * (j - 1), s0 + 2 * (j - 1) + 1)
            big_a[s0 + 2 * j, src[0]] = big_a[s0 + 2 * j + 1, src[1]] = 1.0
        for j in range(da):  # actuator line: c_1 = c_n, c_j = c_{j−1}
            if j == 0:
                big_a[c0], big_g[c0] = c_row, c_noise
            else:
                big_a[c0 + j, c0 + j - 1] = 1.0
        if lag:
            big_a[ia], big_g[ia] = a_row, a_noise
        if gust:
            big_a[ig:ig + 2, ig:ig + 2] = phi_g
            big_g[ig:ig + 2, 3:5] = lq
        outputs = {"theta": (unit(ix), np.zeros(w)), "q": (unit(ix + 1), np.zeros(w)),
                   "moment": (a_row, a_noise), "command": (c_row, c_noise)}
        return big_a, big_g, outputs

    def spectral_radius(self):
        """ρ(A) of the augmented loop (< 1: stable)."""
        return _spectral_radius(self)

    def stable(self):
        return self.spectral_radius() < 1.0

    def with_delay(self, total):
        """The same loop with the total delay ``total`` [steps] (sensor delay 0)."""
        from dataclasses import replace
        return replace(self, sensor_delay=0, actuator_delay=int(total))

    def delay_margin(self):
        """The smallest total delay [steps] that makes the loop unstable (module doc): from the
        continuous estimate (``continuous_delay_margin``, lag included) outwards in doubling steps
        to a stable and an unstable delay, then bisection between them (ρ grows with the delay
        across the margin); None if even MAX_DELAY steps keep it stable. ParameterError if the
        loop's own delay makes it unstable already."""
        now = int(self.sensor_delay) + int(self.actuator_delay)
        if not self.with_delay(now).stable():
            raise ParameterError("delay", now, f"already makes the loop unstable (spectral radius "
                                 f"{self.with_delay(now).spectral_radius():.6g})")
        estimate = continuous_delay_margin(self.inertia, self.damping, self.stiffness, self.kp, self.kd,
                                           self.time_constant)
        guess = min(MAX_DELAY, max(now + 1, round(estimate / self.dt))) if math.isfinite(estimate) else now + 1
        step = 1
        if self.with_delay(guess).stable():
            low, high = guess, guess + step
            while self.with_delay(high).stable():
                step *= 2
                low, high = high, high + step
                if high > MAX_DELAY:
                    return None
        else:
            low, high = guess - step, guess
            while low > now and not self.with_delay(low).stable():
                step *= 2
                high, low = low, max(now, low - step)
        while high - low > 1:
            mid = (low + high) // 2
            low, high = (mid, high) if self.with_delay(mid).stable() else (low, mid)
        return high

    def stationary_covariance(self):
        """{output: variance} of θ [rad²], q [(rad/s)²], moment and command [(N·m)²] in the
        stationary state (module doc); ParameterError when the loop is unstable."""
        a, g, outputs = self.matrices()
        rho = float(np.max(np.abs(np.linalg.eigvals(a))))
        if rho >= 1.0:
            raise ParameterError("loop", f"spectral radius {rho:.6g}", "must be < 1 for a stationary covariance")
        p = scipy.linalg.solve_discrete_lyapunov(a, g @ g.T)
        return {name: float(c @ p @ c + d @ d) for name, (c, d) in outputs.items()}


@functools.lru_cache(maxsize=256)
def _spectral_radius(loop):
    return float(np.max(np.abs(np.linalg.eigvals(loop.matrices()[0]))))


def continuous_delay_margin(inertia, damping, stiffness, kp, kd, time_constant=0.0):
    """The continuous-time estimate [s]: phase margin / crossover frequency of
    L(s) = (Kp + Kd s) / ((I s² + c s + k)(1 + τ s)) (inf without a crossover)."""
    # |L(jω)| = 1: ((k − I x)² + c² x)(1 + τ² x) = Kp² + Kd² x with x = ω², a cubic in x.
    quad = np.array([inertia ** 2, damping ** 2 - 2 * stiffness * inertia, stiffness ** 2])
    lhs = np.polymul(quad, [time_constant ** 2, 1.0])
    poly = np.polysub(lhs, [kd ** 2, kp ** 2])
    roots = [r.real for r in np.roots(np.trim_zeros(poly, "f")) if abs(r.imag) < 1e-9 * max(1.0, abs(r)) and r.real > 0]
    if not roots:
        return math.inf
    w = math.sqrt(max(roots))
    phase = (math.atan2(kd * w, kp) - math.atan2(damping * w, stiffness - inertia * w * w)
             - math.atan(time_constant * w))
    margin = math.pi + phase
    return (margin % (2 * math.pi)) / w
