"""The closed loop over a block of members, stepped in time with its metrics computed on the fly.

One compiled kernel (numba, ``nogil``). For every member it runs exactly the engine's loop —
``PDController.moment`` (saturation, feed-forward, integral with conditional-integration
anti-windup and integral_limit; every ``control_period`` steps, the command held between)
then ``Stepper.step`` with the member's RK4 coefficients (``integrator.rk4_coefficients``) —
and keeps the running quantities from which the definitions of
``metrics.step_metrics_batch`` follow: y_initial, the running extreme of s·y with its
neighbours (parabola-refined peak), the running minimum (undershoot), the first crossings
of the rise levels, the last exit from the settling band, the trapezoidal error integrals
and the effort sums (effort = the command, as ``evaluation.evaluate``; open loop the input
moment, via the ``effort_input`` row = magnitude). No trajectory is kept.

Members are taken ``MEMBERS`` at a time; time runs in the outer loop and every update is a
short loop over the members of the chunk (one array per quantity, SIMD across members, all
of a chunk's state in cache). Level decisions (rise levels, band edges) use
z ≈ (s·y − s·y_initial)·(1/|Δ|) and, for the rare samples within ``NEAR`` of a level, the
exact z = s·(y − y_initial)/|Δ| of ``step_metrics_batch``, so they are the batch code's.
Member parameters come in the rows of ``par`` (``PARAMS``), results in the rows of the
returned array (``RESULTS``): the ``StepMetrics`` fields plus ``zero_step`` (1 where
y_final − y_initial is a zero step; the metrics are then NaN) and ``max_abs_theta``.
"""

import numpy as np
from numba import njit

#: Rows of the parameter array, one column per member.
PARAMS = ("p00", "p01", "p10", "p11", "g0", "g1", "kp", "kd", "theta_ref", "feedforward_moment",
          "ki", "moment_limit", "integral_bound", "magnitude", "theta0", "q0", "y_final", "target",
          "effort_input")
#: Rows of the result array.
RESULTS = ("y_initial", "y_final", "step_size", "overshoot", "undershoot", "peak", "peak_time",
           "rise_time", "settling_time", "settled", "iae", "ise", "itae", "effort_abs", "effort_sq",
           "effort_max", "zero_step", "max_abs_theta")
#: Members per chunk (a chunk's state, ~40 arrays of MEMBERS doubles, stays in cache).
MEMBERS = 512
#: |z − level| below which a level decision is made with the exact z (z is O(1)).
NEAR = 1e-12
#: Running state handed to ``_finish`` (columns), in the step direction: sy = s·y.
_STATE = ("y0", "s", "size", "max_sy", "k_max", "max_before", "max_after", "min_sy",
          "k_lo", "lo_a", "lo_b", "k_hi", "hi_a", "hi_b", "k_out", "out_a", "out_b",
          "iae", "ise", "itae", "e_abs", "e_sq", "e_max", "a_max")
(Y0, S, SIZE, MAX_SY, K_MAX, MAX_BEFORE, MAX_AFTER, MIN_SY, K_LO, LO_A, LO_B, K_HI, HI_A, HI_B,
 K_OUT, OUT_A, OUT_B, IAE, ISE, ITAE, E_ABS, E_SQ, E_MAX, A_MAX) = range(len(_STATE))

P = {name: i for i, name in enumerate(PARAMS)}
R = {name: i for i, name in enumerate(RESULTS)}


@njit(nogil=True, cache=True, error_model="numpy")
def run_block(par, t, shape_in, dt, period, first, j, w_j, t_step, band, lo, hi, hold, zero_rtol):
    """Run the members (columns of ``par``) over t (n+1 samples); returns the results.

    ``shape_in`` is the input profile at unit magnitude on t (u_in = magnitude·shape); the
    law runs every ``period`` steps (the scenario's control_period) and its command is held;
    the post-step window starts at sample ``first``; y_initial = (1 − w_j)·y_j + w_j·y_{j+1};
    band, (lo, hi), hold and zero_rtol are the options of ``step_metrics_batch``.
    """
    weights = _time_weights(t, first, t_step)
    out = np.empty((len(RESULTS), par.shape[1]))
    for lo_m in range(0, par.shape[1], MEMBERS):
        chunk = np.ascontiguousarray(par[:, lo_m:lo_m + MEMBERS])
        out[:, lo_m:lo_m + MEMBERS] = _run_chunk(chunk, t, shape_in, dt, period, first, j, w_j, t_step,
                                                 weights, band, lo, hi, hold, zero_rtol)
    return out


