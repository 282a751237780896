"""The final value θ_final [rad] a response is judged against, by one rule: model → estimated → last sample.

* ``model``: the scenario's loop is linear and known — open loop, or pd_controller's
  PD/PI/PID law — and its input profile ends at a constant moment d (``final_moment``).
  θ_final is the loop's equilibrium g_ref·θ_ref + g_d·(d + b_u) from ``closed_loop.dc_gain`` (also
  the exact fixed point of the sampled loop), provided the sampled loop is stable — the loop with
  the sensor's and the actuator's delays and the actuator's lag (``delayed_loop.is_stable``, which
  is ``closed_loop.is_stable`` without them; unstable or marginal loops have no final value). The
  gyro bias b reads as q + b, so the law holds an extra moment b_u = −Kd·b *inside* its
  saturation; the actuator has DC gain 1 (delays and lag) and its rate limit does not act at
  rest, so neither moves the equilibrium; like the saturation, the rate limit is left out of the
  (linear) stability test. Saturation: the equilibrium's command is u_eq = k·θ_final − d (q = 0).
  If the integral needs |Ki·∫e| > integral_limit it stays clamped at ±integral_limit and the loop
  is a PD with that extra moment. If |u_eq| > moment_limit and the plant alone is stable, the
  equilibrium is the saturated one — the fixed point of k·θ = sat(Kp(θ_ref − θ) + k_ff·θ_ref + b_u)
  + d on the limit: θ = (±moment_limit + d)/k — when the law still asks for at least the limit
  there (PD only; with integral action it is not known). Uncertainty 0.
* ``estimated``: the loop is not known (an external controller, a log without a scenario, a
  recorded run whose commands do not follow the scenario's law) or the model has no value:
  the fixed point of a linear model fitted to the decaying tail (``tail_fit.estimate``),
  used only when its trust test passes.
* ``last_sample``: nothing above is trustworthy; the note says why. Never silent.
"""

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..core import closed_loop, delayed_loop
from . import tail_fit

SOURCES = ("model", "estimated", "last_sample")


@dataclass(frozen=True)
class FinalValue:
    """θ_final [rad], its ``source`` (one of SOURCES), uncertainty [rad] (None: not known), a note."""

    value: float
    source: str
    uncertainty: float | None
    note: str

    def as_dict(self):
        return asdict(self)


#: Outcomes of the model rule (``model_equilibrium``'s case index): the first three have a value.
MODEL_CASES = ("linear", "integral_clamped", "saturated", "unstable", "no_equilibrium", "pd_unstable",
               "integral_sign", "saturated_with_integral", "plant_unstable", "saturation_inconsistent",
               "delay_not_computed")
(LINEAR, INTEGRAL_CLAMPED, SATURATED, UNSTABLE, NO_EQUILIBRIUM, PD_UNSTABLE, INTEGRAL_SIGN,
 SATURATED_WITH_INTEGRAL, PLANT_UNSTABLE, SATURATION_INCONSISTENT, DELAY_NOT_COMPUTED) = range(len(MODEL_CASES))


