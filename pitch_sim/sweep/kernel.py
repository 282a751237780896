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
short loop over the members of the chunk (SIMD across members, all of a chunk's state in
cache). A chunk's state is one 2-D array, a row per quantity (``running.STATE``), rows
``running.STRIDE`` = MEMBERS + ``running.PAD`` columns whatever the chunk's size: with one base pointer the compiler needs no
run-time overlap check per pair of arrays (with a dozen separate arrays it gave up
vectorising), and rows not 4 KiB apart do not fight for the same L1 cache sets. A chunk whose
members all have Ki = 0 runs the PD law without the integral (same numbers to the bit) and, in
the ideal loop at control period 1, takes its samples two at a time (``sample_pair``; the same
numbers to the bit). The effort is the command, as in ``evaluation.evaluate``
(open loop the input moment, via the ``effort_input`` row = magnitude).
Member parameters come in the rows of ``par`` (``PARAMS``), results in the rows of the
returned array (``RESULTS``): the ``StepMetrics`` fields plus ``zero_step`` (1 where
y_final − y_initial is a zero step; the metrics are then NaN), ``max_abs_theta`` and the
window's largest and smallest θ. A ``y_initial`` row that is not NaN replaces the
interpolated y_initial (the no-step rule of ``evaluation.judge``).
"""

import numpy as np
from numba import njit

from . import flight_kernel, law, running, sample_pair
from .running import RESULTS, R  # noqa: F401  (the kernel's result rows)

#: Rows of the parameter array, one column per member.
PARAMS = ("p00", "p01", "p10", "p11", "g0", "g1", "kp", "kd", "theta_ref", "feedforward_moment",
          "ki", "moment_limit", "integral_bound", "magnitude", "theta0", "q0", "y_final", "target",
          "effort_input", "y_initial")
MEMBERS = running.MEMBERS  # (members per chunk)
P = {name: i for i, name in enumerate(PARAMS)}
SATURATED = running.R["saturated"]


@njit(nogil=True, cache=True, error_model="numpy")
def run_block(par, t, shape_in, dt, period, first, j, w_j, t_step, band, lo, hi, hold, zero_rtol,
              fpar, keys, sensor_ring, actuator_ring, pairs=True):
    """Run the members (columns of ``par``) over t (n+1 samples); returns the results.

    ``shape_in`` is the input profile at unit magnitude on t (u_in = magnitude·shape); the
    law runs every ``period`` steps (the scenario's control_period) and its command is held;
    the post-step window starts at sample ``first``; y_initial = (1 − w_j)·y_j + w_j·y_{j+1};
    band, (lo, hi), hold and zero_rtol are the options of ``step_metrics_batch``. ``fpar`` and
    ``keys`` (``flight_kernel.pack_flight``; zero columns: the ideal loop) give the flight-like
    models, with rings of ``sensor_ring`` and ``actuator_ring`` slots for their delay lines.
    ``pairs``: window samples two at a time where ``sample_pair`` applies (the same numbers;
    False only to compare).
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
                                                 sensor_ring, actuator_ring, pairs)
    return out


