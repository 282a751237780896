"""Running step metrics over a chunk of members: the per-sample updates and the definitions.

Each update is a loop over the members of a chunk, one array per quantity (SIMD across
members), called once per sample by ``kernel``. From these running quantities ``finish``
applies the definitions of ``metrics.step_metrics_batch``: y_initial, overshoot and
undershoot from the running extremes of s·y (s = sign(y_final − y_initial)), the
parabola-refined peak from the first maximum and its neighbours, the rise time from the first
crossings of the rise levels, the settling time and "settled" from the last exit from the
band, the trapezoidal error integrals and the left sums of the effort. Level decisions use
z computed with 1/|Δ| and, within ``NEAR`` of a level, the exact z = s·(y − y_initial)/|Δ| of
the batch code, so they are its decisions.
"""

import numpy as np
from numba import njit

#: Rows of the result array.
RESULTS = ("y_initial", "y_final", "step_size", "overshoot", "undershoot", "peak", "peak_time",
           "rise_time", "settling_time", "settled", "iae", "ise", "itae", "effort_abs", "effort_sq",
           "effort_max", "zero_step", "max_abs_theta", "window_max", "window_min", "saturated")
#: |z − level| below which a level decision is made with the exact z (z is O(1)).
NEAR = 1e-12
R = {name: i for i, name in enumerate(RESULTS)}


@njit(nogil=True, cache=True, error_model="numpy")
def time_weights(t, first, t_step):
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
def abs_max(y, a_max):
    """Running max |θ| (before the window; inside it max |θ| follows from the extremes)."""
    for r in range(y.size):
        a = abs(y[r])
        a_max[r] = a if a > a_max[r] else a_max[r]


@njit(nogil=True, cache=True, error_model="numpy")
def initial(y_j, y_next, w_j, given, yf, y0, s, size, sy0, inv, max_sy, min_sy):
    """y_initial = (1 − w)·y_j + w·y_{j+1} (or ``given`` where it is not NaN), s = sign(Δ)
    (+1 for Δ = 0, a zero step), |Δ| and the step-direction origin."""
    for r in range(y_j.size):
        y0[r] = given[r] if given[r] == given[r] else (1.0 - w_j) * y_j[r] + w_j * y_next[r]
        delta = yf[r] - y0[r]
        s[r] = -1.0 if delta < 0.0 else 1.0
        size[r] = abs(delta)
        sy0[r] = s[r] * y0[r]
        inv[r] = 1.0 / size[r]
        max_sy[r] = -np.inf
        min_sy[r] = np.inf


@njit(nogil=True, cache=True, error_model="numpy")
def error_integrals(theta, target, iae, ise, itae, w_trap, w_time):
    """Trapezoid terms of ∫|e|, ∫e², ∫(t − t_step)|e| at one window sample, e = target − θ."""
    for r in range(theta.size):
        err = abs(target[r] - theta[r])
        iae[r] += err * w_trap
        ise[r] += err * err * w_trap
        itae[r] += err * w_time


@njit(nogil=True, cache=True, error_model="numpy")
def effort_sums(effort, e_abs, e_sq, e_max, w_left):
    """Left-sum terms of ∫|u|, ∫u² and the running max |u| at one window sample."""
    for r in range(effort.size):
        c = abs(effort[r])
        e_abs[r] += c * w_left
        e_sq[r] += c * c * w_left
        e_max[r] = c if c > e_max[r] else e_max[r]


@njit(nogil=True, cache=True, error_model="numpy")
def running_max(y, y_prev, y_next, s, max_sy, k, k_max, before, after):
    """First maximum of s·y over the window, its index and its neighbours (for the parabola)."""
    for r in range(y.size):
        sy = s[r] * y[r]
        up = sy > max_sy[r]
        max_sy[r] = sy if up else max_sy[r]
        k_max[r] = k if up else k_max[r]
        before[r] = s[r] * y_prev[r] if up else before[r]
        after[r] = s[r] * y_next[r] if up else after[r]


@njit(nogil=True, cache=True, error_model="numpy")
def running_min(y, s, min_sy):
    for r in range(y.size):
        sy = s[r] * y[r]
        min_sy[r] = sy if sy < min_sy[r] else min_sy[r]


