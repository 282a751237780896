"""Offline engine: single runs through ``Stepper.step`` and batch sweeps through ``BatchStepper``.

Sampling convention (shared with the plant node): t_n = n·Δt; the moment u_n applied over
[t_n, t_{n+1}) is command_n + input(t_n), command_n = controller.moment(θ_n, q_n, Δt_n) with
Δt_0 = 0 and Δt_n = Δt after (the time since the previous state). ``moment[N]`` of a
trajectory is the moment that would be applied at the final state.
"""

import math

import numpy as np

from ..base.validation import ParameterError, positive
from ..core import flight, parameters
from ..core.closed_loop import control_period_steps
from ..core.inputs import Zero
from ..core.integrator import BatchStepper, Stepper
from ..response.metrics import step_metrics_batch
from .trajectory import Trajectory


def _count_steps(dt, duration):
    if not (duration > 0 and math.isfinite(duration)):
        raise ParameterError("duration", duration, "must be > 0 and finite for an offline run")
    n = duration / dt
    if abs(n - round(n)) > 1e-9 * max(1.0, n):
        raise ParameterError("duration", duration, f"must be a whole number of steps of dt={dt}")
    return int(round(n))


def simulate(plant, inputs=None, controller=None, theta0=0.0, q0=0.0, dt=0.001, duration=6.0,
             control_period=1):
    """Run one trajectory; ``controller`` (a PDController) is reset first, None = open loop.

    The controller is evaluated at the control instants n % control_period == 0 with the
    time since its previous evaluation (0 the first time) and its command is held between
    them (zero-order hold), as in the plant node.
    """
    dt = positive("dt", dt)
    n_steps = _count_steps(dt, duration)
    period = control_period_steps(control_period)
    inputs = inputs or Zero()
    step = Stepper(plant, dt).step
    t = np.arange(n_steps + 1) * dt
    u_in = [float(v) for v in np.asarray(inputs(t), dtype=float)]
    theta_out = [0.0] * (n_steps + 1)
    q_out = [0.0] * (n_steps + 1)
    moment_out = [0.0] * (n_steps + 1)
    th, q = float(theta0), float(q0)
    if controller is not None:
        controller.reset()
        law = controller.moment
        gap = 0.0
        command = 0.0
        for n in range(n_steps + 1):
            if n % period == 0:
                command = law(th, q, gap)
                gap = period * dt
            u = command + u_in[n]
            theta_out[n] = th
            q_out[n] = q
            moment_out[n] = u
            th, q = step(th, q, u)
    else:
        for n in range(n_steps + 1):
            u = u_in[n]
            theta_out[n] = th
            q_out[n] = q
            moment_out[n] = u
            th, q = step(th, q, u)
    return Trajectory(t, np.array(theta_out), np.array(q_out), np.array(moment_out))


def simulate_flight(scenario):
    """A scenario with flight-like models on (``core.flight``), through the plant node's own
    ``PlantSimulation.step``: the controller sees the measured state, its command goes through
    the actuator, the air adds its moment. θ, q, moment are the true state and the applied
    moment (``moment[N]``: the one the next step would apply); the measured state and the
    command are in their own columns."""
    from .plant import PlantSimulation

    n_steps = scenario.steps
    period = scenario.control_period
    sim = PlantSimulation({**parameters.defaults(parameters.PLANT), **scenario.plant_params()})
    theta_out, q_out, tm_out, qm_out, command_out, moment_out = ([0.0] * (n_steps + 1) for _ in range(6))
    controller = scenario.controller
    law = controller.moment if controller is not None else None
    if controller is not None:
        controller.reset()
    gap, command = 0.0, 0.0
    for n in range(n_steps + 1):
        theta_m, q_m = sim.measured
        if law is not None and n % period == 0:
            command = law(theta_m, q_m, gap)
            gap = period * scenario.dt
        theta_out[n], q_out[n], tm_out[n], qm_out[n], command_out[n] = sim.theta, sim.q, theta_m, q_m, command
        sim.step(command)
        moment_out[n] = sim.last_moment
    t = np.arange(n_steps + 1) * scenario.dt
    return Trajectory(t, np.array(theta_out), np.array(q_out), np.array(moment_out),
                      np.array(tm_out), np.array(qm_out), np.array(command_out))


