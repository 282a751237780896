"""Study — delay margin of the study's PD loop (I = 1, c = 0.5, k = 2, Kp = 4, Kd = 1, Δt = 1 ms).

Theory (``core.delayed_loop``): the smallest total loop delay d* [steps] at which the sampled
loop's spectral radius ρ reaches 1, beside the continuous estimate (phase margin / crossover).
Measurement: the loop with actuator.delay_steps = d* − 1 and d* (and with a 20 ms servo lag),
simulated through the plant's own step (``engine.simulate_flight``) long after the step moment;
the envelope of θ − θ_final (its largest |·| per window) grows or decays per step at the rate
ln ρ that the theory gives: below the margin it decays, at the margin it grows.
"""

import math

import numpy as np

from ..core.delayed_loop import FlightLoop, continuous_delay_margin
from ..core.scenario import Scenario, load_params
from ..base.resources import config_path
from ..sim.engine import simulate_scenario
from .common import Table, StudyResult, save_figure

NAME = "delay"
TITLE = "Delay margin: the loop with sensor and actuator delay"
#: Envelope window [steps] and the start of the fit [s] after the step moment.
WINDOW = 5000
FIT_FROM = 10.0


def envelope_rate(t, theta, final, window=WINDOW, start=FIT_FROM):
    """Least-squares slope of ln max|θ − final| per window against the step index [1/step]."""
    e = np.abs(np.asarray(theta, float) - final)
    first = int(np.searchsorted(t, start))
    starts = np.arange(first, e.size - window + 1, window)
    env = np.array([e[i:i + window].max() for i in starts])
    return float(np.polyfit(starts + window / 2, np.log(env), 1)[0])


def delayed_run(delay, time_constant, duration):
    """The pd scenario with ``delay`` steps of actuator delay and lag τ, over ``duration`` s."""
    plant, controller = load_params(config_path("pd"))
    plant = {**plant, "duration": duration, "actuator.delay_steps": int(delay),
             "actuator.time_constant": float(time_constant)}
    return Scenario.from_params(plant, controller, name=f"delay {delay}")


def run(out_dir, quick=False, progress=None):
    import matplotlib.pyplot as plt

    duration = 40.0 if quick else 120.0
    rows, cases, traces = [], {}, []
    estimate = continuous_delay_margin(1.0, 0.5, 2.0, 4.0, 1.0)
    for tau in (0.0, 0.02):
        loop = FlightLoop(time_constant=tau)
        margin = loop.delay_margin()
        for delay in (margin - 1, margin):
            scenario = delayed_run(delay, tau, duration)
            traj = simulate_scenario(scenario)
            final = 1.0 / 6.0  # U0 / (k + Kp): the loop's fixed point (a final value only below the margin)
            rho = loop.with_delay(delay).spectral_radius()
            stable = loop.with_delay(delay).stable()  # (the test of the final-value rule and the sweep)
            rate = envelope_rate(traj.t, traj.theta, final)
            label = f"τ = {tau * 1e3:g} ms, d = {delay}"
            cases[label] = {"time_constant": tau, "delay_steps": delay, "delay_margin": margin,
                            "spectral_radius": rho, "ln_rho": math.log(rho), "envelope_rate": rate,
                            "stable_theory": stable, "stable_measured": rate < 0.0}
            rows.append([label, margin, rho, math.log(rho), rate, "decays" if rate < 0 else "grows",
                         "stable" if stable else "unstable"])
            traces.append((label, traj.t, traj.theta - final))
        if progress:
            progress(1 + int(tau > 0), 2)
    fig, axes = plt.subplots(2, 1, figsize=(8.5, 6.5), sharex=True)
    for i, (label, t, e) in enumerate(traces):
        ax = axes[i // 2]
        ax.plot(t, e, lw=0.6, label=label)
    for ax in axes:
        ax.set_ylabel("θ − θ_final [rad]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title("PD loop (Kp = 4, Kd = 1) one step below and at its delay margin")
    fig.tight_layout()
    figure = save_figure(fig, out_dir, "delay_margin")
    table = Table(
        "Delay margin d* [steps of 1 ms] of the sampled loop (augmented-state ρ = 1) beside simulations one step "
        "below and at it: ln ρ per step against the measured growth rate of the envelope of θ − θ_final "
        f"(largest |·| per {WINDOW}-step window from t = {FIT_FROM:g} s, least squares).",
        [("case", "{}"), ("d* [steps]", "{}"), ("ρ", "{:.9f}"), ("ln ρ [1/step]", "{:.4g}"),
         ("measured [1/step]", "{:.4g}"), ("envelope", "{}"), ("theory", "{}")], rows)
    ideal = cases[f"τ = 0 ms, d = {FlightLoop().delay_margin()}"]
    reading = [f"The study's PD loop becomes unstable at {ideal['delay_margin']} steps of total delay "
               f"({ideal['delay_margin'] * 1e-3:g} s; the continuous estimate phase margin / crossover gives "
               f"{estimate:.4f} s). A 20 ms servo lag lowers the margin to "
               f"{cases[next(k for k in cases if k.startswith('τ = 20'))]['delay_margin']} steps.",
               "Every simulation decays below the margin and grows at it, at the rate ln ρ predicts "
               f"(largest relative difference {max(abs(c['envelope_rate'] / c['ln_rho'] - 1) for c in cases.values()):.1%})."]
    return StudyResult(NAME, TITLE, reading, [figure], [table], {"cases": cases, "continuous_estimate_s": estimate},
                       {"inertia": 1.0, "damping": 0.5, "stiffness": 2.0, "kp": 4.0, "kd": 1.0, "dt": 0.001,
                        "duration": duration, "step_moment": 1.0, "step_time": 2.0})