@njit(nogil=True, cache=True, error_model="numpy")
def crossing_levels(y, y_prev, s, sy0, size, inv, lo, hi, k, k_lo, lo_a, lo_b, k_hi, hi_a, hi_b):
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
def band_exits(y, y_next, s, sy0, size, inv, band, k, k_out, out_a, out_b):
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
def finish(t, first, t_step, band, lo, hi, hold, zero_rtol, yf, y0, s, size, max_sy, k_max, before, after,
           min_sy, k_lo, lo_a, lo_b, k_hi, hi_a, hi_b, k_out, out_a, out_b, iae, ise, itae, e_abs, e_sq,
           e_max, a_max):
    """The metric definitions of ``step_metrics_batch`` from the running quantities (RESULTS rows).

    Crossing and band-exit samples are kept as s·y; z = (s·y − s·y_initial)/|Δ| here equals
    the batch code's s·(y − y_initial)/|Δ| bit for bit (s = ±1).
    """
    b = yf.size
    m = t.size - first
    out = np.full((len(RESULTS), b), np.nan)
    hold_time = hold * (t[-1] - t_step)
    for r in range(b):
        sr, sz, top = s[r], size[r], max_sy[r]
        largest = max(a_max[r], abs(top), abs(min_sy[r]))      # max |θ| over all samples
        delta = yf[r] - y0[r]
        out[0, r], out[1, r], out[2, r], out[16, r], out[17, r] = y0[r], yf[r], delta, 0.0, largest
        out[18, r], out[19, r] = (sr * top, sr * min_sy[r]) if sr > 0 else (sr * min_sy[r], sr * top)
        if not abs(delta) > zero_rtol * max(1.0, largest):
            out[16, r] = 1.0
            continue
        over = sr * (sr * top - yf[r])
        out[3, r] = 100.0 * (over if over > 0.0 else 0.0) / sz
        under = -sr * (sr * min_sy[r] - y0[r])
        out[4, r] = 100.0 * (under if under > 0.0 else 0.0) / sz
        k = int(k_max[r])
        if 0 < k < m - 1:            # parabola through the peak sample and its neighbours
            tb = t[first + k]
            h1 = tb - t[first + k - 1]
            h2 = t[first + k + 1] - tb
            d1 = (top - before[r]) / h1
            d2 = (after[r] - top) / h2
            curv = (d2 - d1) / (h1 + h2)
            slope = d1 + curv * h1
            x = 0.0
            if curv < 0.0:
                x = -slope / (2.0 * curv)
                x = -h1 if x < -h1 else (h2 if x > h2 else x)
            out[5, r] = sr * (top + slope * x + curv * x * x)
            out[6, r] = tb + x - t_step
        else:
            out[5, r] = sr * top
            out[6, r] = t[first + k] - t_step
        sy0 = sr * y0[r]
        if k_hi[r] >= 0:
            out[7, r] = (_crossing(t, first, int(k_hi[r]), hi, (hi_a[r] - sy0) / sz, (hi_b[r] - sy0) / sz)
                         - _crossing(t, first, int(k_lo[r]), lo, (lo_a[r] - sy0) / sz, (lo_b[r] - sy0) / sz))
        settled = True
        settling = 0.0
        if k_out[r] >= 0:
            kl = int(k_out[r])
            inside_end = kl < m - 1
            za = (out_a[r] - sy0) / sz
            zb = (out_b[r] - sy0) / sz
            level = 1.0 + band if za > 1.0 else 1.0 - band
            nxt = kl + 1 if inside_end else kl
            frac = (level - za) / (zb - za) if inside_end else 0.0
            exit_time = t[first + kl] + frac * (t[first + nxt] - t[first + kl])
            settled = inside_end and (t[-1] - exit_time >= hold_time)
            settling = exit_time - t_step
        out[8, r] = settling if settled else np.nan
        out[9, r] = 1.0 if settled else 0.0
        out[10, r], out[11, r], out[12, r] = 0.5 * iae[r], 0.5 * ise[r], 0.5 * itae[r]
        out[13, r], out[14, r], out[15, r] = e_abs[r], e_sq[r], e_max[r]
    return out


@njit(nogil=True, cache=True, error_model="numpy")
def _crossing(t, first, k, level, za, zb):
    """Interpolated time of a first crossing at window sample k (t[first] if k = 0)."""
    if k == 0:
        return t[first]
    frac = (level - za) / (zb - za)
    return t[first + k - 1] + frac * (t[first + k] - t[first + k - 1])
