"""The final value of each sweep member: the model's equilibrium, with saturation.

One function, ``final_value``, used for every member of a sweep (until the core's
scenario-level final value lands, this is the sweep's single definition). Rule:

* the loop must be stable: the spectral radius of the sampled loop map
  (``closed_loop.is_stable``, RK4 plant, PD(+I) law every control_period steps) below 1; otherwise no final value
  (NaN, source ``unstable``);
* linear equilibrium θ_lin = g_ref·θ_ref + g_d·d from ``closed_loop.dc_gain`` (PI/PID
  included), d the constant input moment at the end of the run; its command
  u_eq = k·θ − d (the plant's balance k θ = u + d);
* with an integral, if the integral moment needed, u_eq − Kp (θ_ref − θ) − k_ff θ_ref,
  exceeds integral_limit, the integral rests at ±integral_limit and θ is the PD loop's
  equilibrium with that extra moment;
* if |u_eq| > moment_limit and the plant is stable (c > 0, k > 0) the actuator rests at
  ±moment_limit and θ = (±moment_limit + d)/k (source ``model_saturated``); otherwise
  source ``model``.

Units: θ in rad, moments in N·m.
"""

import numpy as np

from ..closed_loop import dc_gain, is_stable

SOURCES = ("model", "model_saturated", "unstable")


def final_value(inertia, damping, stiffness, dt, kp=0.0, kd=0.0, ki=0.0, theta_ref=0.0,
                feedforward_stiffness=0.0, moment_limit=np.inf, integral_limit=np.inf, input_final=0.0,
                control_period=1):
    """(θ_final [rad], source index into SOURCES, stable) per member (broadcast arrays)."""
    i, c, k, h, kp, kd, ki, ref, kff, lim, ilim, d = np.broadcast_arrays(*(np.asarray(v, float) for v in (
        inertia, damping, stiffness, dt, kp, kd, ki, theta_ref, feedforward_stiffness, moment_limit,
        integral_limit, input_final)))
    stable = is_stable(i, c, k, h, kp, kd, ki, control_period, kff)
    g_ref, g_d = dc_gain(i, c, k, kp, kd, ki, kff)
    with np.errstate(invalid="ignore", divide="ignore"):
        theta = g_ref * ref + g_d * d
        u_int = k * theta - d - (kp * (ref - theta) + kff * ref)
        wound = (ki != 0.0) & (np.abs(u_int) > ilim)
        theta = np.where(wound, ((kp + kff) * ref + np.sign(u_int) * ilim + d) / (k + kp), theta)
        u_eq = k * theta - d
        saturated = (np.abs(u_eq) > lim) & (c > 0.0) & (k > 0.0)
        theta = np.where(saturated, (np.sign(u_eq) * lim + d) / k, theta)
    source = np.where(saturated, 1, 0)
    theta = np.where(stable, theta, np.nan)
    source = np.where(stable, source, 2)
    return theta, source, stable
