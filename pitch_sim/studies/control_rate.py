"""Study 8 — control rate: the study's PD loop with its command updated every m plant steps.

The plant (I = 1 kg·m², c = 0.5 N·m·s/rad, k = 2 N·m/rad) is stepped by RK4 at Δt = 1 ms; the
PD law Kp = 4, Kd = 1 (config/pd.yaml) runs at the control instants t_k = k·T_c, T_c = m·Δt, and
its command is held in between — the plant node's ``control_period``. The sampled loop is the
exact linear map s_{k+1} = M s_k + N w (``closed_loop.loop_map``): stable iff ρ(M) < 1, and each
eigenvalue z of M is an equivalent continuous pole s = ln z / T_c with ζ_eq = −Re s / |s|
(ζ_eq = ζ_cl = 0.306 as T_c → 0). Measured beside it: the engine's run of the study's step
disturbance (U0 = 1 N·m at 2 s) at each m over a long window — overshoot and settling against
the loop's final value, and for the unstable periods the growth of |θ − θ_ss| per control period,
which must equal ρ(M).
"""

import math
from dataclasses import replace

import numpy as np

from ..base.resources import config_path
from ..core.closed_loop import loop_eigenvalues
from ..core.scenario import Scenario
from ..response.evaluation import evaluate
from ..response.final_value import model_final_value
from ..sim.engine import simulate_scenario
from .common import StudyResult, Table, save_figure, theoretical_overshoot

NAME = "control-rate"
TITLE = "Control rate: PD command held over m plant steps"
#: Control periods measured with the engine (m plant steps of 1 ms).
MEASURED = (1, 10, 50, 100, 200, 400, 600, 700, 850, 1000)
#: Stability curve: every m up to this.
CURVE_MAX = 1500
WINDOW = 40.0  # s after the step


def eigen_summary(scenario, m):
    """(ρ(M), dominant eigenvalue z, ζ_eq, σ_eq [1/s]) of the loop at control period m; the decay
    rate σ_eq = −Re(ln z)/T_c compares across periods, ρ itself is per period."""
    p, c = scenario.plant, scenario.controller
    z = loop_eigenvalues(p.inertia, p.damping, p.stiffness, scenario.dt, c.kp, c.kd, c.ki,
                         control_period=m, feedforward_stiffness=c.feedforward_stiffness)
    dominant = z[np.argmax(np.abs(z))]
    s = np.log(complex(dominant)) / (m * scenario.dt)
    return float(abs(dominant)), complex(dominant), float(-s.real / abs(s)), float(-s.real)


