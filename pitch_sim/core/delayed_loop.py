"""The sampled PD(+I) loop with the flight-like models as one linear map: stability, delay margin
and stationary covariance (ROS-free).

Augmented state z_n = [x_n, x_{n−1} … x_{n−d_s}, c_{n−1} … c_{n−d_a}, a_{n−1}, z_{n−1}, c_{n−1}, g_n]
(the true state, the sensor's delay line, the actuator's delay line, the lag's output when τ > 0,
the integral when Ki ≠ 0, the held command when the control period m > 1, the Dryden filter when
there are gusts; ``Layout``) and unit white noise w_n = [v_θ, v_q, e_m, ε_0, ε_1]:

    c_n = −Kp θ̃_n − Kd q̃_n (+ Ki z_n, z_n = z_{n−1} − T_c θ̃_n),  θ̃_n = θ_{n−d_s} + σ_θ v_θ,
    q̃_n = q_{n−d_s} + σ_q v_q,   (at the control instants n % m = 0; c_n = c_{n−1} between them)
    a_n = α a_{n−1} + (1 − α) c_{n−d_a},   u_n = a_n + M_w C_g g_n + σ_m e_m,
    x_{n+1} = Φ x_n + Γ u_n,   g_{n+1} = Φ_g g_n + L_Q ε,

so z_{n+1} = A z_n + G w_n and each output y_n = C_y z_n + D_y w_n (θ, q, the applied actuator
moment a_n, the command c_n). This is the loop ``sim.plant`` steps, linearised: the θ_ref,
feed-forward and input offsets move the mean only, moment_limit and rate_limit are left out (the
loop is linear while they do not bind; at rest the rate limit does not act), the gyro bias moves
the mean and its random walk has no stationary covariance (both left out), and quantization δ
enters as white noise of variance δ²/12 (valid when the signal crosses many steps of δ between
samples). With m > 1 the loop is periodic: its map over one control period is
A_hold^(m−1) A_control (``step_maps``).

* Stable: spectral radius ρ < 1 − closed_loop.STABILITY_MARGIN (``spectral_radius``, ``is_stable``:
  the one test, which ``response.final_value`` and the sweep use; without delays and lag it is
  ``closed_loop``'s). With m = 1 the loop is single-input single-output, so only the total delay
  d = d_s + d_a matters for stability.
* ``delay_margin``: the smallest total delay d [steps] with ρ ≥ 1 (control period 1).
* ``stationary_covariance``: P = A P Aᵀ + G Gᵀ (discrete Lyapunov equation), and per output
  var(y) = C_y P C_yᵀ + D_y D_yᵀ (control period 1).
"""

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..base.validation import ParameterError
from . import closed_loop
from .air import sampled_dryden
from .closed_loop import STABILITY_MARGIN
from .integrator import rk4_map

#: Noise inputs, in the order of w_n.
NOISES = ("theta", "q", "moment", "gust_0", "gust_1")
#: Largest total delay searched by ``delay_margin`` [steps].
MAX_DELAY = 1 << 16
#: Largest augmented state whose spectrum ``spectral_radius`` computes (a dense eigenvalue problem,
#: O(n³): about a second here at this size); beyond it the loop has no stability verdict.
MAX_ORDER = 1200