@njit(nogil=True, cache=True, error_model="numpy")
def _time_weights(t, first, t_step):
    """Rows: trapezoid weights (Δt_{n−1} + Δt_n over the window), the same times (t − t_step),
    and the left-sum weights Δt_n (0 at the last sample); 0 before the window."""
    w = np.zeros((3, t.size))
    for n in range(first, t.size):
        before = t[n] - t[n - 1] if n > first else 0.0
        after = t[n + 1] - t[n] if n + 1 < t.size else 0.0
        w[0, n] = before + after
        w[1, n] = (t[n] - t_step) * (before + after)
        w[2, n] = after
    return w


@njit(nogil=True, cache=True, error_model="numpy")
def _run_chunk(par, t, shape_in, dt, period, first, j, w_j, t_step, weights, band, lo, hi, hold, zero_rtol):
    b = par.shape[1]
    last = t.size - 1
    yf, target = par[16], par[17]
    th = par[14].copy()
    q = par[15].copy()
    integ, held, effort = np.zeros(b), np.zeros(b), np.zeros(b)
    y_cur, y_prev = np.zeros(b), np.zeros(b)          # θ_n and θ_{n−1}; th holds θ_{n+1} after a step
    y0, s, size, sy0, inv = np.zeros(b), np.zeros(b), np.ones(b), np.zeros(b), np.zeros(b)
    max_sy, k_max, before, after, min_sy = np.zeros(b), np.zeros(b), np.zeros(b), np.zeros(b), np.zeros(b)
    k_lo, lo_a, lo_b = np.full(b, -1.0), np.zeros(b), np.zeros(b)
    k_hi, hi_a, hi_b = np.full(b, -1.0), np.zeros(b), np.zeros(b)
    k_out, out_a, out_b = np.full(b, -1.0), np.zeros(b), np.zeros(b)
    iae, ise, itae = np.zeros(b), np.zeros(b), np.zeros(b)
    e_abs, e_sq, e_max, a_max = np.zeros(b), np.zeros(b), np.zeros(b), np.zeros(b)
    rising = b
    for n in range(last + 1):
        y_cur, y_prev = y_prev, y_cur
        _step_members(par, th, q, integ, held, n % period == 0, shape_in[n], period * dt if n > 0 else 0.0,
                      y_cur, effort)
        if n < first:
            _abs_max(y_cur, a_max)
        if n == j:
            _initial(y_cur, th, w_j, yf, y0, s, size, sy0, inv, max_sy, min_sy)
        if n >= first:
            k = float(n - first)
            _error_integrals(y_cur, target, iae, ise, itae, weights[0, n], weights[1, n])
            _effort_sums(effort, e_abs, e_sq, e_max, weights[2, n])
            _running_max(y_cur, y_prev, th, s, max_sy, k, k_max, before, after)
            _running_min(y_cur, s, min_sy)
            if rising:
                rising = _crossing_levels(y_cur, y_prev, s, sy0, size, inv, lo, hi, k, k_lo, lo_a, lo_b,
                                          k_hi, hi_a, hi_b)
            _band_exits(y_cur, th, s, sy0, size, inv, band, k, k_out, out_a, out_b)
    state = np.empty((b, len(_STATE)))
    for r in range(b):
        st = state[r]
        st[Y0], st[S], st[SIZE], st[MAX_SY], st[K_MAX], st[MAX_BEFORE], st[MAX_AFTER], st[MIN_SY] = (
            y0[r], s[r], size[r], max_sy[r], k_max[r], before[r], after[r], min_sy[r])
        st[K_LO], st[LO_A], st[LO_B], st[K_HI], st[HI_A], st[HI_B] = k_lo[r], lo_a[r], lo_b[r], k_hi[r], hi_a[r], hi_b[r]
        st[K_OUT], st[OUT_A], st[OUT_B] = k_out[r], out_a[r], out_b[r]
        st[IAE], st[ISE], st[ITAE], st[E_ABS], st[E_SQ], st[E_MAX], st[A_MAX] = (
            iae[r], ise[r], itae[r], e_abs[r], e_sq[r], e_max[r], a_max[r])
    return _finish(state, yf, t, first, last, t_step, band, lo, hi, hold, zero_rtol)


