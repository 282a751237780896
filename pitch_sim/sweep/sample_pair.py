"""Two samples of the ideal loop in one pass over a chunk's members, compiled.

Samples n and n + 1 (n even) of every member: the PD law and the RK4 map of ``kernel._step_pd``,
then, both in the post-step window (``step_pair``), the running metrics of
``running.window_sample``, the level crossings of ``running.crossing_levels`` and the saturation
count, or, both before it (``step_pair_before``), the running max |θ| of ``running.abs_max`` —
the same operations in the same order, so the same numbers to the bit (test_sweep.py). What differs is where a member's
running quantities live between the two samples: in registers. The window's updates are
read-modify-writes of ~20 rows a sample, and on Zen 1 (each 256-bit load or store split in two)
the per-sample passes are bound by those memory operations; loaded and stored once for two
samples, they take ~0.7× the time (bench/sweep_parts.py). The pass indexes the state as one flat
array with rows ``running.STRIDE`` apart, so that every address is a compile-time offset and the
compiler vectorises it without run-time overlap checks. ``_window`` and ``_crossing`` are
``running``'s per-member updates written as selects (the division of the exact z made always):
``running``'s scalar passes keep their branch, which there costs less (measured: the select
form made window_sample's pass slower).

It applies where the kernel's per-sample loop has nothing else to do (``kernel._run_chunk``):
the ideal loop (no flight-like model), every member with Ki = 0, the law at every step (control
period 1), and neither sample the one that y_initial is interpolated from. (With the integral
in pairs too, the kernel took about twice as long to compile as without pairs: a PID chunk takes
its samples one at a time.)
"""

from numba import njit

from .law import pd_only
from .running import (A_MAX, AFTER, BEFORE, E_ABS, E_MAX, E_SQ, EFFORT, HELD, HI_A, HI_B, IAE, INV, ISE, ITAE, K_HI,
                      K_LO, K_MAX, K_OUT, LO_A, LO_B, MAX_SY, MIN_SY, NEAR, OUT_A, OUT_B, Q, S, SATURATED, SIZE,
                      STRIDE, SY0, THETA, Y_A, Y_B)


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def _advance(par, r, y, v, u_shape):
    """The law of member r on (θ, q) = (y, v) (``law.pd_only``), then the RK4 map: (u, effort,
    θ', q')."""
    u = pd_only(par, r, y, v)
    total = u + par[13, r] * u_shape
    effort = u + par[18, r] * u_shape
    return u, effort, par[0, r] * y + par[1, r] * v + par[4, r] * total, par[2, r] * y + par[3, r] * v + par[5, r] * total


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def _window(k, y, y_prev, y_next, effort, target, w_trap, w_time, w_left, band, s, sy0, inv, size, acc):
    """``running.window_sample`` of one member on its quantities ``acc`` (returned updated)."""
    iae, ise, itae, e_abs, e_sq, e_max, max_sy, k_max, before, after, min_sy, k_out, out_a, out_b = acc
    err = abs(target - y)
    iae += err * w_trap
    ise += err * err * w_trap
    itae += err * w_time
    c = abs(effort)
    e_abs += c * w_left
    e_sq += c * c * w_left
    e_max = c if c > e_max else e_max
    sy = s * y
    up = sy > max_sy
    max_sy = sy if up else max_sy
    k_max = k if up else k_max
    before = s * y_prev if up else before
    after = s * y_next if up else after
    min_sy = sy if sy < min_sy else min_sy
    z = (sy - sy0) * inv
    exact = (sy - sy0) / size
    z = exact if abs(abs(z - 1.0) - band) <= NEAR else z
    out = abs(z - 1.0) > band
    k_out = k if out else k_out
    out_a = sy if out else out_a
    out_b = s * y_next if out else out_b
    return iae, ise, itae, e_abs, e_sq, e_max, max_sy, k_max, before, after, min_sy, k_out, out_a, out_b


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def _crossing(k, y, y_prev, lo, hi, s, sy0, inv, size, cross):
    """``running.crossing_levels`` of one member on its crossing quantities ``cross``."""
    k_lo, lo_a, lo_b, k_hi, hi_a, hi_b = cross
    sy = s * y
    z = (sy - sy0) * inv
    exact = (sy - sy0) / size
    z = exact if (abs(z - lo) <= NEAR or abs(z - hi) <= NEAR) else z
    before = s * y_prev
    new_lo = k_lo < 0.0 and z >= lo
    k_lo = k if new_lo else k_lo
    lo_a = before if new_lo else lo_a
    lo_b = sy if new_lo else lo_b
    new_hi = k_hi < 0.0 and z >= hi
    k_hi = k if new_hi else k_hi
    hi_a = before if new_hi else hi_a
    hi_b = sy if new_hi else hi_b
    return k_lo, lo_a, lo_b, k_hi, hi_a, hi_b


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def _two_samples(par, mf, r, shape0, shape1):
    """Member r's law and map at samples n and n + 1 from its state rows: (θ_n, θ_{n+1}, u_n,
    u_{n+1}, effort_n, effort_{n+1}, θ_{n+2}, q_{n+2})."""
    W = STRIDE
    y0 = mf[THETA * W + r]
    u0, e0, y1, v1 = _advance(par, r, y0, mf[Q * W + r], shape0)
    u1, e1, y2, v2 = _advance(par, r, y1, v1, shape1)
    return y0, y1, u0, u1, e0, e1, y2, v2


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def _keep(mf, r, y0, y1, y2, v2, u1, e1):
    """Member r's rows after sample n + 1: θ_n and θ_{n+1} in Y_A, Y_B (n even), the state, the
    held command and the effort."""
    W = STRIDE
    mf[Y_A * W + r] = y0
    mf[Y_B * W + r] = y1
    mf[THETA * W + r] = y2
    mf[Q * W + r] = v2
    mf[HELD * W + r] = u1
    mf[EFFORT * W + r] = e1