@dataclass(frozen=True)
class FlightLoop:
    """The loop's numbers (module doc): plant I, c, k [SI], Δt [s], gains Kp, Kd, delays [steps],
    lag τ [s], noises σ_θ [rad], σ_q [rad/s], δ [rad, rad/s], σ_m [N·m], gusts σ_w [m/s], L_w [m],
    V [m/s], M_w [N·m/(m/s)], the integral gain Ki [N·m/(rad·s)] and the control period m [steps]."""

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
    ki: float = 0.0
    control_period: int = 1

    @classmethod
    def of_scenario(cls, scenario):
        """The loop of a Scenario with a pd_controller (PD or PID, any control period); ParameterError
        for an open-loop or externally closed scenario."""
        c = scenario.controller
        if c is None:
            raise ParameterError("scenario", scenario.name, "the delayed-loop theory needs the pd_controller law")
        from .flight import defaults
        f = {**defaults(), **scenario.flight}
        p = scenario.plant
        return cls(p.inertia, p.damping, p.stiffness, scenario.dt, c.kp, c.kd, int(f["sensor.delay_steps"]),
                   int(f["actuator.delay_steps"]), float(f["actuator.time_constant"]),
                   float(f["sensor.theta_noise"]), float(f["sensor.q_noise"]), float(f["sensor.quantization"]),
                   float(f["air.moment_noise"]), float(f["air.gust_intensity"]), float(f["air.gust_length"]),
                   float(f["air.airspeed"]), float(f["air.gust_moment"]), float(c.ki), int(scenario.control_period))

    def layout(self):
        """The augmented state's layout (``Layout``) of this loop."""
        return Layout(int(self.sensor_delay), int(self.actuator_delay), self.time_constant > 0, self.ki != 0.0,
                      int(self.control_period) > 1)

    def matrices(self):
        """(A, G, outputs): z_{n+1} = A z_n + G w_n; outputs {name: (C_y, D_y)} for theta, q,
        moment (a_n) and command (c_n). Control period 1 only (with m > 1 the loop is periodic)."""
        if int(self.control_period) != 1:
            raise ParameterError("control_period", self.control_period, "must be 1 for the stationary covariance "
                                 "(with a longer control period the sampled loop is periodic, not one map)")
        lay = self.layout()
        gust = self.gust_intensity > 0
        size = lay.size + 2 * int(gust)
        ig = lay.size
        w = len(NOISES)
        var_q = self.quantization ** 2 / 12.0
        sig_theta = math.sqrt(self.theta_noise ** 2 + var_q)
        sig_q = math.sqrt(self.q_noise ** 2 + var_q)
        a_p, b_p = np.array([[0.0, 1.0], [-self.stiffness / self.inertia, -self.damping / self.inertia]]), \
            np.array([0.0, 1.0 / self.inertia])
        phi, gamma = rk4_map(a_p, b_p, self.dt)
        alpha = math.exp(-self.dt / self.time_constant) if lay.lag else 0.0
        loop_a, _, c_row, a_row = step_maps(phi, gamma, np.float64(self.kp), np.float64(self.kd), np.float64(self.ki),
                                            np.float64(self.dt), np.float64(alpha), lay)

        def wide(row):
            out = np.zeros(size)
            out[:lay.size] = row
            return out

        c_row, a_row = wide(c_row), wide(a_row)
        c_noise = np.zeros(w)
        c_noise[:2] = (-(self.kp + self.ki * self.dt if lay.integral else self.kp) * sig_theta, -self.kd * sig_q)
        late_noise = c_noise if lay.actuator_delay == 0 else np.zeros(w)
        a_noise = (1 - alpha) * late_noise if lay.lag else late_noise
        u_noise = a_noise.copy()
        u_noise[2] += self.moment_noise
        big_a, big_g = np.zeros((size, size)), np.zeros((size, w))
        big_a[:lay.size, :lay.size] = loop_a
        if gust:
            phi_g, lq, _, c_g = sampled_dryden(self.gust_intensity, self.gust_length, self.airspeed, self.dt)
            big_a[0:2, ig:ig + 2] += np.outer(gamma, self.gust_moment * c_g.ravel())
            big_a[ig:ig + 2, ig:ig + 2] = phi_g
            big_g[ig:ig + 2, 3:5] = lq
        big_g[0:2] += np.outer(gamma, u_noise)
        if lay.actuator_delay:
            big_g[lay.c0] = c_noise
        if lay.lag:
            big_g[lay.ia] = a_noise
        if lay.integral:
            big_g[lay.iz, 0] = -self.dt * sig_theta
        unit = np.eye(size)
        outputs = {"theta": (unit[0], np.zeros(w)), "q": (unit[1], np.zeros(w)),
                   "moment": (a_row, a_noise), "command": (c_row, c_noise)}
        return big_a, big_g, outputs

    def spectral_radius(self):
        """ρ of the sampled loop (module ``spectral_radius``: < 1 stable; NaN beyond MAX_ORDER)."""
        return _spectral_radius(self)

    def stable(self):
        """ρ ≤ 1 − closed_loop.STABILITY_MARGIN (the one stability test; False where ρ is not known)."""
        return bool(self.spectral_radius() <= 1.0 - STABILITY_MARGIN)

    def with_delay(self, total):
        """The same loop with the total delay ``total`` [steps] (sensor delay 0)."""
        from dataclasses import replace
        return replace(self, sensor_delay=0, actuator_delay=int(total))

    def delay_margin(self):
        """The smallest total delay [steps] that makes the loop unstable (module doc): from the
        continuous estimate (``continuous_delay_margin``, lag included) outwards in doubling steps
        to a stable and an unstable delay, then bisection between them (ρ grows with the delay
        across the margin); None if even the longest delay computed (MAX_DELAY, or what MAX_ORDER
        allows) keeps it stable. ParameterError if the loop's own delay makes it unstable already.
        Control period 1 (the Ki of the loop included)."""
        if int(self.control_period) != 1:
            raise ParameterError("control_period", self.control_period, "must be 1 for a delay margin (with a "
                                 "longer control period the sensor and actuator delays are not interchangeable)")
        now = int(self.sensor_delay) + int(self.actuator_delay)
        longest = min(MAX_DELAY, MAX_ORDER - Layout(0, 0, self.time_constant > 0, self.ki != 0.0).size)
        if now > longest:
            raise ParameterError("delay", now, f"is beyond the {longest} steps whose stability is computed "
                                 f"(an augmented state of at most {MAX_ORDER} states)")
        if not self.with_delay(now).stable():
            raise ParameterError("delay", now, f"already makes the loop unstable (spectral radius "
                                 f"{self.with_delay(now).spectral_radius():.6g})")
        estimate = continuous_delay_margin(self.inertia, self.damping, self.stiffness, self.kp, self.kd,
                                           self.time_constant)
        guess = min(longest, max(now + 1, round(estimate / self.dt))) if math.isfinite(estimate) else now + 1
        step = 1
        if guess > longest:
            return None
        if self.with_delay(guess).stable():
            low, high = guess, guess + step
            while True:
                if high > longest:
                    return None
                if not self.with_delay(high).stable():
                    break
                step *= 2
                low, high = high, high + step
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
        import scipy.linalg  # (here: the nodes import this module for its stability test only)

        a, g, outputs = self.matrices()
        rho = float(np.max(np.abs(np.linalg.eigvals(a))))
        if rho >= 1.0:
            raise ParameterError("loop", f"spectral radius {rho:.6g}", "must be < 1 for a stationary covariance")
        p = scipy.linalg.solve_discrete_lyapunov(a, g @ g.T)
        return {name: float(c @ p @ c + d @ d) for name, (c, d) in outputs.items()}