@njit(nogil=True, cache=True, error_model="numpy")
def _step_members(par, th, q, integ, held, control, u_shape, gap, theta_out, effort_out):
    """One engine step of every member: θ_n and the effort recorded, then (θ, q) advanced in place.

    At a control instant (``control``) the law runs with ``gap`` = time since its previous
    run (0 the first time) and its command is kept in ``held``; otherwise ``held`` is applied.
    PDController.moment operation for operation, written branch-free: with Ki = 0 the
    integral stays 0 and adds +0.0; a zero feed-forward moment adds +0.0.
    """
    p00, p01, p10, p11, g0, g1 = par[0], par[1], par[2], par[3], par[4], par[5]
    kp, kd, ref, ffm, ki, lim, ibound, mag = par[6], par[7], par[8], par[9], par[10], par[11], par[12], par[13]
    effort_input = par[18]
    for r in range(th.size):
        y = th[r]
        v = q[r]
        if control:
            error = ref[r] - y
            u = kp[r] * error - kd[r] * v
            u = u + ffm[r]
            z = integ[r]
            s = u + ki[r] * z
            saturated = abs(s) >= lim[r] and s * error > 0
            z_new = z + error * gap
            z_new = -ibound[r] if -ibound[r] > z_new else z_new   # min(max(z, −bound), bound)
            z_new = ibound[r] if ibound[r] < z_new else z_new
            z = z_new if (ki[r] != 0.0 and not saturated) else z
            integ[r] = z
            u = u + ki[r] * z
            u = lim[r] if u > lim[r] else (-lim[r] if u < -lim[r] else u)
            held[r] = u
        else:
            u = held[r]
        total = u + mag[r] * u_shape
        theta_out[r] = y
        effort_out[r] = u + effort_input[r] * u_shape
        th[r] = p00[r] * y + p01[r] * v + g0[r] * total
        q[r] = p10[r] * y + p11[r] * v + g1[r] * total


@njit(nogil=True, cache=True, error_model="numpy")
def _abs_max(y, a_max):
    """Running max |θ| (before the window; inside it max |θ| follows from the extremes)."""
    for r in range(y.size):
        a = abs(y[r])
        a_max[r] = a if a > a_max[r] else a_max[r]


@njit(nogil=True, cache=True, error_model="numpy")
def _initial(y_j, y_next, w_j, yf, y0, s, size, sy0, inv, max_sy, min_sy):
    """y_initial = (1 − w)·y_j + w·y_{j+1}, s = sign(Δ), |Δ| and the step-direction origin."""
    for r in range(y_j.size):
        y0[r] = (1.0 - w_j) * y_j[r] + w_j * y_next[r]
        delta = yf[r] - y0[r]
        s[r] = 1.0 if delta > 0.0 else (-1.0 if delta < 0.0 else 0.0)
        size[r] = abs(delta)
        sy0[r] = s[r] * y0[r]
        inv[r] = 1.0 / size[r]
        max_sy[r] = -np.inf
        min_sy[r] = np.inf


@njit(nogil=True, cache=True, error_model="numpy")
def _error_integrals(theta, target, iae, ise, itae, w_trap, w_time):
    """Trapezoid terms of ∫|e|, ∫e², ∫(t − t_step)|e| at one window sample, e = target − θ."""
    for r in range(theta.size):
        err = abs(target[r] - theta[r])
        iae[r] += err * w_trap
        ise[r] += err * err * w_trap
        itae[r] += err * w_time


