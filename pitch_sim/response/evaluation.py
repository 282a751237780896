"""Step metrics of a run, judged against its final value (``final_value``: model → estimated → last sample).

Every command calls ``evaluate`` (a run under a scenario) or ``judge`` (any series):

* The step is the input profile's start time when there is an input, else t = 0 (a θ_ref
  step from the initial state). With a controller the target is θ_ref, so the steady-state
  error and the error integrals are against the reference; open loop against θ_final.
  Control effort is the moment the controller commanded (total moment minus the input
  profile); open loop it is the input profile itself.
* Overshoot, settling (band around θ_final, from the last exit to the end of the data and
  for at least settle_hold of the window) and steady-state error use θ_final from
  ``final_value.final_value``; the StepMetrics names it (y_final, final_value_source,
  final_value_uncertainty, final_value_note).
* No step: when θ_final equals θ(t_step) — |Δ| ≤ ZERO_STEP_RTOL·max(1, max|θ|), or within
  twice the uncertainty of an estimate (pulse, doublet, regulation at the initial value) —
  overshoot, undershoot and rise time are n/a (None) and ``step`` is False; peak and
  peak_time are the largest deviation from θ_final, the settling band is ±settling_band
  of that deviation, the error integrals and effort are as for a step.
* A recorded run (``recorded=True``) is first checked against its scenario: the scenario's
  plant must reproduce the recorded states — one RK4 step of (I, c, k, Δt) from each recorded
  state with the recorded moment gives the next recorded state, to PLANT_RTOL of the states'
  scale (``plant_deviation``; a log flown with k = 2 analysed under a file that says k = 5
  fails by far); when θ, q are the measured state (``measured``: a log without pitch/truth whose
  scenario has the sensor model on) the plant predicts the measurement to within what the
  sensor's noise, rounding and bias explain (``measured_plant_deviation``); a plant changed live
  (``Scenario.plant_retunes``) is checked piecewise with the parameters in effect at each step, θ_final
  from the last — and under a PD scenario the applied commands (moment − input) must follow
  pd_controller's law on the recorded states at all but LAW_TOLERANCE of the steps — with the
  gains in effect at each step when the controller was retuned live (``Scenario.retunes``; θ_final
  then follows the last gains) — (else an
  external controller, changed gains or many command timeouts closed the loop); under an
  open-loop scenario the applied moments must be its input profile at all but LAW_TOLERANCE of
  the steps (``input_deviation``; a PD log analysed under step_c0.5 or validation fails). When
  any fails the model does not describe the run: θ_final is estimated and the note says why.
* A run whose data end before the step, hold fewer than 3 samples at or after it, or begin
  after it has no post-step window:
  the StepMetrics holds θ_final and the steady-state error where the model gives them, the
  rest is None, and ``not_applicable`` says which metrics do not apply and why.
"""

import copy
from dataclasses import replace

import numpy as np

from ..base.validation import ParameterError, finite
from ..core.inputs import Zero, step_time
from ..core.integrator import Stepper
from .final_value import final_value
from .metrics import WINDOW_EPS, StepMetrics, check_signals, step_metrics, step_window, zero_step

#: Fraction of steps whose command may differ from the law (command timeouts, a live reference change).
LAW_TOLERANCE = 0.01
#: |command − law| ≤ LAW_RTOL·(1 + |law|) counts as the law's command [N·m].
LAW_RTOL = 1e-9
#: A scenario's plant reproduces a recorded run when its one-step prediction errors are at most
#: this fraction of the states' scale (recorded float64 states of the same plant: ~1e-16).
PLANT_RTOL = 1e-6
#: Probability that ``measured_plant_deviation`` finds the right plant's prediction outside its
#: tolerance somewhere in a run (a union bound over every sample, horizon and component).
MEASURED_FALSE_ALARM = 1e-9
#: Metrics that need a post-step window.
WINDOW_METRICS = ("overshoot", "undershoot", "peak", "peak_time", "rise_time", "settling_time", "iae", "ise",
                  "itae", "effort_abs", "effort_sq", "effort_max")