def growth_per_period(traj, theta_ss, m, t_step):
    """Measured factor by which |θ − θ_ss| grows per control period (fit of its local maxima)."""
    keep = traj.t >= t_step
    dev = np.abs(traj.theta[keep] - theta_ss)
    t = traj.t[keep]
    peaks = np.nonzero((dev[1:-1] >= dev[:-2]) & (dev[1:-1] > dev[2:]))[0] + 1
    if peaks.size < 3:
        return math.nan
    late = peaks[peaks.size // 2:]
    slope = np.polyfit(t[late], np.log(dev[late]), 1)[0]  # per second
    return float(math.exp(slope * m * (traj.t[1] - traj.t[0])))


def run(out_dir, quick=False, progress=None):
    import matplotlib.pyplot as plt

    base = Scenario.from_yaml(config_path("pd"))
    t_step = float(base.inputs.time)
    scenario = replace(base, duration=t_step + WINDOW)  # quick or not: the study takes ~2 s
    c = scenario.controller
    theta_ss = model_final_value(scenario)[0].value  # the loop's equilibrium (the same for every period)
    periods = np.arange(1, CURVE_MAX + 1)
    radius = np.array([eigen_summary(scenario, int(m))[0] for m in periods])
    unstable = periods[radius >= 1.0]
    limit = int(unstable[0]) if unstable.size else None

    rows, runs = [], {}
    measured = list(MEASURED)
    for i, m in enumerate(measured):
        sc = replace(scenario, control_period=m, name=f"pd_m{m}")
        traj = simulate_scenario(sc)
        runs[m] = traj
        rho, z, zeta, sigma = eigen_summary(scenario, m)
        stable = rho < 1.0
        if stable:
            metrics = evaluate(sc, traj).as_dict()
            overshoot, settling, growth = metrics["overshoot"], metrics["settling_time"], None
        else:
            overshoot = settling = None
            growth = growth_per_period(traj, theta_ss, m, t_step)
        rows.append([m, m * scenario.dt, rho, growth, sigma, zeta,
                     float(theoretical_overshoot(zeta)) if stable else None, overshoot, settling, stable])
        if progress:
            progress(i + 1, len(measured))

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8))
    ax = axes[0]
    ax.plot(periods * scenario.dt, radius, lw=1.5, label="ρ(M), exact sampled loop")
    ax.axhline(1.0, color="k", lw=0.8)
    if limit:
        ax.axvline(limit * scenario.dt, color="tab:red", ls="--", lw=1,
                   label=f"unstable from m = {limit} (T_c = {limit * scenario.dt:g} s)")
    for row in rows:
        if row[3] is not None:
            ax.plot(row[1], row[3], "o", color="tab:red", mfc="none", ms=8)
    ax.plot([], [], "o", color="tab:red", mfc="none", label="measured growth per period (engine)")
    ax.set_xlabel("control period T_c = m·Δt [s]")
    ax.set_ylabel("spectral radius ρ(M)")
    ax.set_title("Stability of the PD loop against the control period")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[1]
    for m in (1, 100, 400, 700, 850):
        if m in runs:
            traj = runs[m]
            keep = traj.t <= t_step + 15.0
            ax.plot(traj.t[keep], traj.theta[keep], lw=1.1, label=f"m = {m} (T_c = {m * scenario.dt:g} s)")
    ax.axhline(theta_ss, color="k", ls=":", lw=0.8, label="θ_ss = U0/(k + Kp)")
    ax.set_ylim(-0.3, 0.6)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("θ [rad]")
    ax.set_title("Step moment U0 = 1 N·m at 2 s, PD held over m steps of 1 ms")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    figure = save_figure(fig, out_dir, "control_rate")

    table = Table(
        f"PD Kp = {c.kp:g}, Kd = {c.kd:g} held over m steps of Δt = {scenario.dt:g} s: exact ρ(M) and "
        "equivalent damping of its dominant eigenvalue, the theoretical overshoot for that ζ_eq, and the "
        f"engine's measured overshoot, settling (2 %, {scenario.duration - t_step:g} s window) or growth per period",
        [("m", "{:d}"), ("T_c [s]", "{:g}"), ("ρ(M)", "{:.6f}"), ("measured growth/period", "{:.6f}"),
         ("σ_eq [1/s]", "{:.4f}"), ("ζ_eq", "{:.4f}"), ("OS theory [%]", "{:.2f}"), ("OS measured [%]", "{:.2f}"),
         ("t_settle [s]", "{:.3f}"), ("stable", "{}")], rows)
    by_m = {r[0]: r for r in rows}
    worst = rows[-1]
    reading = [
        f"The sampled PD loop is stable up to m = {limit - 1 if limit else periods[-1]} plant steps "
        f"(T_c = {(limit - 1) * scenario.dt if limit else periods[-1] * scenario.dt:g} s) and unstable from "
        f"m = {limit}, where ρ(M) crosses 1; the engine's runs grow by the predicted factor per period "
        f"(m = {worst[0]}: ρ = {worst[2]:.4f}, measured {worst[3]:.4f}).",
        f"The hold costs damping all the way: ζ_eq falls from {rows[0][5]:.3f} at 1 kHz to "
        f"{by_m[100][5]:.3f} at 10 Hz (m = 100) and the overshoot rises from {rows[0][7]:.2f} % to "
        f"{by_m[100][7]:.2f} %; at m = 10 (100 Hz) it is {by_m[10][7]:.2f} %, "
        f"{by_m[10][7] - rows[0][7]:.2f} % points above the 1 kHz loop.",
    ]
    metrics = {"stability_limit_m": limit, "stability_limit_period_s": limit * scenario.dt if limit else None,
               "theta_ss": theta_ss, "curve": {"m": periods, "spectral_radius": radius},
               "cases": [dict(zip(("m", "period", "spectral_radius", "growth_per_period", "decay_rate", "zeta_eq",
                                   "overshoot_theory", "overshoot", "settling_time", "stable"), r)) for r in rows]}
    return StudyResult(NAME, TITLE, reading, [figure], [table], metrics,
                       {"scenario": "pd", "dt": scenario.dt, "kp": c.kp, "kd": c.kd, "window": scenario.duration - t_step,
                        "measured_periods": measured},
                       printed=[f"PD loop unstable from control_period m = {limit} (T_c = "
                                f"{limit * scenario.dt if limit else float('nan'):g} s)"])
