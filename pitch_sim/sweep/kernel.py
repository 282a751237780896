"""The closed loop over a block of members, stepped in time with its metrics computed on the fly.

One compiled kernel (numba, ``nogil``). For every member it runs exactly the engine's loop —
``PDController.moment`` (saturation, feed-forward, integral with conditional-integration
anti-windup and integral_limit), then ``Stepper.step`` with the member's RK4 coefficients
(``integrator.rk4_coefficients``) — and keeps the running quantities from which the
definitions of ``metrics.step_metrics_batch`` follow: y_initial, the running extreme of s·y
with its neighbours (parabola-refined peak), the running minimum (undershoot), the first
crossings of the rise levels, the last exit from the settling band, the trapezoidal error
integrals and the effort sums (effort = the command, as ``evaluation.evaluate``; open loop
the input moment, via the ``effort_input`` row = magnitude). No trajectory is kept.

Time-blocking: the members of a block are stepped together for ``SPAN`` steps (members in
the inner loop, SIMD across them) into a small buffer of θ and commands that stays in cache;
then each member's running metrics are advanced over that span (samples in the inner loop,
the running state in registers). Member parameters come in the rows of ``par``
(``PARAMS``), results in the rows of the returned array (``RESULTS``): the ``StepMetrics``
fields plus ``zero_step`` (1 where y_final − y_initial is a zero step; the metrics are then
NaN) and ``max_abs_theta``.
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
#: Members per cache block.
MEMBERS = 128
#: Steps per time block (the θ/command buffer holds SPAN + 1 samples of each member).
SPAN = 256
#: Running-metric state per member (columns of the state array).
_STATE = ("y0", "s", "size", "max_sy", "k_max", "max_before", "max_after", "min_sy", "z_prev",
          "y_prev", "k_lo", "lo_a", "lo_b", "k_hi", "hi_a", "hi_b", "k_out", "out_a", "out_b",
          "scale", "iae", "ise", "itae", "e_abs", "e_sq", "e_max", "a_max")

P = {name: i for i, name in enumerate(PARAMS)}
R = {name: i for i, name in enumerate(RESULTS)}


@njit(nogil=True, cache=True, error_model="numpy")
def run_block(par, t, shape_in, dt, period, first, j, w_j, t_step, band, lo, hi, hold, zero_rtol):
    """Run the members (columns of ``par``) over t (n+1 samples); returns the results.

    ``shape_in`` is the input profile at unit magnitude on t (u_in = magnitude·shape); the
    law runs every ``period`` steps (the scenario's control_period) and its command is held;
    the post-step window starts at sample ``first``; y_initial = (1 − w_j)·y_j + w_j·y_{j+1};
    band, (lo, hi), hold and zero_rtol are the options of ``step_metrics_batch``.
    Members are taken ``MEMBERS`` at a time so that a chunk's buffers stay in cache.
    """
    weights = _time_weights(t, first, t_step)
    out = np.empty((len(RESULTS), par.shape[1]))
    for lo_m in range(0, par.shape[1], MEMBERS):
        chunk = np.ascontiguousarray(par[:, lo_m:lo_m + MEMBERS])
        out[:, lo_m:lo_m + MEMBERS] = _run_chunk(chunk, t, shape_in, dt, period, first, j, w_j, t_step, weights,
                                                 band, lo, hi, hold, zero_rtol)
    return out


@njit(nogil=True, cache=True, error_model="numpy")
def _run_chunk(par, t, shape_in, dt, period, first, j, w_j, t_step, weights, band, lo, hi, hold, zero_rtol):
    b = par.shape[1]
    last = t.size - 1
    th = par[14].copy()
    q = par[15].copy()
    integ = np.zeros(b)
    held = np.zeros(b)
    theta_buf = np.empty((SPAN + 1, b))
    command_buf = np.empty((SPAN, b))
    state = np.zeros((b, len(_STATE)))
    for r in range(b):
        state[r, 10] = state[r, 13] = state[r, 16] = -1.0     # no crossing, no band exit yet
    for n0 in range(0, last + 1, SPAN):
        n1 = min(n0 + SPAN, last + 1)
        for n in range(n0, n1):
            _step_members(par, th, q, integ, held, n % period == 0, shape_in[n], period * dt if n > 0 else 0.0,
                          theta_buf[n - n0], command_buf[n - n0])
        theta_buf[n1 - n0, :] = th
        for r in range(b):
            _observe(state, r, theta_buf, command_buf, n0, n1, weights, first, j, w_j,
                     band, lo, hi, par[16, r], par[17, r])
    return _finish(state, par[16], t, first, last, t_step, band, lo, hi, hold, zero_rtol)


@njit(nogil=True, cache=True, error_model="numpy")
def _step_members(par, th, q, integ, held, control, u_shape, gap, theta_out, command_out):
    """One engine step of every member: θ_n, command_n recorded, then (θ, q) advanced in place.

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
        command_out[r] = u + effort_input[r] * u_shape
        th[r] = p00[r] * y + p01[r] * v + g0[r] * total
        q[r] = p10[r] * y + p11[r] * v + g1[r] * total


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


@njit(nogil=True, cache=True, error_model="numpy", inline="always")
def _observe(state, r, theta, command, n0, n1, weights, first, j, w_j, band, lo, hi, yf, target):
    """Advance one member's running metrics over samples n0 … n1 − 1 (θ has n1 − n0 + 1)."""
    y0, s, size, max_sy, k_max, max_before, max_after, min_sy = state[r, 0], state[r, 1], state[r, 2], state[r, 3], state[r, 4], state[r, 5], state[r, 6], state[r, 7]
    z_prev, y_prev, k_lo, lo_a, lo_b, k_hi, hi_a, hi_b = state[r, 8], state[r, 9], state[r, 10], state[r, 11], state[r, 12], state[r, 13], state[r, 14], state[r, 15]
    k_out, out_a, out_b, scale, iae, ise, itae = state[r, 16], state[r, 17], state[r, 18], state[r, 19], state[r, 20], state[r, 21], state[r, 22]
    e_abs, e_sq, e_max, a_max = state[r, 23], state[r, 24], state[r, 25], state[r, 26]
    if n0 <= j < n1:
        y0 = (1.0 - w_j) * theta[j - n0, r] + w_j * theta[j - n0 + 1, r]
        delta = yf - y0
        s = 1.0 if delta > 0.0 else (-1.0 if delta < 0.0 else 0.0)
        size = abs(delta)
        scale = s / size
        max_sy = -np.inf
        min_sy = np.inf
    for n in range(n0, min(n1, first)):
        a = abs(theta[n - n0, r])
        a_max = a if a > a_max else a_max
        y_prev = theta[n - n0, r]
    for n in range(max(n0, first), n1):
        y = theta[n - n0, r]
        a = abs(y)
        a_max = a if a > a_max else a_max
        k = n - first
        sy = s * y
        if sy > max_sy:
            max_sy = sy
            k_max = k
            max_before = s * y_prev
            max_after = s * theta[n - n0 + 1, r]
        if sy < min_sy:
            min_sy = sy
        z = (y - y0) * scale
        if k_lo < 0 and z >= lo:
            k_lo = k
            lo_a = z_prev
            lo_b = z
        if k_hi < 0 and z >= hi:
            k_hi = k
            hi_a = z_prev
            hi_b = z
        if abs(z - 1.0) > band:
            k_out = k
            out_a = z
        elif k_out == k - 1:
            out_b = z
        z_prev = z
        err = abs(target - y)
        iae += err * weights[0, n]
        ise += err * err * weights[0, n]
        itae += err * weights[1, n]
        c = abs(command[n - n0, r])
        e_abs += c * weights[2, n]
        e_sq += c * c * weights[2, n]
        e_max = c if c > e_max else e_max
        y_prev = y
    state[r, 0], state[r, 1], state[r, 2], state[r, 3], state[r, 4], state[r, 5], state[r, 6], state[r, 7] = y0, s, size, max_sy, k_max, max_before, max_after, min_sy
    state[r, 8], state[r, 9], state[r, 10], state[r, 11], state[r, 12], state[r, 13], state[r, 14], state[r, 15] = z_prev, y_prev, k_lo, lo_a, lo_b, k_hi, hi_a, hi_b
    state[r, 16], state[r, 17], state[r, 18], state[r, 19], state[r, 20], state[r, 21], state[r, 22] = k_out, out_a, out_b, scale, iae, ise, itae
    state[r, 23], state[r, 24], state[r, 25], state[r, 26] = e_abs, e_sq, e_max, a_max


@njit(nogil=True, cache=True, error_model="numpy")
def _finish(state, yf, t, first, last, t_step, band, lo, hi, hold, zero_rtol):
    """The metric definitions of ``step_metrics_batch`` from the running quantities."""
    b = yf.size
    m = last + 1 - first
    out = np.full((len(RESULTS), b), np.nan)
    hold_time = hold * (t[-1] - t_step)
    for r in range(b):
        st = state[r]
        y0, s, size, max_sy, k_max, max_before, max_after, min_sy = st[0], st[1], st[2], st[3], st[4], st[5], st[6], st[7]
        k_lo, lo_a, lo_b, k_hi, hi_a, hi_b = st[10], st[11], st[12], st[13], st[14], st[15]
        k_out, out_a, out_b, iae, ise, itae = st[16], st[17], st[18], st[20], st[21], st[22]
        delta = yf[r] - y0
        out[0, r] = y0
        out[1, r] = yf[r]
        out[2, r] = delta
        out[16, r] = 0.0
        out[17, r] = st[26]
        if not abs(delta) > zero_rtol * max(1.0, st[26]):
            out[16, r] = 1.0
            continue
        over = s * (s * max_sy - yf[r])
        out[3, r] = 100.0 * (over if over > 0.0 else 0.0) / size
        under = -s * (s * min_sy - y0)
        out[4, r] = 100.0 * (under if under > 0.0 else 0.0) / size
        k = int(k_max)
        if 0 < k < m - 1:            # parabola through the peak sample and its neighbours
            tb = t[first + k]
            h1 = tb - t[first + k - 1]
            h2 = t[first + k + 1] - tb
            d1 = (max_sy - max_before) / h1
            d2 = (max_after - max_sy) / h2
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
        if k_hi >= 0:
            out[7, r] = (_crossing(t, first, int(k_hi), hi, hi_a, hi_b)
                         - _crossing(t, first, int(k_lo), lo, lo_a, lo_b))
        settled = True
        settling = 0.0
        if k_out >= 0:
            kl = int(k_out)
            inside_end = kl < m - 1
            level = 1.0 + band if out_a > 1.0 else 1.0 - band
            nxt = kl + 1 if inside_end else kl
            frac = (level - out_a) / (out_b - out_a) if inside_end else 0.0
            exit_time = t[first + kl] + frac * (t[first + nxt] - t[first + kl])
            settled = inside_end and (t[-1] - exit_time >= hold_time)
            settling = exit_time - t_step
        out[8, r] = settling if settled else np.nan
        out[9, r] = 1.0 if settled else 0.0
        out[10, r] = 0.5 * iae
        out[11, r] = 0.5 * ise
        out[12, r] = 0.5 * itae
        out[13, r] = st[23]
        out[14, r] = st[24]
        out[15, r] = st[25]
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
