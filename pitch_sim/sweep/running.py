"""Running step metrics over a chunk of members: the per-sample updates and the definitions.

Each update is a loop over the members of a chunk (SIMD across members) on the chunk's state
``m``, one 2-D array with a row per quantity (``STATE``), called once per sample by ``kernel``;
``window_sample`` makes every update of a window sample in one pass but the level crossings. From these running quantities ``finish``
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
#: Rows of a chunk's state array (one 2-D array, so that the compiler sees one base pointer and
#: vectorises every loop over members; separate arrays need a run-time overlap check per pair).
#: Y_A and Y_B hold θ_n and θ_{n−1} in turn; THETA, Q hold the state after the step (θ_{n+1}).
STATE = ("theta", "q", "y_a", "y_b", "integral", "held", "effort", "y0", "s", "size", "sy0", "inv",
         "max_sy", "k_max", "before", "after", "min_sy", "k_lo", "lo_a", "lo_b", "k_hi", "hi_a", "hi_b",
         "k_out", "out_a", "out_b", "iae", "ise", "itae", "e_abs", "e_sq", "e_max", "a_max", "saturated")
(THETA, Q, Y_A, Y_B, INTEGRAL, HELD, EFFORT, Y0, S, SIZE, SY0, INV, MAX_SY, K_MAX, BEFORE, AFTER, MIN_SY, K_LO,
 LO_A, LO_B, K_HI, HI_A, HI_B, K_OUT, OUT_A, OUT_B, IAE, ISE, ITAE, E_ABS, E_SQ, E_MAX, A_MAX, SATURATED) = range(34)


#: Members per chunk (a chunk's state, ~40 rows of MEMBERS doubles, stays in cache).
MEMBERS = 512
#: Spare columns after a chunk's members in every row of a 2-D state array, so that rows are not
#: a multiple of 4 KiB apart (with 512 members they would all fall in the same L1 cache sets).
PAD = 8
#: Columns of every state row, whatever the chunk's size: rows a compile-time constant apart
#: (``sample_pair`` indexes the state as one flat array).
STRIDE = MEMBERS + PAD


@njit(nogil=True, cache=True, error_model="numpy")
def rows(count, b):
    """A zero (count, STRIDE) array: the 2-D state of b ≤ MEMBERS members (loops run over the first b)."""
    if b > MEMBERS:
        raise ValueError("a chunk has at most MEMBERS members")
    return np.zeros((count, STRIDE))


@njit(nogil=True, cache=True, error_model="numpy")
def new_state(b, theta0, q0):
    """A chunk's state for b members starting at (θ0, q0): zeros, the level and band-exit
    indices −1."""
    m = rows(len(STATE), b)
    m[THETA, :b] = theta0
    m[Q, :b] = q0
    m[K_LO] = -1.0
    m[K_HI] = -1.0
    m[K_OUT] = -1.0
    return m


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
def abs_max(m, b, cur):
    """Running max |θ| (before the window; inside it max |θ| follows from the extremes)."""
    for r in range(b):
        a = abs(m[cur, r])
        m[A_MAX, r] = a if a > m[A_MAX, r] else m[A_MAX, r]


@njit(nogil=True, cache=True, error_model="numpy")
def initial(m, cur, w_j, given, yf):
    """y_initial = (1 − w)·y_j + w·y_{j+1} (or ``given`` where it is not NaN), s = sign(Δ)
    (+1 for Δ = 0, a zero step), |Δ| and the step-direction origin; y_{j+1} is row ``THETA``."""
    for r in range(given.size):
        y0 = given[r] if given[r] == given[r] else (1.0 - w_j) * m[cur, r] + w_j * m[THETA, r]
        delta = yf[r] - y0
        s = -1.0 if delta < 0.0 else 1.0
        m[Y0, r] = y0
        m[S, r] = s
        m[SIZE, r] = abs(delta)
        m[SY0, r] = s * y0
        m[INV, r] = 1.0 / abs(delta)
        m[MAX_SY, r] = -np.inf
        m[MIN_SY, r] = np.inf


@njit(nogil=True, cache=True, error_model="numpy")
def window_sample(m, cur, prev, target, k, w_trap, w_time, w_left, band):
    """Every running quantity of one window sample k, θ_n in row ``cur``, θ_{n−1} in ``prev``,
    θ_{n+1} in ``THETA``: the trapezoid terms of ∫|e|, ∫e², ∫(t − t_step)|e| (e = target − θ),
    the left-sum terms of ∫|u|, ∫u² and the running max |u| (u: row ``EFFORT``), the first
    maximum of s·y with its neighbours (for the parabola), the minimum of s·y, and the last
    sample outside |z − 1| ≤ band (s·y of it and of the sample after)."""
    for r in range(target.size):
        y = m[cur, r]
        err = abs(target[r] - y)
        m[IAE, r] += err * w_trap
        m[ISE, r] += err * err * w_trap
        m[ITAE, r] += err * w_time
        c = abs(m[EFFORT, r])
        m[E_ABS, r] += c * w_left
        m[E_SQ, r] += c * c * w_left
        m[E_MAX, r] = c if c > m[E_MAX, r] else m[E_MAX, r]
        s = m[S, r]
        sy = s * y
        up = sy > m[MAX_SY, r]
        m[MAX_SY, r] = sy if up else m[MAX_SY, r]
        m[K_MAX, r] = k if up else m[K_MAX, r]
        m[BEFORE, r] = s * m[prev, r] if up else m[BEFORE, r]
        m[AFTER, r] = s * m[THETA, r] if up else m[AFTER, r]
        m[MIN_SY, r] = sy if sy < m[MIN_SY, r] else m[MIN_SY, r]
        z = (sy - m[SY0, r]) * m[INV, r]
        if abs(abs(z - 1.0) - band) <= NEAR:
            z = (sy - m[SY0, r]) / m[SIZE, r]
        out = abs(z - 1.0) > band
        m[K_OUT, r] = k if out else m[K_OUT, r]
        m[OUT_A, r] = sy if out else m[OUT_A, r]
        m[OUT_B, r] = s * m[THETA, r] if out else m[OUT_B, r]


@njit(nogil=True, cache=True, error_model="numpy")
def crossing_levels(m, b, cur, prev, lo, hi, k):
    """First samples with z ≥ lo and z ≥ hi (s·y of it and of the sample before); returns how
    many members have not reached hi yet."""
    open_members = 0
    for r in range(b):
        s = m[S, r]
        sy = s * m[cur, r]
        z = (sy - m[SY0, r]) * m[INV, r]
        if abs(z - lo) <= NEAR or abs(z - hi) <= NEAR:
            z = (sy - m[SY0, r]) / m[SIZE, r]
        before = s * m[prev, r]
        new_lo = m[K_LO, r] < 0.0 and z >= lo
        m[K_LO, r] = k if new_lo else m[K_LO, r]
        m[LO_A, r] = before if new_lo else m[LO_A, r]
        m[LO_B, r] = sy if new_lo else m[LO_B, r]
        new_hi = m[K_HI, r] < 0.0 and z >= hi
        m[K_HI, r] = k if new_hi else m[K_HI, r]
        m[HI_A, r] = before if new_hi else m[HI_A, r]
        m[HI_B, r] = sy if new_hi else m[HI_B, r]
        open_members += 1 if m[K_HI, r] < 0.0 else 0
    return open_members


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