@njit(nogil=True, cache=True, error_model="numpy")
def step_pair(par, m, target, k, w0, w1, shape0, shape1, band, lo, hi, rising):
    """Samples n (even) and n + 1 of every member: window samples k and k + 1, time weights
    ``w0`` and ``w1`` (trapezoid, time-weighted, left sum), input shapes ``shape0`` and
    ``shape1``; level crossings when ``rising``. Returns how many members have not reached hi
    (``running.crossing_levels``; 0 when not rising)."""
    b = target.size
    mf = m.reshape(m.size)
    W = STRIDE
    open_members = 0
    for r in range(b):
        y_prev = mf[Y_B * W + r]       # θ_{n−1}: n is even
        y0, y1, u0, u1, e0, e1, y2, v2 = _two_samples(par, mf, r, shape0, shape1)
        s, sy0, inv, size, tg, lim = mf[S * W + r], mf[SY0 * W + r], mf[INV * W + r], mf[SIZE * W + r], target[r], par[11, r]
        acc = (mf[IAE * W + r], mf[ISE * W + r], mf[ITAE * W + r], mf[E_ABS * W + r], mf[E_SQ * W + r],
               mf[E_MAX * W + r], mf[MAX_SY * W + r], mf[K_MAX * W + r], mf[BEFORE * W + r], mf[AFTER * W + r],
               mf[MIN_SY * W + r], mf[K_OUT * W + r], mf[OUT_A * W + r], mf[OUT_B * W + r])
        acc = _window(k, y0, y_prev, y1, e0, tg, w0[0], w0[1], w0[2], band, s, sy0, inv, size, acc)
        cross = (mf[K_LO * W + r], mf[LO_A * W + r], mf[LO_B * W + r], mf[K_HI * W + r], mf[HI_A * W + r],
                 mf[HI_B * W + r])
        if rising:
            cross = _crossing(k, y0, y_prev, lo, hi, s, sy0, inv, size, cross)
        saturated = mf[SATURATED * W + r] + (1.0 if abs(u0) >= lim else 0.0)
        acc = _window(k + 1.0, y1, y0, y2, e1, tg, w1[0], w1[1], w1[2], band, s, sy0, inv, size, acc)
        if rising:
            cross = _crossing(k + 1.0, y1, y0, lo, hi, s, sy0, inv, size, cross)
        mf[SATURATED * W + r] = saturated + (1.0 if abs(u1) >= lim else 0.0)
        (mf[IAE * W + r], mf[ISE * W + r], mf[ITAE * W + r], mf[E_ABS * W + r], mf[E_SQ * W + r],
         mf[E_MAX * W + r], mf[MAX_SY * W + r], mf[K_MAX * W + r], mf[BEFORE * W + r], mf[AFTER * W + r],
         mf[MIN_SY * W + r], mf[K_OUT * W + r], mf[OUT_A * W + r], mf[OUT_B * W + r]) = acc
        (mf[K_LO * W + r], mf[LO_A * W + r], mf[LO_B * W + r], mf[K_HI * W + r], mf[HI_A * W + r],
         mf[HI_B * W + r]) = cross
        open_members += 1 if cross[3] < 0.0 else 0
        _keep(mf, r, y0, y1, y2, v2, u1, e1)
    return open_members if rising else 0


@njit(nogil=True, cache=True, error_model="numpy")
def step_pair_before(par, m, b, shape0, shape1):
    """Samples n (even) and n + 1 before the window of every member: the law, the map and the
    running max |θ| (``running.abs_max``), input shapes ``shape0`` and ``shape1``."""
    mf = m.reshape(m.size)
    W = STRIDE
    for r in range(b):
        y0, y1, _, u1, _, e1, y2, v2 = _two_samples(par, mf, r, shape0, shape1)
        a_max = mf[A_MAX * W + r]
        a = abs(y0)
        a_max = a if a > a_max else a_max
        a = abs(y1)
        mf[A_MAX * W + r] = a if a > a_max else a_max
        _keep(mf, r, y0, y1, y2, v2, u1, e1)