@functools.lru_cache(maxsize=256)
def _spectral_radius(loop):
    return float(spectral_radius(loop.inertia, loop.damping, loop.stiffness, loop.dt, loop.kp, loop.kd, loop.ki,
                                 loop.control_period, 0.0, loop.sensor_delay, loop.actuator_delay,
                                 loop.time_constant))


@dataclass(frozen=True)
class Layout:
    """Where each part of the augmented state z_n sits (module doc): x_n at 0, 1; the sensor line
    from ``s0`` (2 per step of delay), the actuator line from ``c0``, the lag's output at ``ia``,
    the integral at ``iz``, the held command at ``ih``; ``size`` states in all."""

    sensor_delay: int = 0
    actuator_delay: int = 0
    lag: bool = False
    integral: bool = False
    held: bool = False

    s0 = 2

    @property
    def c0(self):
        return self.s0 + 2 * self.sensor_delay

    @property
    def ia(self):
        return self.c0 + self.actuator_delay

    @property
    def iz(self):
        return self.ia + int(self.lag)

    @property
    def ih(self):
        return self.iz + int(self.integral)

    @property
    def size(self):
        return self.ih + int(self.held)

    @property
    def seen(self):
        """Indices of the measured θ̃_n and q̃_n: x_{n−d_s}."""
        d = self.sensor_delay
        return (0, 1) if d == 0 else (self.s0 + 2 * (d - 1), self.s0 + 2 * (d - 1) + 1)