def scenario_step(scenario):
    """(t_step [s], reference [rad] or None) for a scenario."""
    t_step = 0.0 if isinstance(scenario.inputs, Zero) else step_time(scenario.inputs)
    reference = scenario.controller.theta_ref if scenario.controller is not None else None
    return t_step, reference


def no_window(t, theta, t_step, final, reference=None):
    """The StepMetrics of data without a post-step window (module doc), or None when there is one."""
    t = np.asarray(t, float)
    finite("t_step", t_step)
    after = int(np.count_nonzero(t >= t_step - WINDOW_EPS))  # (step_window's post-step samples)
    if t.size and t[0] <= t_step and after >= 3:
        return None
    if not t.size:
        where = "there are no data"
    elif t[0] > t_step:
        where = f"the data begin at t = {t[0]:g} s, after the step at {t_step:g} s"
    elif not after:
        where = f"the data end at t = {t[-1]:g} s, before the step at {t_step:g} s"
    else:
        span = f"{t[-after]:g} … {t[-1]:g}" if after > 1 else f"{t[-1]:g}"
        where = (f"only {after} sample{'s lie' if after > 1 else ' lies'} at or after the step at {t_step:g} s "
                 f"(t = {span} s; the metrics after the step need at least 3)")
    why = (f"{where}: overshoot, undershoot, peak, rise, settling, the error integrals and the effort after "
           "the step do not apply")
    y0 = float(np.interp(t_step, t, theta)) if t.size else float("nan")
    return StepMetrics(y_initial=y0, y_final=final.value, step_size=final.value - y0,
                       steady_state_error=None if reference is None else reference - final.value,
                       overshoot=None, undershoot=None, peak=None, peak_time=None, rise_time=None,
                       settling_time=None, settled=False, iae=None, ise=None, itae=None, effort_abs=None,
                       effort_sq=None, effort_max=None, step=False, final_value_source=final.source,
                       final_value_uncertainty=final.uncertainty, final_value_note=final.note,
                       not_applicable=why)


def diverged(t, theta):
    """ParameterError when the response θ(t) is not finite somewhere: a run that overflowed (an
    unstable loop, e.g. simulate pd --ki 1e9) has no step metrics; the line says when it left
    the numbers, instead of naming an internal array."""
    theta = np.asarray(theta, float)
    bad = ~np.isfinite(theta)
    if theta.ndim == 1 and bad.any():
        k = int(np.argmax(bad))
        when = f" at t = {float(np.asarray(t, float)[k]):g} s" if np.size(t) == theta.size else ""
        raise ParameterError("θ", f"{theta[k]:g}{when} (sample {k})",
                             "must stay finite: the response diverged (an unstable loop or plant), so it has no "
                             "step metrics; shorten the run or change the gains")


def judge(t, theta, t_step, final, *, u=None, reference=None, **options):
    """StepMetrics of θ(t) stepped at t_step [s] against ``final`` (a FinalValue); module doc."""
    diverged(t, theta)
    empty = no_window(t, theta, t_step, final, reference)
    if empty is not None:
        return empty
    t, theta, _, t_step = check_signals(t, theta, u, t_step)
    record = dict(final_value_source=final.source, final_value_uncertainty=final.uncertainty,
                  final_value_note=final.note)
    first, j, w = step_window(t, t_step)  # (the window and y(t_step) of step_metrics)
    y0 = float((1.0 - w) * theta[j] + w * theta[j + 1])
    delta = final.value - y0
    zero = bool(zero_step(delta, theta)) or (final.uncertainty is not None and abs(delta) <= 2.0 * final.uncertainty)
    if not zero:
        m = step_metrics(t, theta, t_step, u=u, final_value=final.value, reference=reference, **options)
        return replace(m, **record)
    deviation = theta[first:] - final.value
    k = int(np.argmax(np.abs(deviation)))
    sign = 1.0 if deviation[k] >= 0 else -1.0
    scale = max(abs(float(deviation[k])), 1e-9 * max(1.0, float(np.max(np.abs(theta)))))
    m = step_metrics(t, theta, t_step, u=u, y_initial=final.value - sign * scale, final_value=final.value,
                     reference=reference, **options)
    return replace(m, y_initial=y0, step_size=delta, overshoot=None, undershoot=None, rise_time=None,
                   step=False, **record)


