"""The final value θ_final [rad] a response is judged against, by one rule: model → estimated → last sample.

* ``model``: the scenario's loop is linear and known — open loop, or pd_controller's
  PD/PI/PID law — and its input profile ends at a constant moment d (``final_moment``).
  θ_final is the loop's equilibrium g_ref·θ_ref + g_d·d from ``closed_loop.dc_gain`` (also
  the exact fixed point of the sampled loop), provided the sampled loop is stable
  (``closed_loop.is_stable``; unstable or marginal loops have no final value). Saturation:
  the equilibrium's command is u_eq = k·θ_final − d (q = 0). If the integral needs
  |Ki·∫e| > integral_limit it stays clamped at ±integral_limit and the loop is a PD with
  that extra moment. If |u_eq| > moment_limit and the plant alone is stable, the
  equilibrium is the saturated one, θ = (±moment_limit + d)/k, when the law still asks for
  at least the limit there (PD only; with integral action it is not known). Uncertainty 0.
* ``estimated``: the loop is not known (an external controller, a log without a scenario, a
  recorded run whose commands do not follow the scenario's law) or the model has no value:
  the fixed point of a linear model fitted to the decaying tail (``tail_fit.estimate``),
  used only when its trust test passes.
* ``last_sample``: nothing above is trustworthy; the note says why. Never silent.
"""

import math
from dataclasses import asdict, dataclass

import numpy as np

from . import closed_loop, tail_fit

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


def model_final_value(scenario):
    """(FinalValue from the model, "") or (None, why the model gives none) for a Scenario."""
    if scenario.external_controller:
        return None, "the loop is closed by an external controller (command_publishers ≥ 1, no pd_controller section)"
    d = scenario.inputs.final_moment()
    if d is None:
        return None, f"the input ({type(scenario.inputs).__name__.lower()}) never ends constant: no final value"
    p, c = scenario.plant, scenario.controller
    period = scenario.control_period
    gains = dict(kp=c.kp, kd=c.kd, ki=c.ki, feedforward_stiffness=c.feedforward_stiffness) if c else {}
    ref = c.theta_ref if c else 0.0
    rho = float(closed_loop.spectral_radius(p.inertia, p.damping, p.stiffness, scenario.dt,
                                            control_period=period, **gains))
    if not rho <= 1.0 - closed_loop.STABILITY_MARGIN:
        return None, f"the sampled loop is not asymptotically stable (spectral radius {rho:.6g})"
    g_ref, g_d = (float(g) for g in closed_loop.dc_gain(p.inertia, p.damping, p.stiffness, **gains))
    if math.isnan(g_d):
        return None, "the loop has no unique equilibrium (k + Kp = 0 without integral action)"
    value = g_ref * ref + g_d * d
    shown = [f"{g:.6g}" if abs(g) > 1e-12 else "0" for g in (g_ref, g_d)]  # rounding noise of the solve
    if c is None:
        return FinalValue(value, "model", 0.0, f"open-loop equilibrium {shown[1]}·d (DC gain 1/k), d = {d:g} N·m; "
                                                f"sampled plant ρ = {rho:.6f}"), ""
    note = (f"{'PD' if c.ki == 0 else 'PID'} loop equilibrium (DC gain) {shown[0]}·θ_ref + {shown[1]}·d, "
            f"θ_ref = {ref:g} rad, d = {d:g} N·m; sampled loop ρ = {rho:.6f}")
    u_eq = p.stiffness * value - d
    if c.ki != 0.0 and abs(u_eq - c.feedforward_stiffness * ref) > c.integral_limit:
        s = math.copysign(1.0, u_eq - c.feedforward_stiffness * ref)
        pd = dict(gains, ki=0.0)
        if not closed_loop.is_stable(p.inertia, p.damping, p.stiffness, scenario.dt, control_period=period, **pd):
            return None, "the integral saturates at integral_limit and the remaining PD loop is not stable"
        g_ref, g_d = (float(g) for g in closed_loop.dc_gain(p.inertia, p.damping, p.stiffness, **pd))
        value = g_ref * ref + g_d * (d + s * c.integral_limit)
        if s * (ref - value) <= 0.0:
            return None, "the integral would saturate at integral_limit but the error changes sign there"
        u_eq = p.stiffness * value - d
        note = f"PD equilibrium with the integral clamped at {s * c.integral_limit:g} N·m (integral_limit)"
    if abs(u_eq) <= c.moment_limit:
        return FinalValue(value, "model", 0.0, note), ""
    if c.ki != 0.0:
        return None, (f"the equilibrium needs |u| = {abs(u_eq):.6g} > moment_limit = {c.moment_limit:g} N·m and "
                      "with integral action the saturated state depends on the anti-windup history")
    if p.stiffness <= 0.0 or not closed_loop.is_stable(p.inertia, p.damping, p.stiffness, scenario.dt,
                                                        control_period=period):
        return None, (f"the equilibrium needs |u| = {abs(u_eq):.6g} > moment_limit = {c.moment_limit:g} N·m "
                      "and the plant alone is not stable")
    s = math.copysign(1.0, u_eq)
    value = (s * c.moment_limit + d) / p.stiffness
    if s * (c.kp * (ref - value) + c.feedforward_stiffness * ref) < c.moment_limit:
        return None, "the saturated equilibrium is not self-consistent (the law would leave saturation there)"
    return FinalValue(value, "model", 0.0,
                      f"saturated equilibrium: u = {s * c.moment_limit:g} N·m (moment_limit), "
                      f"θ = (u + d)/k, d = {d:g} N·m"), ""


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