def step_maps(phi, gamma, kp, kd, ki, control_time, alpha, layout):
    """(A_control, A_hold, command row, moment row) of one plant step of the augmented loop, over a
    batch (``phi`` (..., 2, 2), ``gamma`` (..., 2), the rest (...)): A_control at a control instant
    (the law computes c_n = −(Kp + Ki T_c) θ̃_n − Kd q̃_n + Ki z_{n−1}, the integral advances
    z_n = z_{n−1} − T_c θ̃_n), A_hold between them (c_n = c_{n−1}, None without a held command);
    the rows give c_n and a_n at a control instant. T_c = ``control_time`` [s], α of the lag."""
    lay = layout
    shape = np.shape(kp)
    n = lay.size

    def unit(i):
        row = np.zeros(shape + (n,))
        row[..., i] = 1.0
        return row

    t, r = lay.seen
    gain = kp + ki * control_time if lay.integral else kp
    c_row = -gain[..., None] * unit(t) - kd[..., None] * unit(r)
    if lay.integral:
        c_row += ki[..., None] * unit(lay.iz)
    j = np.arange(lay.sensor_delay)  # sensor line: s_1 = x_n, s_j = s_{j−1} (θ and q of each)
    line_rows = np.concatenate([lay.s0 + 2 * j, lay.s0 + 2 * j + 1])
    source = np.where(j == 0, 0, lay.s0 + 2 * (j - 1))
    line_cols = np.concatenate([source, source + 1])

    def build(command):
        late = command if lay.actuator_delay == 0 else unit(lay.c0 + lay.actuator_delay - 1)
        moment = alpha[..., None] * unit(lay.ia) + (1 - alpha[..., None]) * late if lay.lag else late
        a = np.zeros(shape + (n, n))
        a[..., 0:2, 0:2] = phi
        a[..., 0:2, :] += gamma[..., :, None] * moment[..., None, :]
        a[..., line_rows, line_cols] = 1.0
        if lay.actuator_delay:  # actuator line: c_1 = c_n, c_j = c_{j−1}
            a[..., lay.c0, :] = command
            j = np.arange(1, lay.actuator_delay)
            a[..., lay.c0 + j, lay.c0 + j - 1] = 1.0
        if lay.lag:
            a[..., lay.ia, :] = moment
        return a, moment

    a_control, moment = build(c_row)
    if lay.integral:
        a_control[..., lay.iz, :] = unit(lay.iz) - control_time[..., None] * unit(t)
    if lay.held:
        a_control[..., lay.ih, :] = c_row
    a_hold = None
    if lay.held:
        a_hold, _ = build(unit(lay.ih))
        if lay.integral:
            a_hold[..., lay.iz, lay.iz] = 1.0
        a_hold[..., lay.ih, lay.ih] = 1.0
    return a_control, a_hold, c_row, moment


def spectral_radius(inertia, damping, stiffness, dt, kp=0.0, kd=0.0, ki=0.0, control_period=1,
                    feedforward_stiffness=0.0, sensor_delay=0, actuator_delay=0, time_constant=0.0):
    """ρ of the sampled loop with its sensor and actuator delays [steps] and lag τ [s], broadcast over
    arrays of parameters (``closed_loop.loop_map``'s arguments and these three; control period m ≥ 1,
    one value): the spectral radius of the map over one control period, A_hold^(m−1) A_control
    (``step_maps``; A for m = 1). Where there is neither delay nor lag this is
    ``closed_loop.spectral_radius`` itself (the same loop, without the empty lines). The rate limit
    and the saturations are left out (the loop is linear while they do not bind), the feed-forward
    moves only the equilibrium. With m = 1 only the total delay matters (single input, single
    output): it is put on the actuator, the smaller state. NaN where the augmented state would
    exceed MAX_ORDER states (no verdict)."""
    i, c, k, h, kp, kd, ki, kff, ds, da, tau = np.broadcast_arrays(*(np.asarray(v, float) for v in (
        inertia, damping, stiffness, dt, kp, kd, ki, feedforward_stiffness, sensor_delay, actuator_delay,
        time_constant)))
    m = closed_loop.control_period_steps(control_period)
    plain = (ds == 0) & (da == 0) & (tau == 0)
    if plain.all():
        return closed_loop.spectral_radius(i, c, k, h, kp=kp, kd=kd, ki=ki, control_period=m, feedforward_stiffness=kff)
    rho = np.full(i.shape, np.nan)
    if plain.any():
        rho[plain] = closed_loop.spectral_radius(i[plain], c[plain], k[plain], h[plain], kp=kp[plain], kd=kd[plain],
                                                 ki=ki[plain], control_period=m, feedforward_stiffness=kff[plain])
    if m == 1:
        ds, da = np.zeros_like(ds), ds + da
    rest = ~plain
    keys = np.stack([ds[rest], da[rest], (tau[rest] > 0), (ki[rest] != 0)], axis=-1)
    values = np.stack([i[rest], c[rest], k[rest], h[rest], kp[rest], kd[rest], ki[rest], tau[rest]], axis=-1)
    where = np.flatnonzero(rest.ravel())
    flat = rho.reshape(-1)
    for key in np.unique(keys, axis=0):
        lay = Layout(int(key[0]), int(key[1]), bool(key[2]), bool(key[3]), m > 1)
        mine = np.all(keys == key, axis=-1)
        if lay.size > MAX_ORDER:
            continue
        distinct, back = np.unique(values[mine], axis=0, return_inverse=True)
        flat[where[mine]] = _radius(distinct, lay, m)[back.ravel()]
    return rho