def law_deviation(scenario, trajectory, theta_ref=None, measured=False):
    """None if the run's applied commands follow the scenario's PD law, else a one-line note.

    ``theta_ref``: the reference per sample (a recorded pitch/reference series) or None for
    the scenario's θ_ref. The law is replayed on the recorded states of the control instants
    (n % control_period == 0, integral included) and held in between, as the plant applies it.
    With the flight-like models on it is replayed on the measured states against the commands as
    sent (not checked when the log lacks them); ``measured``: θ, q are the measured states."""
    c = scenario.controller
    t = np.asarray(trajectory.t, float)[:-1]
    theta, q = np.asarray(trajectory.theta, float)[:-1], np.asarray(trajectory.q, float)[:-1]
    command = np.asarray(trajectory.moment, float)[:-1] - np.asarray(scenario.inputs(t), float)
    if scenario.flight:  # the law acts on the measured state, the actuator and the air stand after it
        if getattr(trajectory, "command", None) is None or (trajectory.theta_measured is None and not measured):
            return None  # (not checkable without the measured state and the commands as sent)
        if not measured:
            theta, q = (np.asarray(trajectory.theta_measured, float)[:-1],
                        np.asarray(trajectory.q_measured, float)[:-1])
        command = np.asarray(trajectory.command, float)[:-1]
    instants = np.arange(0, t.size, scenario.control_period)
    laws, now, alt = _schedule(scenario.controller, scenario.retunes, t[instants], scenario.dt)
    law, other = _replay_laws(laws, now, alt, theta_ref, t, theta, q, instants)
    law = np.repeat(law, scenario.control_period)[:t.size]
    other = np.repeat(other, scenario.control_period)[:t.size]
    off = ((np.abs(command - law) > LAW_RTOL * (1.0 + np.abs(law)))
           & (np.abs(command - other) > LAW_RTOL * (1.0 + np.abs(other))))
    share = float(np.mean(off)) if off.size else 0.0
    if share <= LAW_TOLERANCE:
        return None
    retuned = f" and its {len(scenario.retunes)} retune(s) during the run" if scenario.retunes else ""
    return (f"the recorded commands differ from the scenario's PD law (Kp={c.kp:g}, Kd={c.kd:g}, Ki={c.ki:g}"
            f"{retuned}) at {share:.1%} of {off.size} steps (largest |Δu| = "
            f"{np.max(np.abs(command - law)):.3g} N·m): another controller closed the loop")


def _schedule(first, retunes, t, dt):
    """([first, then each retune's], index per sample of the one in effect, index of the one that
    may also have produced it) for the samples at times ``t`` [s], Δt = ``dt`` (``Scenario.retunes``
    of the controller, ``Scenario.plant_retunes`` of the plant: a live change applies from t_from;
    from t_either on either may)."""
    entries = [first] + [entry for _, _, entry in retunes]
    now, alt = np.zeros(t.size, np.int64), np.zeros(t.size, np.int64)
    half = 0.5 * dt
    for k, (t_from, t_either, _) in enumerate(retunes, start=1):
        now[t >= t_from - half] = k
        alt[t >= t_either - half] = k
    return entries, now, alt