@njit(nogil=True, cache=True, error_model="numpy")
def _run_chunk(par, t, shape_in, dt, period, first, j, w_j, t_step, weights, band, lo, hi, hold, zero_rtol,
               flight, fpar, keys, sensor_ring, actuator_ring, pairs):
    b = par.shape[1]
    m = running.new_state(b, par[14], par[15])    # (θ0, q0)
    fstate = flight_kernel.new_state(fpar, keys, sensor_ring, actuator_ring)
    last = t.size - 1
    lim, yf, target, given = par[11], par[16], par[17], par[19]
    rising = b
    integral = False       # (some member with Ki ≠ 0: the full law; else the PD law alone)
    for r in range(b):
        integral = integral or par[10, r] != 0.0
    paired = pairs and not flight and not integral and period == 1
    n = 0
    while n <= last:
        if paired and n % 2 == 0 and n < last and j != n and j != n + 1 and (n >= first or n + 1 < first):
            if n >= first:
                rising = sample_pair.step_pair(par, m, target, float(n - first), weights[:, n], weights[:, n + 1],
                                               shape_in[n], shape_in[n + 1], band, lo, hi, rising)
            else:
                sample_pair.step_pair_before(par, m, b, shape_in[n], shape_in[n + 1])
            n += 2
            continue
        cur, prev = (running.Y_A, running.Y_B) if n % 2 == 0 else (running.Y_B, running.Y_A)
        gap = period * dt if n > 0 else 0.0
        if flight:
            _step_flight(par, m, fpar, keys, n, n % period == 0, integral, shape_in[n], gap, cur, fstate)
        elif n % period == 0 and not integral:
            _step_pd(par, m, shape_in[n], cur)
        elif n % period == 0:
            _step_members(par, m, shape_in[n], gap, cur)
        else:
            _step_held(par, m, shape_in[n], cur)
        if n < first:
            running.abs_max(m, b, cur)
        if n == j:
            running.initial(m, cur, w_j, given, yf)
        if n >= first:
            k = float(n - first)
            running.window_sample(m, cur, prev, target, k, weights[0, n], weights[1, n], weights[2, n], band)
            if rising:
                rising = running.crossing_levels(m, b, cur, prev, lo, hi, k)
            for r in range(b):
                m[running.SATURATED, r] += 1.0 if abs(m[running.HELD, r]) >= lim[r] else 0.0
        n += 1
    R_ = running
    out = R_.finish(t, first, t_step, band, lo, hi, hold, zero_rtol, yf, m[R_.Y0, :b], m[R_.S, :b], m[R_.SIZE, :b],
                         m[R_.MAX_SY, :b], m[R_.K_MAX, :b], m[R_.BEFORE, :b], m[R_.AFTER, :b], m[R_.MIN_SY, :b], m[R_.K_LO, :b],
                         m[R_.LO_A, :b], m[R_.LO_B, :b], m[R_.K_HI, :b], m[R_.HI_A, :b], m[R_.HI_B, :b], m[R_.K_OUT, :b], m[R_.OUT_A, :b],
                         m[R_.OUT_B, :b], m[R_.IAE, :b], m[R_.ISE, :b], m[R_.ITAE, :b], m[R_.E_ABS, :b], m[R_.E_SQ, :b], m[R_.E_MAX, :b],
                         m[R_.A_MAX, :b])
    out[SATURATED] = 100.0 * m[running.SATURATED, :b] / (last + 1 - first)
    return out


@njit(nogil=True, cache=True, error_model="numpy")
def _step_members(par, m, u_shape, gap, cur):
    """One engine step of every member at a control instant: θ_n (row ``cur``) and the effort
    recorded, the law run with ``gap`` = time since its previous run (0 the first time), its
    command kept in row HELD, then (θ, q) advanced in place."""
    for r in range(par.shape[1]):
        y = m[running.THETA, r]
        v = m[running.Q, r]
        u, m[running.INTEGRAL, r] = law.pd_law(par[6, r], par[7, r], par[8, r], par[9, r], par[10, r], par[11, r],
                                            par[12, r], y, v, m[running.INTEGRAL, r], gap)
        m[running.HELD, r] = u
        _advance(par, m, r, y, v, u, u_shape, cur)


@njit(nogil=True, cache=True, error_model="numpy")
def _step_pd(par, m, u_shape, cur):
    """``_step_members`` for a chunk whose members all have Ki = 0: ``law.pd_law`` without the
    integral (which stays 0 and adds +0.0, kept, so the numbers are the same to the bit)."""
    for r in range(par.shape[1]):
        y = m[running.THETA, r]
        v = m[running.Q, r]
        u = law.pd_only(par, r, y, v)
        m[running.HELD, r] = u
        _advance(par, m, r, y, v, u, u_shape, cur)


@njit(nogil=True, cache=True, error_model="numpy")
def _step_held(par, m, u_shape, cur):
    """One engine step of every member between control instants: the held command applied."""
    for r in range(par.shape[1]):
        _advance(par, m, r, m[running.THETA, r], m[running.Q, r], m[running.HELD, r], u_shape, cur)


