"""Study 3 — damping (study §4.3, figure 4): open-loop step U0 = 1 N·m at t = 2 s vs c.

I = 1 kg·m², k = 2 N·m/rad, c in the study's set plus c_crit = 2√(I k) = 2√2. Theory beside
each measurement, step from rest, ζ = c / (2√(I k)):

* overshoot OS = 100·exp(−ζπ/√(1−ζ²)) % for ζ < 1, 0 for ζ ≥ 1 (against θ_ss = U0/k, the
  model's final value from ``final_value.model_final_value`` that the measurements use);
* peak time t_p = π/ω_d, ω_d = ω_n √(1−ζ²);
* settling time (2 % band) of the exact solution.

Runs go through ``engine.sweep`` (all c at once) in the study's 6 s window and in a long
window (60 s after the step) in which every case settles.
"""

import numpy as np

from ..core.inputs import Step
from ..core.scenario import Scenario
from ..response.final_value import model_final_value
from ..response.metrics import step_metrics_batch
from ..sim.engine import sweep
from .common import (
    INERTIA,
    STEP_MOMENT,
    STEP_TIME,
    STIFFNESS,
    STUDY_DT,
    STUDY_DURATION,
    Discrepancy,
    StudyResult,
    Table,
    damping_set,
    exact_step_metrics,
    none_if_nan,
    save_figure,
    settling_cell,
    study_plant,
    theoretical_overshoot,
    theoretical_peak_time,
)

NAME = "damping"
TITLE = "Damping: open-loop step response"
LONG_DURATION = STEP_TIME + 60.0


def step_runs(dampings, duration, dt=STUDY_DT, progress=None):
    """Trajectories {t, theta, q, moment} (rows = dampings) of the study step, via sweep."""
    return sweep(inertia=INERTIA, damping=np.asarray(dampings, float), stiffness=STIFFNESS,
                 inputs=Step(STEP_TIME, STEP_MOMENT), dt=dt, duration=duration, metrics=False,
                 progress=progress)


def final_values(dampings, dt=STUDY_DT):
    """[FinalValue] of each case's step from the model (the plants are stable: all known)."""
    return [model_final_value(Scenario(plant=study_plant(c), inputs=Step(STEP_TIME, STEP_MOMENT), dt=dt))[0]
            for c in dampings]