def _replay_laws(laws, now, alt, theta_ref, t, theta, q, instants):
    """The law's command at each control instant with the controller in effect (``now``) and
    with the other one that may have answered it (``alt``); the integral runs on through a
    retune, as pd_controller keeps it."""
    ref_of = (lambda n, k: laws[k].theta_ref) if theta_ref is None else (lambda n, k: float(theta_ref[n]))
    if all(c.ki == 0.0 for c in laws):
        out = []
        for which in (now, alt):
            law = np.empty(instants.size)
            for k in np.unique(which):
                c, j = laws[k], np.flatnonzero(which == k)
                n = instants[j]
                r = c.theta_ref if theta_ref is None else np.asarray(theta_ref, float)[n]
                u = c.kp * (r - theta[n]) - c.kd * q[n] + c.feedforward_stiffness * r
                law[j] = np.clip(u, -c.moment_limit, c.moment_limit)
            out.append(law)
        return out[0], out[1]
    replay = copy.deepcopy(laws[0])
    replay.reset()
    law, other = np.empty(instants.size), np.empty(instants.size)
    for j, n in enumerate(instants):
        dt = t[n] - t[instants[j - 1]] if j else 0.0
        if alt[j] != now[j]:
            maybe = copy.deepcopy(replay)
            _retune(maybe, laws[alt[j]], ref_of(n, alt[j]))
            other[j] = maybe.moment(theta[n], q[n], dt)
        _retune(replay, laws[now[j]], ref_of(n, now[j]))
        law[j] = replay.moment(theta[n], q[n], dt)
        if alt[j] == now[j]:
            other[j] = law[j]
    return law, other


def _retune(replay, law, theta_ref):
    """``replay`` (a PDController) with ``law``'s gains and limits and ``theta_ref``, its integral kept."""
    for name in ("kp", "kd", "moment_limit", "feedforward_stiffness", "ki", "integral_limit"):
        setattr(replay, name, getattr(law, name))
    replay.theta_ref = theta_ref


def actuator_deviation(scenario, trajectory):
    """None unless the scenario puts an actuator delay or lag or a gust moment between the commands
    and the applied moment (u_n = actuator(c_n) + input + air_n, ``core.flight``) while the log's
    applied moments are its commands as sent, to rounding, at all but 1 % of the steps: then the
    log was flown without them (a noise-free pd log analysed as pd_noisy), one line saying so."""
    flight = scenario.flight or {}
    between = {k: v for k, v in sorted(flight.items())
               if k in ("actuator.delay_steps", "actuator.time_constant", "air.gust_moment") and v}
    command = getattr(trajectory, "command", None)
    if not between or command is None:
        return None
    t = np.asarray(trajectory.t, float)[:-1]
    applied = np.asarray(trajectory.moment, float)[:-1] - np.asarray(scenario.inputs(t), float)
    command = np.asarray(command, float)[:-1]
    finite = command[np.isfinite(command)]
    if finite.size == 0 or not np.ptp(finite) > 0:
        return None
    same = float(np.mean(np.abs(applied - command) <= 1e-12 * (1.0 + np.abs(command))))
    if same < 1.0 - LAW_TOLERANCE:
        return None
    return (f"the applied moments are the commands as sent at {same:.1%} of {command.size} steps, though the "
            f"scenario's {', '.join(f'{k}={v:g}' for k, v in between.items())} stand between them: the run was "
            "not flown with this actuator and air")


def input_deviation(scenario, trajectory):
    """None if an open-loop run's applied moments are the scenario's input profile, else a
    one-line note: with no controller the plant applies the input alone, so a moment that
    differs from it at more than LAW_TOLERANCE of the steps (to LAW_RTOL) means a controller or
    another input drove the run (a PD log analysed under an open-loop scenario). Not checked
    with the flight-like models on (the actuator and the air stand between)."""
    t = np.asarray(trajectory.t, float)[:-1]
    if scenario.flight or not t.size:
        return None
    applied = np.asarray(trajectory.moment, float)[:-1]
    profile = np.broadcast_to(np.asarray(scenario.inputs(t), float), t.shape)
    gap = np.abs(applied - profile)
    off = ~(gap <= LAW_RTOL * (1.0 + np.abs(profile)))  # (a NaN moment is off too)
    share = float(np.mean(off))
    if share <= LAW_TOLERANCE:
        return None
    from ..core.inputs import describe_input

    spec = describe_input(scenario.inputs)
    shown = spec.pop("type") + "".join(f", {k}={v:g}" for k, v in spec.items())
    largest = float(np.max(gap[np.isfinite(gap)])) if np.isfinite(gap).any() else float("nan")
    return (f"the recorded moments are not the open-loop scenario's input ({shown}) at {share:.1%} of {off.size} "
            f"steps (largest |Δu| = {largest:.3g} N·m): a controller or another input drove this run")


