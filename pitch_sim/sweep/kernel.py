"""The closed loop over a block of members, stepped in time with its metrics computed on the fly.

One compiled kernel (numba, ``nogil``). For every member it runs exactly the engine's loop —
``PDController.moment`` (saturation, feed-forward, integral with conditional-integration
anti-windup and integral_limit; every ``control_period`` steps, the command held between)
then ``Stepper.step`` with the member's RK4 coefficients (``integrator.rk4_coefficients``) —
and, per sample, updates the running metrics of ``running`` (no trajectory is kept). With the
flight-like models on (``flight_kernel``) a step is ``PlantSimulation.step``'s: the law on the
measured state, the command through the actuator, the air's moment added. ``saturated`` is the
percent of the window's steps whose command is at the moment limit.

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

from . import flight_kernel, running
from .running import RESULTS, R  # noqa: F401  (the kernel's result rows)

#: Rows of the parameter array, one column per member.
PARAMS = ("p00", "p01", "p10", "p11", "g0", "g1", "kp", "kd", "theta_ref", "feedforward_moment",
          "ki", "moment_limit", "integral_bound", "magnitude", "theta0", "q0", "y_final", "target",
          "effort_input", "y_initial")
#: Members per chunk (a chunk's state, ~40 arrays of MEMBERS doubles, stays in cache).
MEMBERS = 512
P = {name: i for i, name in enumerate(PARAMS)}
SATURATED = running.R["saturated"]


@njit(nogil=True, cache=True, error_model="numpy")
def run_block(par, t, shape_in, dt, period, first, j, w_j, t_step, band, lo, hi, hold, zero_rtol,
              fpar, keys, sensor_ring, actuator_ring):
    """Run the members (columns of ``par``) over t (n+1 samples); returns the results.

    ``shape_in`` is the input profile at unit magnitude on t (u_in = magnitude·shape); the
    law runs every ``period`` steps (the scenario's control_period) and its command is held;
    the post-step window starts at sample ``first``; y_initial = (1 − w_j)·y_j + w_j·y_{j+1};
    band, (lo, hi), hold and zero_rtol are the options of ``step_metrics_batch``. ``fpar`` and
    ``keys`` (``flight_kernel.pack_flight``; zero columns: the ideal loop) give the flight-like
    models, with rings of ``sensor_ring`` and ``actuator_ring`` slots for their delay lines.
    """
    weights = running.time_weights(t, first, t_step)
    out = np.empty((len(running.RESULTS), par.shape[1]))
    for lo_m in range(0, par.shape[1], MEMBERS):
        chunk = np.ascontiguousarray(par[:, lo_m:lo_m + MEMBERS])
        flight = fpar.shape[1] > 0
        fchunk = np.ascontiguousarray(fpar[:, lo_m:lo_m + MEMBERS]) if flight else fpar
        kchunk = np.ascontiguousarray(keys[:, lo_m:lo_m + MEMBERS]) if flight else keys
        out[:, lo_m:lo_m + MEMBERS] = _run_chunk(chunk, t, shape_in, dt, period, first, j, w_j, t_step,
                                                 weights, band, lo, hi, hold, zero_rtol, flight, fchunk, kchunk,
                                                 sensor_ring, actuator_ring)
    return out


@njit(nogil=True, cache=True, error_model="numpy")
def _run_chunk(par, t, shape_in, dt, period, first, j, w_j, t_step, weights, band, lo, hi, hold, zero_rtol,
               flight, fpar, keys, sensor_ring, actuator_ring):
    b = par.shape[1]
    lim = par[11]
    saturated = np.zeros(b)
    scratch_a, scratch_b = np.zeros(b), np.zeros(b)  # (seen as float64 and as uint64 by fill_normals)
    state = (np.zeros(b), np.zeros((sensor_ring, b)), np.zeros((sensor_ring, b)), np.zeros(b), np.zeros(b),
             np.zeros((actuator_ring, b)), np.zeros(b), np.zeros(b), np.zeros(b), flight_kernel.streams_on(fpar),
             np.zeros((6, b)), scratch_a, scratch_a.view(np.uint64), scratch_b, scratch_b.view(np.uint64),
             flight_kernel.chunk_plan(fpar), np.zeros(b), np.zeros(b), np.zeros((2, 6, b)), np.full(6, -1))
    if flight:
        flight_kernel.start(fpar, keys, state[0], state[7], state[8])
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
        if flight:
            _step_flight(par, fpar, keys, n, th, q, integ, held, n % period == 0, shape_in[n],
                         period * dt if n > 0 else 0.0, y_cur, effort, state)
        else:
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
            for r in range(b):
                saturated[r] += 1.0 if abs(held[r]) >= lim[r] else 0.0
    out = running.finish(t, first, t_step, band, lo, hi, hold, zero_rtol, yf, y0, s, size, max_sy, k_max,
                         before, after, min_sy, k_lo, lo_a, lo_b, k_hi, hi_a, hi_b, k_out, out_a, out_b,
                         iae, ise, itae, e_abs, e_sq, e_max, a_max)
    out[SATURATED] = 100.0 * saturated / (last + 1 - first)
    return out


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def _pd_law(kp, kd, ref, ffm, ki, lim, ibound, y, v, z, gap):
    """PDController.moment operation for operation, written branch-free: (u, integral). With
    Ki = 0 the integral stays 0 and adds +0.0; a zero feed-forward moment adds +0.0."""
    error = ref - y
    u = kp * error - kd * v
    u = u + ffm
    s = u + ki * z
    saturated = abs(s) >= lim and s * error > 0
    z_new = z + error * gap
    z_new = -ibound if -ibound > z_new else z_new   # min(max(z, −bound), bound)
    z_new = ibound if ibound < z_new else z_new
    z = z_new if (ki != 0.0 and not saturated) else z
    u = u + ki * z
    u = lim if u > lim else (-lim if u < -lim else u)
    return u, z


@njit(nogil=True, cache=True, error_model="numpy")
def _step_members(par, th, q, integ, held, control, u_shape, gap, theta_out, effort_out):
    """One engine step of every member: θ_n and the effort recorded, then (θ, q) advanced in place.

    At a control instant (``control``) the law runs with ``gap`` = time since its previous
    run (0 the first time) and its command is kept in ``held``; otherwise ``held`` is applied.
    """
    p00, p01, p10, p11, g0, g1 = par[0], par[1], par[2], par[3], par[4], par[5]
    kp, kd, ref, ffm, ki, lim, ibound, mag = par[6], par[7], par[8], par[9], par[10], par[11], par[12], par[13]
    effort_input = par[18]
    for r in range(th.size):
        y = th[r]
        v = q[r]
        if control:
            u, integ[r] = _pd_law(kp[r], kd[r], ref[r], ffm[r], ki[r], lim[r], ibound[r], y, v, integ[r], gap)
            held[r] = u
        else:
            u = held[r]
        total = u + mag[r] * u_shape
        theta_out[r] = y
        effort_out[r] = u + effort_input[r] * u_shape
        th[r] = p00[r] * y + p01[r] * v + g0[r] * total
        q[r] = p10[r] * y + p11[r] * v + g1[r] * total


@njit(nogil=True, cache=True, error_model="numpy")
def _step_flight(par, fpar, keys, n, th, q, integ, held, control, u_shape, gap, theta_out, effort_out, state):
    """One step of ``PlantSimulation`` with the flight-like models (``flight_kernel``): the law on
    the measured state, its command through the actuator, the air's moment added, then the plant."""
    bias, ring_th, ring_q, seen_th, seen_q, ring_a, a_out, gx0, gx1, on, e, fa, ia, fb, ib, plan, applied, d, pairs, \
        paired = state
    flight_kernel.fill_normals(keys, on, n, e, pairs, paired, fa, ia, fb, ib)
    flight_kernel.measure(fpar, e, n, th, q, bias, ring_th, ring_q, seen_th, seen_q, plan)
    kp, kd, ref, ffm, ki, lim, ibound, mag = par[6], par[7], par[8], par[9], par[10], par[11], par[12], par[13]
    if control:
        for r in range(th.size):
            held[r], integ[r] = _pd_law(kp[r], kd[r], ref[r], ffm[r], ki[r], lim[r], ibound[r], seen_th[r],
                                        seen_q[r], integ[r], gap)
    flight_kernel.actuate(fpar, n, held, ring_a, a_out, applied, plan)
    flight_kernel.air(fpar, e, gx0, gx1, d)
    p00, p01, p10, p11, g0, g1 = par[0], par[1], par[2], par[3], par[4], par[5]
    effort_input = par[18]
    for r in range(th.size):
        y = th[r]
        v = q[r]
        u_in = mag[r] * u_shape
        total = applied[r] + u_in
        total += d[r]
        theta_out[r] = y
        effort_out[r] = total - u_in if effort_input[r] == 0.0 else total
        th[r] = p00[r] * y + p01[r] * v + g0[r] * total
        q[r] = p10[r] * y + p11[r] * v + g1[r] * total


def drop_stale_cache():
    """Forget the compiled kernel when a module it compiles in changed. numba checks a cached
    function against its own file only, and ``run_block`` inlines ``flight_kernel``, ``normals``
    and ``running``: an edit there alone would load the old machine code. A digest of the four
    sources is kept beside numba's cache; when it differs, this module's cache entries go."""
    import hashlib
    from pathlib import Path

    here = Path(__file__).resolve().parent
    digest = hashlib.sha256(b"".join((here / f"{name}.py").read_bytes()
                                     for name in ("kernel", "flight_kernel", "normals", "running"))).hexdigest()
    try:
        folder = Path(run_block._cache._cache_path)
        stamp = folder / "kernel.sources.sha256"
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for entry in folder.glob("kernel.*.nb[ci]"):
            entry.unlink()
        folder.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except (AttributeError, OSError):  # (another numba's cache layout, a read-only install: numba's own check)
        pass


drop_stale_cache()


def no_flight(members=0):
    """The flight arguments of ``run_block`` for the ideal loop (zero columns), or all models off
    for ``members`` members."""
    return (np.zeros((len(flight_kernel.FPARAMS), members)), np.zeros((6, members), dtype=np.uint64), 1, 1)


def compile_now():
    """Compile (or load from numba's cache) the kernel on a tiny problem; returns seconds."""
    import time

    start = time.perf_counter()
    t = np.arange(11) * 0.1
    par = np.zeros((len(PARAMS), 2))
    par[P["p00"]] = par[P["p11"]] = 1.0
    par[P["moment_limit"]] = par[P["integral_bound"]] = np.inf
    run_block(par, t, np.ones_like(t), 0.1, 1, 0, 0, 0.0, 0.0, 0.02, 0.1, 0.9, 0.1, 1e-12, *no_flight())
    fpar, keys, rs, ra = no_flight(2)
    fpar[flight_kernel.F["sensor_on"]] = 1.0
    run_block(par, t, np.ones_like(t), 0.1, 1, 0, 0, 0.0, 0.0, 0.02, 0.1, 0.9, 0.1, 1e-12, fpar, keys, rs, ra)
    return time.perf_counter() - start


if __name__ == "__main__":
    print(f"pitch_sim sweep kernel ready ({compile_now():.1f} s)")