@njit(nogil=True, cache=True, error_model="numpy")
def _effort_sums(effort, e_abs, e_sq, e_max, w_left):
    """Left-sum terms of ∫|u|, ∫u² and the running max |u| at one window sample."""
    for r in range(effort.size):
        c = abs(effort[r])
        e_abs[r] += c * w_left
        e_sq[r] += c * c * w_left
        e_max[r] = c if c > e_max[r] else e_max[r]


@njit(nogil=True, cache=True, error_model="numpy")
def _running_max(y, y_prev, y_next, s, max_sy, k, k_max, before, after):
    """First maximum of s·y over the window, its index and its neighbours (for the parabola)."""
    for r in range(y.size):
        sy = s[r] * y[r]
        up = sy > max_sy[r]
        max_sy[r] = sy if up else max_sy[r]
        k_max[r] = k if up else k_max[r]
        before[r] = s[r] * y_prev[r] if up else before[r]
        after[r] = s[r] * y_next[r] if up else after[r]


@njit(nogil=True, cache=True, error_model="numpy")
def _running_min(y, s, min_sy):
    for r in range(y.size):
        sy = s[r] * y[r]
        min_sy[r] = sy if sy < min_sy[r] else min_sy[r]


@njit(nogil=True, cache=True, error_model="numpy")
def _crossing_levels(y, y_prev, s, sy0, size, inv, lo, hi, k, k_lo, lo_a, lo_b, k_hi, hi_a, hi_b):
    """First samples with z ≥ lo and z ≥ hi (s·y of it and of the sample before); returns how
    many members have not reached hi yet."""
    open_members = 0
    for r in range(y.size):
        sy = s[r] * y[r]
        z = (sy - sy0[r]) * inv[r]
        if abs(z - lo) <= NEAR or abs(z - hi) <= NEAR:
            z = (sy - sy0[r]) / size[r]
        new_lo = k_lo[r] < 0.0 and z >= lo
        k_lo[r] = k if new_lo else k_lo[r]
        lo_a[r] = s[r] * y_prev[r] if new_lo else lo_a[r]
        lo_b[r] = sy if new_lo else lo_b[r]
        new_hi = k_hi[r] < 0.0 and z >= hi
        k_hi[r] = k if new_hi else k_hi[r]
        hi_a[r] = s[r] * y_prev[r] if new_hi else hi_a[r]
        hi_b[r] = sy if new_hi else hi_b[r]
        open_members += 1 if k_hi[r] < 0.0 else 0
    return open_members


@njit(nogil=True, cache=True, error_model="numpy")
def _band_exits(y, y_next, s, sy0, size, inv, band, k, k_out, out_a, out_b):
    """Last sample outside |z − 1| ≤ band (s·y of it and of the sample after)."""
    for r in range(y.size):
        sy = s[r] * y[r]
        z = (sy - sy0[r]) * inv[r]
        if abs(abs(z - 1.0) - band) <= NEAR:
            z = (sy - sy0[r]) / size[r]
        out = abs(z - 1.0) > band
        k_out[r] = k if out else k_out[r]
        out_a[r] = sy if out else out_a[r]
        out_b[r] = s[r] * y_next[r] if out else out_b[r]


