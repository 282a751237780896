"""Study — noise: RMS θ error and RMS moment of the PD loop against Kp and Kd under sensor noise,
delays, a servo lag and turbulence (the numbers of config/pd_noisy.yaml).

Theory (``core.delayed_loop``): the stationary standard deviations from the discrete Lyapunov
equation of the augmented loop, over a Kp × Kd grid (n/a where the loop is unstable). The
trade-off a user tunes: Kd multiplies the measured rate into the command — the gyro noise on it,
and the rate the gusts drive — and damps the loop, which shrinks the gust response most where Kp
leaves it lightly damped; which wins depends on the mix of noise and gusts. The report's reading
of the grid (``grid_reading``) is derived from the computed numbers: the trend of each column,
the share of the command's variance that the sensor's noise causes, the loop's own spectral
radius (without the gust filter, a disturbance whose pole e^(−VΔt/L_w) no gain moves).
Measurement: a Monte Carlo of independent simulations (seeds s … s + members − 1 of the
scenario's seed s) through the plant's own step at the study's gains, for the gyro noise alone
and for every noise of pd_noisy (quantization counted as white noise δ²/12, the gyro bias and its
walk left out): the pooled standard deviation and its sampling error from the spread of the
members' variances (independent members: no assumption on the series' correlation time).
"""

from dataclasses import replace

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
#: Batches of ``measured_std``'s sampling error; the transient each simulation leaves out [s].
BATCHES = 50
SKIP = 20.0
#: The Monte Carlo: (members, seconds each after the transient), full and quick.
MONTE_CARLO = {False: (20, 50.0), True: (5, 20.0)}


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


def compare(scenario, members):
    """{output: (predicted std, measured std, its standard error)} for θ and the command (the
    moment asked of the servo): the pooled variance of ``members`` independent runs of
    ``scenario`` (seeds s, s + 1, …; each after SKIP s), its error from their spread."""
    predicted = FlightLoop.of_scenario(scenario).stationary_covariance()
    seed = int(scenario.flight.get("seed", 0))
    variances = []
    for k in range(members):
        traj = simulate_scenario(replace(scenario, flight={**scenario.flight, "seed": seed + k}))
        keep = traj.t >= SKIP
        variances.append([float(np.var(series[keep][:-1])) for series in (traj.theta, traj.command)])
    v = np.array(variances)
    out = {}
    for i, name in enumerate(("theta", "command")):
        std = float(np.sqrt(v[:, i].mean()))
        out[name] = (float(np.sqrt(predicted[name])), std, float(v[:, i].std(ddof=1) / np.sqrt(members) / (2 * std)))
    return out


def _trend(values, kd, unit):
    """(kind, detail) of how one column (Kp fixed) of RMS values changes along Kd: kind 'grows
    with Kd', 'falls with Kd', 'falls, then grows' or 'changes both ways'."""
    v = np.asarray(values, float)
    low = int(np.argmin(v))
    steps = np.diff(v)
    if np.all(steps > 0):
        return "grows with Kd", f"{v[0]:.3g} → {v[-1]:.3g} {unit}"
    if np.all(steps < 0):
        return "falls with Kd", f"{v[0]:.3g} → {v[-1]:.3g} {unit}"
    kind = "falls, then grows" if np.all(steps[:low] < 0) and np.all(steps[low:] > 0) else "changes both ways"
    return kind, f"least {v[low]:.3g} {unit} at Kd = {kd[low]:g}"


def _falls(values, axis):
    """True when every column (axis 0: along Kd) or row (axis 1: along Kp) of ``values`` falls."""
    steps = np.diff(values, axis=axis)
    return bool(np.all(steps[np.isfinite(steps)] < 0))