def plant_deviation(scenario, trajectory, measured=False):
    """None if the scenario's plant reproduces the run's states, else a one-line note (module doc):
    x̂_{n+1} = Φ x_n + Γ u_n with the scenario's RK4 map, u_n the recorded moment applied over
    [t_n, t_{n+1}); steps across a gap in the states (Δt ≠ the scenario's) are left out. A plant
    changed live (``Scenario.plant_retunes``) is checked piecewise: each step with the parameters in
    effect when the state it produced came, either for the states that came in the grace before a
    change (as the controller's ``retunes``). ``measured``: θ, q are the sensor's output
    (``measured_plant_deviation``)."""
    t = np.asarray(trajectory.t, float)
    theta, q, u = (np.asarray(v, float) for v in (trajectory.theta, trajectory.q, trajectory.moment))
    if t.size < 3:
        return None
    if measured:
        return measured_plant_deviation(scenario, t, theta, q, u)
    # the step into state n + 1 is the plant's in effect when that state came (Scenario.plant_retunes)
    plants, now, alt = _schedule(scenario, scenario.plant_retunes, t[1:], scenario.dt)
    error, on_grid = np.full(t.size - 1, np.inf), np.zeros(t.size - 1, bool)
    for which in np.unique(np.concatenate([now, alt])):
        s = plants[which]
        j = np.flatnonzero((now == which) | (alt == which))
        th_next, q_next = Stepper(s.plant, s.dt).step(theta[j], q[j], u[j])
        fits = np.abs(t[j + 1] - t[j] - s.dt) <= 1e-6 * s.dt
        miss = np.maximum(np.abs(th_next - theta[j + 1]), np.abs(q_next - q[j + 1]) * s.dt)
        error[j] = np.where(fits, np.minimum(error[j], miss), error[j])
        on_grid[j] |= fits
    if not on_grid.any():
        return (f"the recorded states are not on the scenario's Δt = {scenario.dt:g} s grid: its plant cannot "
                "be checked against them")
    scale = max(float(np.max(np.abs(theta))), float(np.max(np.abs(q))) * scenario.dt, 1e-12)
    error = error[on_grid]
    worst = float(np.max(error))
    if worst <= PLANT_RTOL * scale:
        return None
    k = int(np.flatnonzero(on_grid)[np.argmax(error)])
    s = plants[now[k]]
    p = s.plant
    return (f"the scenario's plant (I={p.inertia:g}, c={p.damping:g}, k={p.stiffness:g}, Δt={s.dt:g} s"
            f"{_plant_retuned(scenario, now[k])}) does not reproduce the recorded states: one RK4 step from the "
            f"state at t = {t[k]:g} s misses the next by {worst / scale:.2g} of their scale (tolerance "
            f"{PLANT_RTOL:g}); another plant flew this run")


def _plant_retuned(scenario, which):
    """'' without live plant changes, else '; in effect then, of the start's and N live change(s)'."""
    if not scenario.plant_retunes:
        return ""
    when = "at the start" if which == 0 else f"from t = {scenario.plant_retunes[which - 1][0]:g} s"
    return f"; in effect {when}, of the start's and {len(scenario.plant_retunes)} live change(s) during the run"