@njit(inline="always", nogil=True, cache=True, error_model="numpy")
def _advance(par, m, r, y, v, u, u_shape, cur):
    """θ_n and the effort of member r recorded, then its (θ, q) advanced by the RK4 map with
    u + magnitude·shape held over the step."""
    total = u + par[13, r] * u_shape
    m[cur, r] = y
    m[running.EFFORT, r] = u + par[18, r] * u_shape
    m[running.THETA, r] = par[0, r] * y + par[1, r] * v + par[4, r] * total
    m[running.Q, r] = par[2, r] * y + par[3, r] * v + par[5, r] * total


@njit(nogil=True, cache=True, error_model="numpy")
def _step_flight(par, m, fpar, keys, n, control, integral, u_shape, gap, cur, fs):
    """One step of ``PlantSimulation`` with the flight-like models (``flight_kernel``): the law on
    the measured state, its command through the actuator, the air's moment added, then the plant."""
    F_ = flight_kernel
    F_.fill_normals(keys, n, fs)
    F_.measure(fpar, n, m, fs)
    if control and not integral:
        for r in range(par.shape[1]):
            m[running.HELD, r] = law.pd_only(par, r, fs.rows[F_.SEEN_TH, r], fs.rows[F_.SEEN_Q, r])
    elif control:
        for r in range(par.shape[1]):
            m[running.HELD, r], m[running.INTEGRAL, r] = law.pd_law(
                par[6, r], par[7, r], par[8, r], par[9, r], par[10, r], par[11, r], par[12, r],
                fs.rows[F_.SEEN_TH, r], fs.rows[F_.SEEN_Q, r], m[running.INTEGRAL, r], gap)
    F_.actuate(fpar, n, m, fs)
    F_.air(fpar, n, fs)
    for r in range(par.shape[1]):
        y = m[running.THETA, r]
        v = m[running.Q, r]
        u_in = par[13, r] * u_shape
        total = fs.rows[F_.APPLIED, r] + u_in
        total += fs.rows[F_.D, r]
        m[cur, r] = y
        m[running.EFFORT, r] = total - u_in if par[18, r] == 0.0 else total
        m[running.THETA, r] = par[0, r] * y + par[1, r] * v + par[4, r] * total
        m[running.Q, r] = par[2, r] * y + par[3, r] * v + par[5, r] * total


#: The modules whose compiled functions make the kernel (their sources' digest: ``drop_stale_cache``).
MODULES = ("kernel", "flight_kernel", "law", "normals", "running", "sample_pair")


def drop_stale_cache():
    """Forget the compiled kernel when a module it compiles in changed. numba checks a cached
    function against its own file only, and ``run_block`` inlines ``flight_kernel``, ``normals``
    and ``running``, whose functions inline each other (``flight_kernel.fill_normals`` inlines
    ``normals.fill_pair``): an edit in one alone would load the old machine code of the others.
    A digest of the four sources is kept beside numba's cache; when it differs, the cache entries
    of all four go (only this module's went before, so an edit of normals.py alone ran the
    fill_normals compiled from the old one)."""
    import hashlib
    from pathlib import Path

    here = Path(__file__).resolve().parent
    digest = hashlib.sha256(b"".join((here / f"{name}.py").read_bytes() for name in MODULES)).hexdigest()
    try:
        folder = Path(run_block._cache._cache_path)
        stamp = folder / "kernel.sources.sha256"
        if stamp.is_file() and stamp.read_text() == digest:
            return
        for name in MODULES:
            for entry in folder.glob(f"{name}.*.nb[ci]"):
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


def load_in_background():
    """``compile_now`` started in a daemon thread, returned: loading numba's cache is ~0.4 s of
    Python that a sweep overlaps with its members' final values (numpy). Join it before the
    kernel's first call and call ``compile_now`` again: it returns at once when the thread has
    loaded the kernel, and raises there what the thread met (the thread itself says nothing)."""
    import threading

    def load():
        try:
            compile_now()
        except BaseException:  # noqa: BLE001  (the caller's own compile_now reports it)
            pass

    thread = threading.Thread(target=load, name="pitch_sim kernel load", daemon=True)
    thread.start()
    return thread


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