def run(out_dir, quick=False, progress=None):
    import matplotlib.pyplot as plt

    cases = damping_set()
    labels = [label for label, _ in cases]
    cs = np.array([c for _, c in cases])
    finals = final_values(cs)
    theta_final = np.array([f.value for f in finals])
    theta_ss = float(theta_final[0])  # U0/k: the same for every c
    short = step_runs(cs, STUDY_DURATION, progress=progress)
    m6 = step_metrics_batch(short["t"], short["theta"], STEP_TIME, u=short["moment"],
                            final_value=theta_final)
    dt_long = 0.002 if quick else STUDY_DT
    long = step_runs(cs, LONG_DURATION, dt=dt_long, progress=progress)
    m_long = step_metrics_batch(long["t"], long["theta"], STEP_TIME, u=long["moment"],
                                final_value=[f.value for f in final_values(cs, dt_long)])

    rows, per_case = [], {}
    for i, (label, c) in enumerate(cases):
        plant = study_plant(c)
        zeta = plant.damping_ratio
        os_theory = float(theoretical_overshoot(zeta))
        tp_theory = theoretical_peak_time(plant)
        exact = exact_step_metrics(plant, duration=100.0 if quick else 200.0)
        settled6 = bool(m6["settled"][i])
        ts6 = none_if_nan(m6["settling_time"][i])
        ts_long = none_if_nan(m_long["settling_time"][i])
        ss_measured = float(long["theta"][i, -1])
        ss_6 = float(short["theta"][i, -1])
        peak_time = float(m6["peak_time"][i]) if zeta < 1 else None
        case = {
            "damping": c, "damping_ratio": zeta, "regime": plant.regime(),
            "overshoot": float(m6["overshoot"][i]), "overshoot_theory": os_theory,
            "peak_time": peak_time, "peak_time_theory": tp_theory,
            "rise_time": none_if_nan(m_long["rise_time"][i]),
            "settled_within_6s": settled6, "settling_time_6s": ts6,
            "settling_time": ts_long, "settling_time_theory": exact.settling_time,
            "theta_at_6s": ss_6, "theta_end_long": ss_measured, "theta_ss_theory": theta_ss,
            "metrics_window": {**{k: v[i] for k, v in m6.items()}, "step": True,
                               "final_value_source": finals[i].source,
                               "final_value_uncertainty": finals[i].uncertainty,
                               "final_value_note": finals[i].note},
            "overshoot_rel_error": (abs(float(m6["overshoot"][i]) - os_theory) / os_theory
                                    if zeta < 1 else None),
            "peak_time_rel_error": (abs(peak_time - tp_theory) / tp_theory if zeta < 1 else None),
        }
        per_case[label] = case
        settle = {"settled": settled6, "settling_time": ts6, "needed": ts_long,
                  "window": STUDY_DURATION - STEP_TIME}
        rows.append([label, zeta, plant.regime(), case["overshoot"], os_theory, peak_time, tp_theory,
                     case["rise_time"], settle, ts_long, exact.settling_time, ss_6, ss_measured, theta_ss])

    fig, ax = plt.subplots(figsize=(8.5, 5.5))
    for i, label in enumerate(labels):
        ax.plot(short["t"], short["theta"][i], lw=1.3,
                label=f"{label} (ζ = {study_plant(cases[i][1]).damping_ratio:.3g})")
    ax.axhline(theta_ss, color="k", ls="--", lw=0.8, label="θ_ss = U0/k")
    ax.axvline(STEP_TIME, color="grey", ls=":", lw=0.8)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("θ [rad]")
    ax.set_title("Open-loop step U0 = 1 N·m at t = 2 s (I = 1, k = 2), study 6 s window")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig_short = save_figure(fig, out_dir, "damping")

    fig, ax = plt.subplots(figsize=(8.5, 5.0))
    keep = long["t"] <= 32.0 + 1e-9
    for i, label in enumerate(labels):
        ax.plot(long["t"][keep], long["theta"][i, keep], lw=1.1, label=label)
    ax.axhspan(theta_ss * 0.98, theta_ss * 1.02, color="tab:green", alpha=0.15, label="±2 % band")
    ax.axvline(STUDY_DURATION, color="tab:red", ls=":", lw=1.0, label="end of the study's window")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("θ [rad]")
    ax.set_title("Same steps over 30 s after the step: settling")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    fig_long = save_figure(fig, out_dir, "damping_long")

    table = Table(
        "Open-loop step, measured (RK4, Δt = 1 ms) beside theory. Overshoot and peak time from the 6 s "
        "window (against θ_ss = U0/k); rise (10–90 %) and settling (2 %) from the long window; "
        "'exact t_s' is the 2 % settling time of the closed-form solution.",
        [("case", "{}"), ("ζ", "{:.4f}"), ("regime", "{}"), ("OS [%]", "{:.4f}"),
         ("exp(−ζπ/√(1−ζ²)) [%]", "{:.4f}"), ("t_peak [s]", "{:.4f}"), ("π/ω_d [s]", "{:.4f}"),
         ("t_rise [s]", "{:.4f}"), ("t_settle, 6 s window [s]", settling_cell), ("t_settle [s]", "{:.3f}"),
         ("exact t_s [s]", "{:.3f}"), ("θ(6 s) [rad]", "{:.4f}"), (f"θ({LONG_DURATION:g} s) [rad]", "{:.5f}"),
         ("U0/k [rad]", "{:.4f}")],
        rows)

    c4 = per_case[next(label for label, c in cases if c == 4.0)]
    c10 = per_case[next(label for label, c in cases if c == 10.0)]
    ccrit_label = next(label for label, c in cases if "crit" in label)
    ccrit = per_case[ccrit_label]
    fastest = min(per_case, key=lambda k: per_case[k]["settling_time"])
    discrepancies = [
        Discrepancy("§4.3: c = 4 is the critically damped case.",
                    f"ζ = 4/(2√(1·2)) = {c4['damping_ratio']:.4f} > 1: c = 4 is overdamped; critical damping is "
                    f"c_crit = 2√(I k) = {cases[[l for l, _ in cases].index(ccrit_label)][1]:.4f} N·m·s/rad.",
                    c4["damping_ratio"]),
        Discrepancy("§4.6 / §5: higher damping leads to smoother, faster stabilization.",
                    f"Past critical, more damping is slower: 2 % settling {ccrit['settling_time']:.2f} s at c_crit, "
                    f"{c4['settling_time']:.2f} s at c = 4, {c10['settling_time']:.2f} s at c = 10. The fastest of "
                    f"the set is {fastest} ({per_case[fastest]['settling_time']:.2f} s).",
                    c10["settling_time"], "s"),
        Discrepancy("§4.3: overshoot is minimized at critical damping, and the overdamped case oscillates.",
                    f"Overshoot is 0 for every ζ ≥ 1 (measured {c4['overshoot']:.2g} % at c = 4, "
                    f"{c10['overshoot']:.2g} % at c = 10) and the overdamped response never crosses θ_ss.",
                    c10["overshoot"], "%"),
        Discrepancy("§4.3: the critically damped pitch angle reaches zero.",
                    f"Under the step the response goes to θ_ss = U0/k = {theta_ss:g} rad (measured "
                    f"{ccrit['theta_end_long']:.5f} rad), not zero.",
                    ccrit["theta_end_long"], "rad"),
    ]
    unsettled = [k for k, v in per_case.items() if not v["settled_within_6s"]]
    if unsettled:
        discrepancies.append(Discrepancy(
            "§3–§4.3: the 6 s run (step at 2 s) is used to judge settling of the damping cases.",
            f"{len(unsettled)} of {len(per_case)} cases are not settled within it "
            f"(e.g. c = 0.2 needs {per_case[labels[0]]['settling_time']:.1f} s, c = 10 needs "
            f"{c10['settling_time']:.1f} s).",
            per_case[labels[0]]["settling_time"], "s"))
    reading = [
        f"Measured overshoot and peak time match exp(−ζπ/√(1−ζ²)) and π/ω_d (worst relative difference "
        f"{max(v['overshoot_rel_error'] for v in per_case.values() if v['overshoot_rel_error'] is not None):.1e} "
        f"and {max(v['peak_time_rel_error'] for v in per_case.values() if v['peak_time_rel_error'] is not None):.1e}); "
        f"all cases settle at U0/k = {theta_ss:g} rad.",
        f"Of this set {fastest} (ζ = {per_case[fastest]['damping_ratio']:.3f}) settles fastest "
        f"({per_case[fastest]['settling_time']:.2f} s, c_crit: {ccrit['settling_time']:.2f} s); "
        f"c = 4 (ζ = {c4['damping_ratio']:.3f}) and c = 10 (ζ = {c10['damping_ratio']:.3f}) are overdamped and slower.",
    ]
    return StudyResult(NAME, TITLE, reading, [fig_short, fig_long], [table], {"cases": per_case},
                       {"inertia": INERTIA, "stiffness": STIFFNESS, "step_moment": STEP_MOMENT,
                        "step_time": STEP_TIME, "dt": STUDY_DT, "window": STUDY_DURATION,
                        "long_window": LONG_DURATION, "long_dt": dt_long, "dampings": cs,
                        "settling_band": 0.02, "rise_limits": [0.1, 0.9]},
                       discrepancies)