def simulate_scenario(scenario):
    """``simulate`` with a Scenario's plant, input, controller, initial state, Δt, duration
    (``simulate_flight`` when its flight-like models are on)."""
    if flight.FlightModels.from_params(scenario.flight, scenario.dt, probe=True) is not None:
        return simulate_flight(scenario)
    return simulate(scenario.plant, scenario.inputs, scenario.controller,
                    scenario.theta0, scenario.q0, scenario.dt, scenario.duration, scenario.control_period)


def sweep(inertia=1.0, damping=0.5, stiffness=2.0, kp=0.0, kd=0.0, theta_ref=0.0,
          feedforward_stiffness=0.0, inputs=None, theta0=0.0, q0=0.0, dt=0.001, duration=6.0,
          *, metrics=True, t_step=None, final_value=None, reference=None,
          memory=256e6, progress=None, **metric_options):
    """Simulate every broadcast combination of plant parameters and PD gains (linear loop).

    u_n = Kp (θ_ref − θ_n) − Kd q_n + k_ff θ_ref + input(t_n). With ``metrics=True`` returns
    ``step_metrics_batch`` arrays of the broadcast shape, computed block by block so that at
    most ``memory`` bytes of trajectories are held; otherwise {"t", "theta", "q", "moment"}
    with trajectories on the last axis. ``final_value``/``reference`` may be arrays or
    "theory" (θ_final of ``final_value.model_equilibrium``: the sampled loop's equilibrium,
    NaN where it is unstable). ``progress(done, total)`` is called per block.
    """
    dt = positive("dt", dt)
    n_steps = _count_steps(dt, duration)
    inputs = inputs or Zero()
    arrays = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (
        inertia, damping, stiffness, kp, kd, theta_ref, feedforward_stiffness, theta0, q0)))
    shape = arrays[0].shape
    flat = [a.ravel() for a in arrays]
    total = flat[0].size
    t = np.arange(n_steps + 1) * dt
    u_in = np.asarray(inputs(t), dtype=float)
    if t_step is None:
        t_step = float(getattr(inputs, "time", 0.0))
    bias = flat[6] * flat[5] + flat[3] * flat[5]
    if isinstance(final_value, str) or isinstance(reference, str):
        from ..response.final_value import model_equilibrium  # the one rule (NaN where the loop has no final value)
        theory = model_equilibrium(flat[0], flat[1], flat[2], dt, kp=flat[3], kd=flat[4], theta_ref=flat[5],
                                   feedforward_stiffness=flat[6], final_moment=float(u_in[-1]))["value"]
    else:
        theory = None

    def per_member(value):
        if isinstance(value, str):
            if value != "theory":
                raise ParameterError("final_value", value, "must be a number, an array or 'theory'")
            return theory
        return None if value is None else np.broadcast_to(np.asarray(value, float), shape).ravel()

    final_flat, ref_flat = per_member(final_value), per_member(reference)
    block = max(1, int(memory // ((n_steps + 1) * 8 * (2 if metrics else 3))))
    results = []
    for start in range(0, total, block):
        sl = slice(start, min(total, start + block))
        stepper = BatchStepper(flat[0][sl], flat[1][sl], flat[2][sl], dt)
        kp_b, kd_b, bias_b = flat[3][sl], flat[4][sl], bias[sl]
        th = flat[7][sl].copy()
        q = flat[8][sl].copy()
        m = th.size
        th_hist = np.empty((n_steps + 1, m))
        u_hist = np.empty((n_steps + 1, m))
        q_hist = None if metrics else np.empty((n_steps + 1, m))
        u = np.empty(m)
        tmp = np.empty(m)
        for n in range(n_steps + 1):
            np.multiply(kp_b, th, out=u)
            np.multiply(kd_b, q, out=tmp)
            np.subtract(bias_b, u, out=u)
            u -= tmp
            u += u_in[n]
            th_hist[n] = th
            u_hist[n] = u
            if q_hist is not None:
                q_hist[n] = q
            stepper.step(th, q, u)
        if metrics:
            results.append(step_metrics_batch(
                t, th_hist.T, t_step, u=u_hist.T,
                final_value=None if final_flat is None else final_flat[sl],
                reference=None if ref_flat is None else ref_flat[sl], **metric_options))
        else:
            results.append({"theta": th_hist.T, "q": q_hist.T, "moment": u_hist.T})
        if progress is not None:
            progress(sl.stop, total)
    if metrics:
        return {k: np.concatenate([r[k] for r in results]).reshape(shape) for k in results[0]}
    out = {k: np.concatenate([r[k] for r in results]).reshape(shape + (n_steps + 1,)) for k in results[0]}
    out["t"] = t
    return out