def _radius(values, lay, m):
    """ρ of each row (I, c, k, Δt, Kp, Kd, Ki, τ) of ``values`` for one layout, in chunks of bounded memory."""
    out = np.empty(len(values))
    chunk = max(1, (1 << 21) // (lay.size * lay.size))
    for lo in range(0, len(values), chunk):
        i, c, k, h, kp, kd, ki, tau = values[lo:lo + chunk].T
        phi, gamma = closed_loop.plant_step_map(i, c, k, h)
        with np.errstate(divide="ignore", over="ignore"):
            alpha = np.where(tau > 0, np.exp(-h / np.where(tau > 0, tau, 1.0)), 0.0)
        a_control, a_hold, _, _ = step_maps(phi, gamma, kp, kd, ki, m * h, alpha, lay)
        period = a_control if m == 1 else np.linalg.matrix_power(a_hold, m - 1) @ a_control
        out[lo:lo + chunk] = np.max(np.abs(np.linalg.eigvals(period)), axis=-1)
    return out


def is_stable(*args, **kwargs):
    """``spectral_radius`` ≤ 1 − closed_loop.STABILITY_MARGIN (bool array; False where ρ is not known)."""
    return spectral_radius(*args, **kwargs) <= 1.0 - STABILITY_MARGIN


#: The plant node parameters ``instability`` reads (the delays and the lag 0 where missing).
PLANT_PARAMETERS = ("inertia", "damping", "stiffness", "dt", "sensor.delay_steps", "actuator.delay_steps",
                    "actuator.time_constant")


def instability(plant, controller, control_period=1):
    """None when the sampled PD(+I) loop of a plant and a controller passes the one stability test
    (``is_stable``), else a one-line reason naming ρ, the values and, with a delay and control
    period 1, the delay margin of the loop (``FlightLoop.delay_margin``). ``plant`` and
    ``controller`` are node parameter values ({name: value} of PLANT_PARAMETERS, {kp, kd, ki,
    feedforward_stiffness}), as the nodes hold and announce them. Linear: the saturations, the
    integral's clamp and the rate limit, which act only when the loop leaves its linear range,
    are not in it. A loop beyond MAX_ORDER states has no verdict and is not taken as stable."""
    i, c, k, h = (float(plant[n]) for n in PLANT_PARAMETERS[:4])
    ds, da = (int(plant.get(n, 0)) for n in PLANT_PARAMETERS[4:6])
    tau = float(plant.get("actuator.time_constant", 0.0))
    kp, kd, ki = (float(controller.get(n, 0.0)) for n in ("kp", "kd", "ki"))
    m = int(control_period)
    rho = float(spectral_radius(i, c, k, h, kp=kp, kd=kd, ki=ki, control_period=m,
                                feedforward_stiffness=float(controller.get("feedforward_stiffness", 0.0)),
                                sensor_delay=ds, actuator_delay=da, time_constant=tau))
    if rho <= 1.0 - STABILITY_MARGIN:
        return None
    flight = "".join(f", {what} {n} steps" for what, n in (("sensor delay", ds), ("actuator delay", da)) if n)
    flight += f", actuator lag τ={tau:g} s" if tau > 0 else ""
    values = (f"I={i:g}, c={c:g}, k={k:g}, dt={h:g} s, Kp={kp:g}, Kd={kd:g}, Ki={ki:g}, control period {m}"
              f"{flight}")
    if math.isnan(rho):
        return (f"the closed loop is not known to be stable: the stability of the sampled loop with {values} is "
                f"not computed (its augmented state would exceed {MAX_ORDER} states)")
    shown = f"{rho:.6g}" if not flight or f"{rho:.6g}" != "1" else f"1 + {rho - 1:.3g}"  # (final_value's form)
    margin = ""
    if ds + da and m == 1:
        try:
            found = FlightLoop(i, c, k, h, kp, kd, time_constant=tau, ki=ki).delay_margin()
        except ParameterError:
            margin = "; it is unstable also without the delays"
        else:
            margin = (f"; the total delay {ds + da} steps ≥ this loop's delay margin {found} steps ({found * h:g} s)"
                      if found is not None else "")
    return f"the closed loop would be unstable: spectral radius of the sampled loop {shown} ≥ 1 with {values}{margin}"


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
