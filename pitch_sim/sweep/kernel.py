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
#: Running-metric state per member (columns of the state array), in the step direction:
#: sy = s·y with s = sign(y_final − y_initial), so the peak is the running maximum of sy.
_STATE = ("y0", "s", "size", "max_sy", "k_max", "max_before", "max_after", "min_sy", "y_prev",
          "k_lo", "lo_a", "lo_b", "k_hi", "hi_a", "hi_b", "k_out", "out_a", "out_b",
          "iae", "ise", "itae", "e_abs", "e_sq", "e_max", "a_max")
(Y0, S, SIZE, MAX_SY, K_MAX, MAX_BEFORE, MAX_AFTER, MIN_SY, Y_PREV, K_LO, LO_A, LO_B, K_HI, HI_A, HI_B,
 K_OUT, OUT_A, OUT_B, IAE, ISE, ITAE, E_ABS, E_SQ, E_MAX, A_MAX) = range(len(_STATE))
#: A level test is decided exactly (z as in step_metrics_batch) only for samples within
#: this fraction of |Δ| of the level; farther samples are decided on s·y alone.
NEAR = 1e-9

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
    iae = np.zeros(b)
    ise = np.zeros(b)
    itae = np.zeros(b)
    e_abs = np.zeros(b)
    e_sq = np.zeros(b)
    e_max = np.zeros(b)
    for r in range(b):
        state[r, K_LO] = state[r, K_HI] = state[r, K_OUT] = -1.0     # no crossing, no band exit yet
    for n0 in range(0, last + 1, SPAN):
        n1 = min(n0 + SPAN, last + 1)
        for n in range(n0, n1):
            _step_members(par, th, q, integ, held, n % period == 0, shape_in[n], period * dt if n > 0 else 0.0,
                          theta_buf[n - n0], command_buf[n - n0])
            if n >= first:
                _error_integrals(theta_buf[n - n0], par[17], iae, ise, itae, weights[0, n], weights[1, n])
                _effort_sums(command_buf[n - n0], e_abs, e_sq, e_max, weights[2, n])
        theta_buf[n1 - n0, :] = th
        for r in range(b):
            _observe(state, r, theta_buf, command_buf, n0, n1, weights, first, j, w_j,
                     band, lo, hi, par[16, r], par[17, r])
    for r in range(b):
        state[r, IAE], state[r, ISE], state[r, ITAE] = iae[r], ise[r], itae[r]
        state[r, E_ABS], state[r, E_SQ], state[r, E_MAX] = e_abs[r], e_sq[r], e_max[r]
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


@njit(nogil=True, cache=True, error_model="numpy", inline="always")
def _observe(state, r, theta, command, n0, n1, weights, first, j, w_j, band, lo, hi, yf, target):
    """Advance member r's running metrics over samples n0 … n1 − 1 (θ rows n0 … n1).

    z = s·(y − y_initial)/|Δ| is computed, as in ``step_metrics_batch``, only where a level
    decision (rise levels, band edges) is close; elsewhere s·y against the level is enough.
    """
    st = state
    a_max = st[r, A_MAX]
    if n0 <= j < n1:
        y0 = (1.0 - w_j) * theta[j - n0, r] + w_j * theta[j - n0 + 1, r]
        delta = yf - y0
        st[r, Y0] = y0
        st[r, S] = 1.0 if delta > 0.0 else (-1.0 if delta < 0.0 else 0.0)
        st[r, SIZE] = abs(delta)
        st[r, MAX_SY] = -np.inf
        st[r, MIN_SY] = np.inf
    for n in range(n0, min(n1, first)):
        a = abs(theta[n - n0, r])
        a_max = a if a > a_max else a_max
    st[r, A_MAX] = a_max
    if n1 <= first:
        st[r, Y_PREV] = theta[n1 - 1 - n0, r]
        return
    s, size = st[r, S], st[r, SIZE]
    sy0 = s * st[r, Y0]
    lo_near = sy0 + (lo - NEAR) * size
    hi_near = sy0 + (hi - NEAR) * size
    band_above = sy0 + (1.0 + band - NEAR) * size
    band_below = sy0 + (1.0 - band + NEAR) * size
    max_sy, k_max, max_before, max_after, min_sy = st[r, MAX_SY], st[r, K_MAX], st[r, MAX_BEFORE], st[r, MAX_AFTER], st[r, MIN_SY]
    k_lo, lo_a, lo_b, k_hi, hi_a, hi_b = st[r, K_LO], st[r, LO_A], st[r, LO_B], st[r, K_HI], st[r, HI_A], st[r, HI_B]
    k_out, out_a, out_b = st[r, K_OUT], st[r, OUT_A], st[r, OUT_B]
    y_prev = theta[first - 1 - n0, r] if n0 < first else st[r, Y_PREV]
    for n in range(max(n0, first), n1):
        y = theta[n - n0, r]
        k = n - first
        sy = s * y
        if sy > max_sy:
            max_sy = sy
            k_max = k
            max_before = s * y_prev
            max_after = s * theta[n - n0 + 1, r]
        if sy < min_sy:
            min_sy = sy
        if k_hi < 0:
            if k_lo < 0 and sy >= lo_near and (sy - sy0) / size >= lo:
                k_lo = k
                lo_a = (s * y_prev - sy0) / size
                lo_b = (sy - sy0) / size
            if sy >= hi_near and (sy - sy0) / size >= hi:
                k_hi = k
                hi_a = (s * y_prev - sy0) / size
                hi_b = (sy - sy0) / size
        if (sy > band_above or sy < band_below) and abs((sy - sy0) / size - 1.0) > band:
            k_out = k
            out_a = (sy - sy0) / size
            out_b = (s * theta[n - n0 + 1, r] - sy0) / size
        y_prev = y
    st[r, MAX_SY], st[r, K_MAX], st[r, MAX_BEFORE], st[r, MAX_AFTER], st[r, MIN_SY] = max_sy, k_max, max_before, max_after, min_sy
    st[r, K_LO], st[r, LO_A], st[r, LO_B], st[r, K_HI], st[r, HI_A], st[r, HI_B] = k_lo, lo_a, lo_b, k_hi, hi_a, hi_b
    st[r, K_OUT], st[r, OUT_A], st[r, OUT_B] = k_out, out_a, out_b
    st[r, Y_PREV] = y_prev


@njit(nogil=True, cache=True, error_model="numpy")
def _finish(state, yf, t, first, last, t_step, band, lo, hi, hold, zero_rtol):
    """The metric definitions of ``step_metrics_batch`` from the running quantities."""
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
        if st[K_HI] >= 0:
            out[7, r] = (_crossing(t, first, int(st[K_HI]), hi, st[HI_A], st[HI_B])
                         - _crossing(t, first, int(st[K_LO]), lo, st[LO_A], st[LO_B]))
        settled = True
        settling = 0.0
        if st[K_OUT] >= 0:
            kl = int(st[K_OUT])
            inside_end = kl < m - 1
            out_a = st[OUT_A]
            level = 1.0 + band if out_a > 1.0 else 1.0 - band
            nxt = kl + 1 if inside_end else kl
            frac = (level - out_a) / (st[OUT_B] - out_a) if inside_end else 0.0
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