def grid_reading(kp, kd, theta_map, q_map, moment_map, sensor_share, loop_rho):
    """The reading of the Kp × Kd grid, every statement derived from its numbers: maps [Kd, Kp] of
    the stationary RMS θ [rad], q [rad/s] and command [N·m], the share of the command's variance
    the sensor's noise causes (gyro and θ noise, quantization) and the loop's spectral radius
    without the gust filter; NaN where unstable. θ and q are uncorrelated in the stationary state,
    so the command's variance is about Kp²σ_θ² + Kd²σ_q² plus the noise's."""
    kp, kd = list(kp), list(kd)
    stable = np.isfinite(moment_map)
    parts = ["The RMS θ error falls as Kd grows in every column and as Kp grows in every row."
             if _falls(theta_map, 0) and _falls(theta_map, 1) else
             "The RMS θ error does not fall with both gains everywhere (table)."]
    groups = {}
    for j, gain in enumerate(kp):
        if np.all(stable[:, j]):
            kind, detail = _trend(moment_map[:, j], kd, "N·m")
            groups.setdefault(kind, []).append(f"Kp = {gain:g} ({detail})")
    if groups:
        parts.append("Along a column (Kp fixed) the RMS command " + "; ".join(
            f"{kind} at {' and '.join(items)}" for kind, items in groups.items()) + ".")
    j = len(kp) // 2
    if np.all(stable[:, j]):
        th, rate = kp[j] * theta_map[:, j], np.asarray(kd) * q_map[:, j]
        lowers = ("lowers both σ_θ and σ_q, so Kp·σ_θ falls with Kd" if _falls(theta_map, 0) and _falls(q_map, 0)
                  else "lowers σ_θ, so Kp·σ_θ falls with Kd" if _falls(theta_map, 0) else "changes σ_θ and σ_q")
        parts.append(
            f"Why: more Kd damps the loop and {lowers}, while Kd·σ_q, "
            f"the gain times the rate the gusts drive, {'grows' if rate[-1] > rate[0] else 'falls'} (at Kp = "
            f"{kp[j]:g}: Kp·σ_θ {th[0]:.3g} → {th[-1]:.3g} N·m, Kd·σ_q {rate[0]:.3g} → {rate[-1]:.3g} N·m); with θ "
            "and q uncorrelated the command's variance is about their sum, so the command falls with Kd where "
            "Kp·σ_θ dominates (a high Kp, lightly damped) and grows where Kd·σ_q does (a low Kp, a high Kd).")
    share = sensor_share[stable]
    if share.size:
        parts.append(
            f"Kd also multiplies the gyro noise into the command, but with pd_noisy's numbers the sensor's noise "
            f"causes only {100 * share.min():.2g}–{100 * share.max():.2g} % of the command's variance over the "
            "grid (the gusts the rest); a stronger gyro noise or calmer air adds Kd²·σ_noise² and tilts the grid "
            "towards growth with Kd.")
    if np.all(stable):
        worst = np.unravel_index(int(np.nanargmax(loop_rho)), loop_rho.shape)
        parts.append(
            f"Every cell of the grid is stable with the delays and lag on: the loop's spectral radius (without the "
            f"gust filter, whose pole e^(−VΔt/L_w) no gain moves) is at most {loop_rho[worst]:.5f}, at Kp = "
            f"{kp[worst[1]]:g}, Kd = {kd[worst[0]]:g}.")
    else:
        cells = ", ".join(f"(Kp = {kp[c]:g}, Kd = {kd[r]:g})" for r, c in zip(*np.nonzero(~stable)))
        parts.append(f"Unstable with the delays and lag on (n/a in the table): {cells}.")
    return " ".join(parts)


def run(out_dir, quick=False, progress=None):
    import matplotlib.pyplot as plt

    base = noisy_scenario(10.0)
    loop = FlightLoop.of_scenario(base)
    theta_map = np.full((len(KD), len(KP)), np.nan)
    moment_map = np.full((len(KD), len(KP)), np.nan)
    q_map = np.full((len(KD), len(KP)), np.nan)
    sensor_share = np.full((len(KD), len(KP)), np.nan)
    loop_rho = np.full((len(KD), len(KP)), np.nan)
    for i, kd in enumerate(KD):
        for j, kp in enumerate(KP):
            gains = replace(loop, kp=kp, kd=kd)
            loop_rho[i, j] = replace(gains, gust_intensity=0.0).spectral_radius()
            if gains.stable():
                var = gains.stationary_covariance()
                theta_map[i, j], moment_map[i, j] = np.sqrt(var["theta"]), np.sqrt(var["command"])
                q_map[i, j] = np.sqrt(var["q"])
                sensor = replace(gains, gust_intensity=0.0, moment_noise=0.0).stationary_covariance()
                sensor_share[i, j] = sensor["command"] / var["command"]
    members, seconds = MONTE_CARLO[quick]
    duration = SKIP + seconds
    checks = {"gyro noise only": compare(noisy_scenario(duration, only=("seed", "sensor.q_noise")), members),
              "every noise of pd_noisy": compare(noisy_scenario(duration), members)}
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
    table = Table(f"Lyapunov prediction against {members} independent simulations (seeds {base.flight['seed']} … "
                  f"{base.flight['seed'] + members - 1}) of {seconds:g} s each after a {SKIP:g} s transient (standard "
                  "error from the spread of their variances; z = (measured − predicted) / standard error).",
                  [("noises", "{}"), ("output", "{}"), ("predicted std", "{:.5g}"), ("measured std", "{:.5g}"),
                   ("standard error", "{:.2g}"), ("z", "{:+.2f}")], rows)
    worst = max(abs(r[-1]) for r in rows)
    reading = [f"At the study's gains the predicted standard deviations agree with the simulations within "
               f"{worst:.1f} standard errors.",
               grid_reading(KP, KD, theta_map, q_map, moment_map, sensor_share, loop_rho)]
    return StudyResult(NAME, TITLE, reading, [figure], [grid, table],
                       {"checks": cases, "theta_rms": theta_map.tolist(), "command_rms": moment_map.tolist(),
                        "q_rms": q_map.tolist(), "command_sensor_share": sensor_share.tolist(), "loop_spectral_radius": loop_rho.tolist(),
                        "kp": list(KP), "kd": list(KD)},
                       {"scenario": "pd_noisy (no step, no bias)", "members": members, "seconds each": seconds,
                        "skip": SKIP})