@njit(nogil=True, cache=True, error_model="numpy")
def _finish(state, yf, t, first, last, t_step, band, lo, hi, hold, zero_rtol):
    """The metric definitions of ``step_metrics_batch`` from the running quantities.

    Crossing and band-exit samples are kept as s·y; z = (s·y − s·y_initial)/|Δ| here equals
    the batch code's s·(y − y_initial)/|Δ| bit for bit (s = ±1).
    """
    b = yf.size
    m = last + 1 - first
    out = np.full((len(RESULTS), b), np.nan)
    hold_time = hold * (t[-1] - t_step)
    for r in range(b):
        st = state[r]
        y0, s, size, max_sy, min_sy = st[Y0], st[S], st[SIZE], st[MAX_SY], st[MIN_SY]
        a_max = max(st[A_MAX], abs(max_sy), abs(min_sy))      # max |θ| over all samples
        delta = yf[r] - y0
        out[0, r] = y0
        out[1, r] = yf[r]
        out[2, r] = delta
        out[16, r] = 0.0
        out[17, r] = a_max
        if not abs(delta) > zero_rtol * max(1.0, a_max):
            out[16, r] = 1.0
            continue
        over = s * (s * max_sy - yf[r])
        out[3, r] = 100.0 * (over if over > 0.0 else 0.0) / size
        under = -s * (s * min_sy - y0)
        out[4, r] = 100.0 * (under if under > 0.0 else 0.0) / size
        k = int(st[K_MAX])
        if 0 < k < m - 1:            # parabola through the peak sample and its neighbours
            tb = t[first + k]
            h1 = tb - t[first + k - 1]
            h2 = t[first + k + 1] - tb
            d1 = (max_sy - st[MAX_BEFORE]) / h1
            d2 = (st[MAX_AFTER] - max_sy) / h2
            curv = (d2 - d1) / (h1 + h2)
            slope = d1 + curv * h1
            x = 0.0
            if curv < 0.0:
                x = -slope / (2.0 * curv)
                x = -h1 if x < -h1 else (h2 if x > h2 else x)
            out[5, r] = s * (max_sy + slope * x + curv * x * x)
            out[6, r] = tb + x - t_step
        else:
            out[5, r] = s * max_sy
            out[6, r] = t[first + k] - t_step
        sy0 = s * y0
        if st[K_HI] >= 0:
            out[7, r] = (_crossing(t, first, int(st[K_HI]), hi, (st[HI_A] - sy0) / size, (st[HI_B] - sy0) / size)
                         - _crossing(t, first, int(st[K_LO]), lo, (st[LO_A] - sy0) / size, (st[LO_B] - sy0) / size))
        settled = True
        settling = 0.0
        if st[K_OUT] >= 0:
            kl = int(st[K_OUT])
            inside_end = kl < m - 1
            out_a = (st[OUT_A] - sy0) / size
            out_b = (st[OUT_B] - sy0) / size
            level = 1.0 + band if out_a > 1.0 else 1.0 - band
            nxt = kl + 1 if inside_end else kl
            frac = (level - out_a) / (out_b - out_a) if inside_end else 0.0
            exit_time = t[first + kl] + frac * (t[first + nxt] - t[first + kl])
            settled = inside_end and (t[-1] - exit_time >= hold_time)
            settling = exit_time - t_step
        out[8, r] = settling if settled else np.nan
        out[9, r] = 1.0 if settled else 0.0
        out[10, r] = 0.5 * st[IAE]
        out[11, r] = 0.5 * st[ISE]
        out[12, r] = 0.5 * st[ITAE]
        out[13, r] = st[E_ABS]
        out[14, r] = st[E_SQ]
        out[15, r] = st[E_MAX]
    return out


@njit(nogil=True, cache=True, error_model="numpy")
def _crossing(t, first, k, level, za, zb):
    """Interpolated time of a first crossing at window sample k (t[first] if k = 0)."""
    if k == 0:
        return t[first]
    frac = (level - za) / (zb - za)
    return t[first + k - 1] + frac * (t[first + k] - t[first + k - 1])


def compile_now():
    """Compile (or load from numba's cache) the kernel on a tiny problem; returns seconds."""
    import time

    start = time.perf_counter()
    t = np.arange(11) * 0.1
    par = np.zeros((len(PARAMS), 2))
    par[P["p00"]] = par[P["p11"]] = 1.0
    par[P["moment_limit"]] = par[P["integral_bound"]] = np.inf
    run_block(par, t, np.ones_like(t), 0.1, 1, 0, 0, 0.0, 0.0, 0.02, 0.1, 0.9, 0.1, 1e-12)
    return time.perf_counter() - start


if __name__ == "__main__":
    print(f"pitch_sim sweep kernel ready ({compile_now():.1f} s)")