def model_equilibrium(inertia, damping, stiffness, dt, kp=0.0, kd=0.0, ki=0.0, theta_ref=0.0,
                      feedforward_stiffness=0.0, moment_limit=math.inf, integral_limit=math.inf,
                      final_moment=0.0, control_period=1, q_bias=0.0, sensor_delay=0, actuator_delay=0,
                      time_constant=0.0):
    """The model rule of the module doc over broadcast parameter arrays (one loop per element):
    ``final_moment`` d [N·m] of the input, the gyro bias ``q_bias`` b [rad/s] (read by the law), the
    sensor's and actuator's delays [steps] and the lag τ [s] (stability only).

    Returns a dict of arrays: ``value`` θ_final [rad] (NaN where the model has none),
    ``case`` (index into MODEL_CASES), ``rho`` (spectral radius of the sampled loop, NaN where not
    computed), ``g_ref``, ``g_d`` (DC gains), ``u_eq`` [N·m] (command at the equilibrium used),
    ``law_bias`` [N·m] (b_u = −Kd·b) and ``sign`` (direction of the clamped integral or of the
    saturated command).
    """
    i, c, k, h, kp, kd, ki, ref, kff, lim, ilim, d, b, ds, da, tau = np.broadcast_arrays(*(
        np.asarray(v, float) for v in (inertia, damping, stiffness, dt, kp, kd, ki, theta_ref,
                                       feedforward_stiffness, moment_limit, integral_limit, final_moment,
                                       q_bias, sensor_delay, actuator_delay, time_constant)))
    gains = dict(kp=kp, kd=kd, ki=ki, feedforward_stiffness=kff)
    loop = dict(control_period=control_period, sensor_delay=ds, actuator_delay=da, time_constant=tau)
    rho = delayed_loop.spectral_radius(i, c, k, h, **loop, **gains)
    g_ref, g_d = closed_loop.dc_gain(i, c, k, **gains)
    stable = rho <= 1.0 - closed_loop.STABILITY_MARGIN
    case = np.where(np.isnan(rho), DELAY_NOT_COMPUTED,
                    np.where(~stable, UNSTABLE, np.where(np.isnan(g_d), NO_EQUILIBRIUM, LINEAR)))
    with np.errstate(invalid="ignore", divide="ignore"):
        bias = -kd * b  # b_u: inside the law (and its saturation), not a plant moment
        value = g_ref * ref + g_d * (d + bias)
        u_eq = k * value - d
        sign = np.zeros_like(value)
        wound = (case == LINEAR) & (ki != 0.0) & (np.abs(u_eq - kff * ref - bias) > ilim)
        if wound.any():
            s = np.copysign(1.0, u_eq - kff * ref - bias)
            pd = dict(gains, ki=np.zeros_like(ki))
            pd_stable = delayed_loop.is_stable(i, c, k, h, **loop, **pd)
            pd_ref, pd_d = closed_loop.dc_gain(i, c, k, **pd)
            clamped = pd_ref * ref + pd_d * (d + bias + s * ilim)
            held = wound & pd_stable
            case = np.where(wound & ~pd_stable, PD_UNSTABLE, case)
            case = np.where(held & (s * (ref - clamped) <= 0.0), INTEGRAL_SIGN, np.where(held, INTEGRAL_CLAMPED, case))
            value = np.where(held, clamped, value)
            u_eq = np.where(held, k * clamped - d, u_eq)
            sign = np.where(held, s, sign)
        over = ((case == LINEAR) | (case == INTEGRAL_CLAMPED)) & (np.abs(u_eq) > lim)
        case = np.where(over & (ki != 0.0), SATURATED_WITH_INTEGRAL, case)
        limited = over & (ki == 0.0)
        if limited.any():
            # the saturated law's fixed point: k·θ = s·lim + d, where the unsaturated law
            # Kp(θ_ref − θ) + k_ff·θ_ref + b_u (q = 0) still asks for at least the limit
            plant_ok = (k > 0.0) & closed_loop.is_stable(i, c, k, h, control_period=control_period)
            s = np.copysign(1.0, u_eq)
            rest = (s * lim + d) / k
            consistent = s * (kp * (ref - rest) + kff * ref + bias) >= lim
            case = np.where(limited & ~plant_ok, PLANT_UNSTABLE, case)
            case = np.where(limited & plant_ok, np.where(consistent, SATURATED, SATURATION_INCONSISTENT), case)
            value = np.where(limited & plant_ok, rest, value)
            sign = np.where(limited & plant_ok, s, sign)
        value = np.where(case <= SATURATED, value, np.nan)
    return {"value": value, "case": case, "rho": rho, "g_ref": g_ref, "g_d": g_d, "u_eq": u_eq, "law_bias": bias,
            "sign": sign}


def flight_arguments(flight):
    """``model_equilibrium``'s flight-like arguments (q_bias, the delays, the lag) from plant parameters
    ``flight`` ({name: value or array}; missing names: off)."""
    return {"q_bias": flight.get("sensor.q_bias", 0.0), "sensor_delay": flight.get("sensor.delay_steps", 0),
            "actuator_delay": flight.get("actuator.delay_steps", 0),
            "time_constant": flight.get("actuator.time_constant", 0.0)}


