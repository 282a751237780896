"""Study — noise: RMS θ error and RMS moment of the PD loop against Kp and Kd under sensor noise,
delays, a servo lag and turbulence (the numbers of config/pd_noisy.yaml).

Theory (``core.delayed_loop``): the stationary standard deviations from the discrete Lyapunov
equation of the augmented loop, over a Kp × Kd grid (n/a where the loop is unstable). The
trade-off a user tunes: Kd damps the gusts, and multiplies gyro noise into the servo.
Measurement: long simulations through the plant's own step at the study's gains, for the gyro
noise alone and for every noise of pd_noisy (quantization counted as white noise δ²/12, the gyro
bias and its walk left out), with the sampling error of each estimate from batch means.
"""

import numpy as np

from ..base.resources import config_path
from ..core.delayed_loop import FlightLoop
from ..core.scenario import Scenario, load_params
from ..sim.engine import simulate_scenario
from .common import StudyResult, Table, save_figure

NAME = "noise"
TITLE = "Noise: RMS error and moment against the gains"
KP = (1.0, 2.0, 4.0, 8.0, 16.0)
KD = (0.25, 0.5, 1.0, 2.0, 4.0)
#: Batches of the batch-means sampling error; the transient left out [s].
BATCHES = 50
SKIP = 20.0


def noisy_scenario(duration, only=None, **controller):
    """config/pd_noisy.yaml without the step, bias and bias walk, over ``duration`` s; ``only``:
    keep just these flight parameters (with the seed)."""
    plant, gains = load_params(config_path("pd_noisy"))
    plant = {**plant, "duration": duration, "input.type": "none", "sensor.q_bias": 0.0, "sensor.q_bias_walk": 0.0}
    if only is not None:
        plant = {k: v for k, v in plant.items()
                 if not k.startswith(("sensor.", "actuator.", "air.")) or k in only}
    return Scenario.from_params(plant, {**gains, **controller, "moment_limit": float("inf")})


def measured_std(values, batches=BATCHES):
    """(standard deviation, its standard error) of a stationary series from batch means of the
    squared deviation."""
    x = np.asarray(values, float)
    x = x[:x.size // batches * batches] - x.mean()
    v = (x ** 2).reshape(batches, -1).mean(axis=1)
    std = float(np.sqrt(v.mean()))
    return std, float(v.std(ddof=1) / np.sqrt(batches) / (2 * std))


def compare(scenario):
    """{output: (predicted std, measured std, its standard error)} for θ and the command (the
    moment asked of the servo)."""
    predicted = FlightLoop.of_scenario(scenario).stationary_covariance()
    traj = simulate_scenario(scenario)
    keep = traj.t >= SKIP
    out = {}
    for name, series in (("theta", traj.theta), ("command", traj.command)):
        std, err = measured_std(series[keep][:-1])
        out[name] = (float(np.sqrt(predicted[name])), std, err)
    return out


def run(out_dir, quick=False, progress=None):
    import matplotlib.pyplot as plt

    base = noisy_scenario(10.0)
    loop = FlightLoop.of_scenario(base)
    from dataclasses import replace
    theta_map = np.full((len(KD), len(KP)), np.nan)
    moment_map = np.full((len(KD), len(KP)), np.nan)
    for i, kd in enumerate(KD):
        for j, kp in enumerate(KP):
            gains = replace(loop, kp=kp, kd=kd)
            if gains.stable():
                var = gains.stationary_covariance()
                theta_map[i, j], moment_map[i, j] = np.sqrt(var["theta"]), np.sqrt(var["command"])
    duration = 100.0 if quick else 1000.0
    checks = {"gyro noise only": compare(noisy_scenario(duration, only=("seed", "sensor.q_noise"))),
              "every noise of pd_noisy": compare(noisy_scenario(duration))}
    if progress:
        progress(1, 1)
    rows, cases = [], {}
    for label, result in checks.items():
        for name, (pred, meas, err) in result.items():
            rows.append([label, {"theta": "θ [rad]", "command": "command [N·m]"}[name], pred, meas, err,
                         (meas - pred) / err])
            cases.setdefault(label, {})[name] = {"predicted_std": pred, "measured_std": meas,
                                                 "standard_error": err, "z": (meas - pred) / err}
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    for ax, data, title in ((axes[0], theta_map, "RMS θ [mrad]"), (axes[1], moment_map, "RMS command [N·m]")):
        shown = data * (1e3 if "θ" in title else 1.0)
        im = ax.imshow(shown, origin="lower", cmap="viridis")
        ax.set_xticks(range(len(KP)), [f"{k:g}" for k in KP])
        ax.set_yticks(range(len(KD)), [f"{k:g}" for k in KD])
        ax.set_xlabel("Kp [N·m/rad]")
        ax.set_ylabel("Kd [N·m·s/rad]")
        ax.set_title(title)
        for (i, j), v in np.ndenumerate(shown):
            ax.text(j, i, "n/a" if np.isnan(v) else f"{v:.3g}", ha="center", va="center", fontsize=7, color="w")
        fig.colorbar(im, ax=ax, shrink=0.8)
    fig.suptitle("Stationary RMS under the noises of pd_noisy (Lyapunov)")
    fig.tight_layout()
    figure = save_figure(fig, out_dir, "noise_map")
    grid = Table("Predicted RMS θ [rad] / RMS command [N·m] over the gains (discrete Lyapunov equation of the "
                 "augmented loop; n/a: unstable).",
                 [("Kd \\ Kp", "{:g}")] + [(f"{kp:g}", "{}") for kp in KP],
                 [[kd] + ["n/a" if np.isnan(theta_map[i, j]) else f"{theta_map[i, j]:.3g} / {moment_map[i, j]:.3g}"
                          for j in range(len(KP))] for i, kd in enumerate(KD)])
    table = Table(f"Lyapunov prediction against a {duration:g} s simulation (from t = {SKIP:g} s; standard error "
                  f"from {BATCHES} batch means; z = (measured − predicted) / standard error).",
                  [("noises", "{}"), ("output", "{}"), ("predicted std", "{:.5g}"), ("measured std", "{:.5g}"),
                   ("standard error", "{:.2g}"), ("z", "{:+.2f}")], rows)
    worst = max(abs(r[-1]) for r in rows)
    reading = [f"At the study's gains the predicted standard deviations agree with the simulations within "
               f"{worst:.1f} standard errors.",
               "Raising Kd damps the turbulence's θ error but feeds the gyro noise into the moment: along a row the "
               "RMS command grows with Kd; the loop becomes unstable at high gains with the delays and lag on."]
    return StudyResult(NAME, TITLE, reading, [figure], [grid, table],
                       {"checks": cases, "theta_rms": theta_map.tolist(), "command_rms": moment_map.tolist(),
                        "kp": list(KP), "kd": list(KD)},
                       {"scenario": "pd_noisy (no step, no bias)", "duration": duration, "skip": SKIP,
                        "batches": BATCHES})
