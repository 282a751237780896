"""The closed loop over a block of members, stepped in time with its metrics computed on the fly.

One compiled kernel (numba, ``nogil``). For every member it runs exactly the engine's loop —
``PDController.moment`` (saturation, feed-forward, integral with conditional-integration
anti-windup and integral_limit; every ``control_period`` steps, the command held between)
then ``Stepper.step`` with the member's RK4 coefficients (``integrator.rk4_coefficients``) —
and, per sample, updates the running metrics of ``running`` (no trajectory is kept).

Members are taken ``MEMBERS`` at a time; time runs in the outer loop and every update is a
short loop over the members of the chunk (one array per quantity, SIMD across members, all
of a chunk's state in cache). The effort is the command, as in ``evaluation.evaluate``
(open loop the input moment, via the ``effort_input`` row = magnitude).
Member parameters come in the rows of ``par`` (``PARAMS``), results in the rows of the
returned array (``RESULTS``): the ``StepMetrics`` fields plus ``zero_step`` (1 where
y_final − y_initial is a zero step; the metrics are then NaN), ``max_abs_theta`` and the
window's largest and smallest θ. A ``y_initial`` row that is not NaN replaces the
interpolated y_initial (the no-step rule of ``evaluation.judge``).
"""

import numpy as np
from numba import njit

from . import running
from .running import RESULTS, R  # noqa: F401  (the kernel's result rows)

#: Rows of the parameter array, one column per member.
PARAMS = ("p00", "p01", "p10", "p11", "g0", "g1", "kp", "kd", "theta_ref", "feedforward_moment",
          "ki", "moment_limit", "integral_bound", "magnitude", "theta0", "q0", "y_final", "target",
          "effort_input", "y_initial")
#: Members per chunk (a chunk's state, ~40 arrays of MEMBERS doubles, stays in cache).
MEMBERS = 512
P = {name: i for i, name in enumerate(PARAMS)}


@njit(nogil=True, cache=True, error_model="numpy")
def run_block(par, t, shape_in, dt, period, first, j, w_j, t_step, band, lo, hi, hold, zero_rtol):
    """Run the members (columns of ``par``) over t (n+1 samples); returns the results.

    ``shape_in`` is the input profile at unit magnitude on t (u_in = magnitude·shape); the
    law runs every ``period`` steps (the scenario's control_period) and its command is held;
    the post-step window starts at sample ``first``; y_initial = (1 − w_j)·y_j + w_j·y_{j+1};
    band, (lo, hi), hold and zero_rtol are the options of ``step_metrics_batch``.
    """
    weights = running.time_weights(t, first, t_step)
    out = np.empty((len(running.RESULTS), par.shape[1]))
    for lo_m in range(0, par.shape[1], MEMBERS):
        chunk = np.ascontiguousarray(par[:, lo_m:lo_m + MEMBERS])
        out[:, lo_m:lo_m + MEMBERS] = _run_chunk(chunk, t, shape_in, dt, period, first, j, w_j, t_step,
                                                 weights, band, lo, hi, hold, zero_rtol)
    return out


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
            running.abs_max(y_cur, a_max)
        if n == j:
            running.initial(y_cur, th, w_j, par[19], yf, y0, s, size, sy0, inv, max_sy, min_sy)
        if n >= first:
            k = float(n - first)
            running.error_integrals(y_cur, target, iae, ise, itae, weights[0, n], weights[1, n])
            running.effort_sums(effort, e_abs, e_sq, e_max, weights[2, n])
            running.running_max(y_cur, y_prev, th, s, max_sy, k, k_max, before, after)
            running.running_min(y_cur, s, min_sy)
            if rising:
                rising = running.crossing_levels(y_cur, y_prev, s, sy0, size, inv, lo, hi, k, k_lo, lo_a, lo_b,
                                          k_hi, hi_a, hi_b)
            running.band_exits(y_cur, th, s, sy0, size, inv, band, k, k_out, out_a, out_b)
    return running.finish(t, first, t_step, band, lo, hi, hold, zero_rtol, yf, y0, s, size, max_sy, k_max,
                          before, after, min_sy, k_lo, lo_a, lo_b, k_hi, hi_a, hi_b, k_out, out_a, out_b,
                          iae, ise, itae, e_abs, e_sq, e_max, a_max)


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