def model_final_value(scenario):
    """(FinalValue from the model, "") or (None, why the model gives none) for a Scenario."""
    if scenario.external_controller:
        return None, "the loop is closed by an external controller (command_publishers ≥ 1, no pd_controller section)"
    d = scenario.inputs.final_moment()
    if d is None:
        return None, f"the input ({type(scenario.inputs).__name__.lower()}) never ends constant: no final value"
    p, c = scenario.plant, scenario.controller
    law = dict(kp=c.kp, kd=c.kd, ki=c.ki, theta_ref=c.theta_ref, feedforward_stiffness=c.feedforward_stiffness,
               moment_limit=c.moment_limit, integral_limit=c.integral_limit) if c else {}
    flight = flight_arguments(scenario.flight) if c else {}  # (open loop: nothing reads the sensor)
    m = {key: v.item() for key, v in model_equilibrium(p.inertia, p.damping, p.stiffness, scenario.dt, **law,
                                                       final_moment=d, control_period=scenario.control_period,
                                                       **flight).items()}
    case, rho, value = m["case"], m["rho"], m["value"]
    shown = [f"{g:.6g}" if abs(g) > 1e-12 else "0" for g in (m["g_ref"], m["g_d"])]  # rounding noise of the solve
    delays = _delays(flight)
    if case == DELAY_NOT_COMPUTED:
        return None, (f"the stability of the sampled loop{delays} is not computed: its augmented state would "
                      f"exceed {delayed_loop.MAX_ORDER} states")
    if case == UNSTABLE:
        shown_rho = f"{rho:.6g}" if not delays or f"{rho:.6g}" != "1" else f"1 + {rho - 1:.3g}"
        return None, f"the sampled loop{delays} is not asymptotically stable (spectral radius {shown_rho})"
    if case == NO_EQUILIBRIUM:
        return None, "the loop has no unique equilibrium (k + Kp = 0 without integral action)"
    if c is None:
        return FinalValue(value, "model", 0.0, f"open-loop equilibrium {shown[1]}·d (DC gain 1/k), d = {d:g} N·m; "
                                                f"sampled plant ρ = {rho:.6f}"), ""
    gaps = {
        PD_UNSTABLE: "the integral saturates at integral_limit and the remaining PD loop is not stable",
        INTEGRAL_SIGN: "the integral would saturate at integral_limit but the error changes sign there",
        SATURATED_WITH_INTEGRAL: (f"the equilibrium needs |u| = {abs(m['u_eq']):.6g} > moment_limit = {c.moment_limit:g} "
                                  "N·m and with integral action the saturated state depends on the anti-windup history"),
        PLANT_UNSTABLE: (f"the equilibrium needs |u| = {abs(m['u_eq']):.6g} > moment_limit = {c.moment_limit:g} N·m "
                         "and the plant alone is not stable"),
        SATURATION_INCONSISTENT: "the saturated equilibrium is not self-consistent (the law would leave saturation there)",
    }
    if case in gaps:
        return None, gaps[case]
    bias = m["law_bias"]
    biased = f", b_u = −Kd·b = {bias:g} N·m (gyro bias, inside the law)" if bias != 0.0 else ""
    if case == SATURATED:
        return FinalValue(value, "model", 0.0,
                          f"saturated equilibrium: u = {m['sign'] * c.moment_limit:g} N·m (moment_limit), "
                          f"θ = (u + d)/k, d = {d:g} N·m{biased}"), ""
    if case == INTEGRAL_CLAMPED:
        return FinalValue(value, "model", 0.0, f"PD equilibrium with the integral clamped at "
                                               f"{m['sign'] * c.integral_limit:g} N·m (integral_limit){biased}"), ""
    moment = "(d + b_u)" if bias != 0.0 else "d"
    return FinalValue(value, "model", 0.0,
                      f"{'PD' if c.ki == 0 else 'PID'} loop equilibrium (DC gain) {shown[0]}·θ_ref + "
                      f"{shown[1]}·{moment}, "
                      f"θ_ref = {c.theta_ref:g} rad, d = {d:g} N·m{biased}; sampled loop{delays} ρ = {rho:.6f}"), ""


def _delays(flight):
    """" (with …)": the delays and the lag of the loop, for the notes ("" without them)."""
    parts = [f"{int(flight[key])} steps of {what} delay" for key, what in (("sensor_delay", "sensor"),
                                                                         ("actuator_delay", "actuator"))
             if flight.get(key, 0)]
    if flight.get("time_constant", 0.0):
        parts.append(f"the actuator lag τ = {float(flight['time_constant']):g} s")
    return f" (with {', '.join(parts)})" if parts else ""


def final_value(scenario, t, theta, q, t_step, *, model=True, why=""):
    """The rule (module doc): θ_final of the series (t [s], θ [rad], q [rad/s]) stepped at t_step [s].

    ``scenario`` may be None (no model, input unknown); ``model=False`` skips the model (e.g.
    the recorded commands do not follow its law) and ``why`` says why, as the note's start.
    """
    theta = np.asarray(theta, float)
    reasons = [why] if why else []
    if scenario is None:
        reasons.append("no scenario: the loop is not known")
        start = t_step
    else:
        start = scenario.inputs.constant_from()
        if start is None:
            return FinalValue(float(theta[-1]), "last_sample", None, "; ".join(reasons + [
                f"the input ({type(scenario.inputs).__name__.lower()}) never ends constant, so the response "
                "has no final value", "θ_final = last sample"]))
        start = max(start, t_step)
        if model:
            found, reason = model_final_value(scenario)
            if found is not None:
                return found
            reasons.append(reason)
    fit = tail_fit.estimate(t, theta, q, start)
    if fit.trusted:
        return FinalValue(fit.value, "estimated", fit.uncertainty, "; ".join(reasons + [fit.note]))
    return FinalValue(float(theta[-1]), "last_sample", None,
                      "; ".join(reasons + [f"no trustworthy estimate ({fit.note})", "θ_final = last sample"]))