def measured_plant_deviation(scenario, t, theta, q, u):
    """``plant_deviation`` of measured states (θ̃, q̃ the sensor's output, ``core.sensor``, with the
    scenario's sensor parameters; u the applied moment): None if the scenario's plant predicts them
    to within what the sensor explains, else a one-line note.

    x̃_n is the measurement of x_{n−d} (d = sensor.delay_steps; n ≥ d), so from each x̃_n the plant
    predicts K steps ahead with the moments u_{n−d} … u_{n−d+K−1}, the known initial bias b_0 taken
    off q̃: x̂ = Φ^K x̃_n + Σ_j Φ^(K−1−j) Γ u_{n−d+j}. For the right plant it misses x̃_{n+K} by
    r = Φ^K e_n − e_{n+K}, e the measurement error: per component i a Gaussian of standard deviation
    s_i = √((Φ^K_i0 σ_θ)² + (Φ^K_i1 σ_q)² + σ_i²) (independent samples), plus at most
    (|Φ^K_i0| + |Φ^K_i1| + 1)·δ/2 of rounding and (|Φ^K_i1| + [i = q])·W of the bias walk
    (|b_n − b_0| ≤ W = z σ_b √t_N). The tolerance is z·s_i + those bounds + PLANT_RTOL of the
    states' scale, z such that the right plant fails with probability ≤ MEASURED_FALSE_ALARM over
    all the predictions (two-sided Gaussian tail, union bound). Horizons K = 1, 10, 100, … up to H,
    one natural period 2π/ω of the plant (ω² = |k|/I + (c/2I)²) and at most half the data: one step
    cannot tell plants apart under gyro noise (pd_noisy: a 10 % error in k moves q by ~1e-4 rad/s
    a step against σ_q = 0.0107), a second of prediction can. Windows across a gap are left out; a
    plant or sensor changed live (``Scenario.plant_retunes``) splits the run into pieces, each checked
    with its own plant and noise, windows across a change (and its grace) left out."""
    from statistics import NormalDist

    from scipy.signal import fftconvolve

    from ..core.flight import defaults
    from ..core.integrator import rk4_coefficients

    f = {**defaults(), **scenario.flight}
    dt = scenario.dt
    d = int(f["sensor.delay_steps"])
    q = q - float(f["sensor.q_bias"])
    # the pieces of the run under one plant and sensor (Scenario.plant_retunes): a prediction stays in one,
    # the states that may have come under either left out; without live changes one piece, the whole run
    pieces, now, alt = _schedule(scenario, scenario.plant_retunes, t, dt)
    steps = np.array([s.dt for s in pieces])[now[1:]]
    on_grid = np.abs(np.diff(t) - steps) <= 1e-6 * steps
    if not on_grid.any():
        return (f"the recorded states are not on the scenario's Δt = {dt:g} s grid: its plant cannot "
                "be checked against them")
    gaps = np.concatenate([[0], np.cumsum(~on_grid)])
    checks = []
    for which in np.unique(now):
        inside = np.flatnonzero((now == which) & (alt == which))
        if not inside.size:
            continue
        a, b = int(inside[0]), int(inside[-1])
        s = pieces[which]
        fs, h, p = {**defaults(), **s.flight}, s.dt, s.plant
        sensor = ((float(fs["sensor.theta_noise"]), float(fs["sensor.q_noise"])),
                  0.5 * float(fs["sensor.quantization"]))
        omega = np.sqrt(abs(p.stiffness) / p.inertia + (p.damping / (2.0 * p.inertia)) ** 2)
        longest = max(1, (b + 1 - a - 1 - d) // 2)
        period = round(2.0 * np.pi / omega / h) if omega > 0 else longest
        top = int(min(longest, max(1, period), 1 << 16))
        horizons = sorted({10 ** j for j in range(7) if 10 ** j < top} | {top})
        p00, p01, p10, p11, g0, g1 = (float(v) for v in rk4_coefficients(p.inertia, p.damping, p.stiffness, h))
        phi = np.array([[p00, p01], [p10, p11]])
        pulses = np.empty((top, 2))  # Φ^i Γ
        pulse = np.array([g0, g1])
        for i in range(top):
            pulses[i] = pulse
            pulse = phi @ pulse
        for k in horizons:
            power = np.linalg.matrix_power(phi, k)
            if not np.max(np.abs(power)) <= 1e8:  # (an unstable plant over a long horizon: rounding, not physics)
                break
            n = np.arange(a + d, b + 1 - k)
            n = n[gaps[n + k] == gaps[n - d]]
            if n.size:
                checks.append((k, power, n, a, b, pulses, sensor, s))
    if not checks:
        return None
    tests = 2 * sum(c[2].size for c in checks)
    z = -NormalDist().inv_cdf(MEASURED_FALSE_ALARM / (2.0 * tests))
    walk = z * float(f["sensor.q_bias_walk"]) * np.sqrt(max(float(t[-1]), 0.0))
    scale = max(float(np.max(np.abs(theta))), float(np.max(np.abs(q))) * dt, 1e-12)
    worst = None
    for k, power, n, a, b, pulses, (sig, half), s in checks:
        seen, h = (theta, q), s.dt
        for i, (name, unit) in enumerate((("θ", "rad"), ("q", "rad/s"))):
            pushed = fftconvolve(u[a:b + 1], pulses[:k, i])[n - d + k - 1 - a]
            with np.errstate(over="ignore", invalid="ignore"):
                miss = np.abs(power[i, 0] * theta[n] + power[i, 1] * q[n] + pushed - seen[i][n + k])
            miss = np.where(np.isnan(miss), np.inf, miss)
            spread = np.hypot(np.hypot(power[i, 0] * sig[0], power[i, 1] * sig[1]), sig[i])
            rounding = (abs(power[i, 0]) + abs(power[i, 1]) + 1.0) * half + (abs(power[i, 1]) + i) * walk
            floor = PLANT_RTOL * scale * (1.0 + abs(power[i, 0]) + abs(power[i, 1]) / h if i == 0 else
                                          (1.0 + abs(power[i, 0]) * h + abs(power[i, 1])) / h)
            tolerance = z * spread + rounding + floor
            j = int(np.argmax(miss))
            ratio = float(miss[j]) / tolerance
            if worst is None or ratio > worst[0]:
                worst = (ratio, k, name, unit, float(miss[j]), tolerance, float(t[n[j]]), s, int(now[n[j]]))
    ratio, k, name, unit, miss, tolerance, when, s, which = worst
    if ratio <= 1.0:
        return None
    p = s.plant
    return (f"the scenario's plant (I={p.inertia:g}, c={p.damping:g}, k={p.stiffness:g}, Δt={s.dt:g} s"
            f"{_plant_retuned(scenario, which)}) does not "
            f"reproduce the measured states: predicted {k} step{'s' if k > 1 else ''} ahead from the measurement at "
            f"t = {when:g} s, {name} misses the measurement by {miss:.3g} {unit}, {ratio:.3g} times the most the "
            f"scenario's sensor noise, rounding and bias explain ({tolerance:.3g} {unit}, false-alarm probability "
            f"{MEASURED_FALSE_ALARM:g}); another plant flew this run")


def evaluate(scenario, trajectory, *, t_step=None, theta_ref=None, recorded=False, measured=False, **options):
    """StepMetrics of θ(t) for ``trajectory`` run under ``scenario`` (module doc).

    t_step [s] defaults to the scenario's step; ``recorded`` checks a recorded run against the
    scenario's plant and PD law (``theta_ref`` per sample, if recorded) before using the model;
    ``measured``: θ, q are the sensor's output (a log without pitch/truth, ``Run.measured_sensor``)."""
    default_step, reference = scenario_step(scenario)
    t_step = default_step if t_step is None else t_step
    # θ_final under the controller in effect at the end (a retune during a recorded run: the last)
    settled = replace(scenario, controller=scenario.retunes[-1][2]) if scenario.retunes else scenario
    if scenario.plant_retunes:  # (and the plant's: its last parameters)
        last = scenario.plant_retunes[-1][2]
        settled = replace(settled, plant=last.plant, dt=last.dt, flight=last.flight)
    reference = scenario_step(settled)[1]
    closed = scenario.controller is not None or scenario.external_controller
    effort = trajectory.moment - scenario.inputs(trajectory.t) if closed else trajectory.moment
    why = ""
    if recorded:
        why = plant_deviation(scenario, trajectory, measured) or ""
    if recorded and not why and scenario.controller is not None:
        why = law_deviation(scenario, trajectory, theta_ref, measured) or ""
    if recorded and not why and closed:
        why = actuator_deviation(scenario, trajectory) or ""
    if recorded and not why and not closed:
        why = input_deviation(scenario, trajectory) or ""
    final = final_value(settled, trajectory.t, trajectory.theta, trajectory.q, t_step, model=not why, why=why)
    return judge(trajectory.t, trajectory.theta, t_step, final, u=effort, reference=reference, **options)
