"""Study 2 — time step (study §4.2, figures 2–3): θ(t) for several Δt up to and past the RK4 limit.

The RK4 step of the linear plant multiplies each mode by R(λΔt) (eq. 6); it is stable while
|R(λΔt)| ≤ 1 for both eigenvalues λ. The largest stable Δt (``max_stable_dt``) is set by the
eigenvalue of largest modulus, so the stiff c = 10 case has a far smaller limit than the
validation case. Free response u = 0 from θ0 = 1 rad, q0 = 0.
"""

import math

import numpy as np

from ..core.integrator import max_stable_dt, rk4_amplification
from ..sim.engine import simulate
from .common import Discrepancy, StudyResult, Table, save_figure, study_plant

NAME = "timestep"
TITLE = "Time step and RK4 stability"
STUDY_DTS = (0.005, 0.015, 0.03)
CHECK_DT = 0.01
WINDOW = 6.0
LONG_WINDOW = 40.0


def run_free(plant, dt, duration):
    """Free response from θ0 = 1 over ⌈duration/Δt⌉ whole steps."""
    n = max(1, math.ceil(duration / dt - 1e-9))
    return simulate(plant, None, None, 1.0, 0.0, dt, n * dt)


def spectral_radius(plant, dt):
    """max |R(λ Δt)| over the plant's eigenvalues (> 1: the RK4 map grows)."""
    return float(np.max(np.abs(rk4_amplification(plant.eigenvalues() * dt))))


def case_rows(label, plant, dts, duration):
    """Rows (label, Δt, |R|max, max error, stable) and the runs."""
    rows, runs = [], {}
    for dt in dts:
        run = run_free(plant, dt, duration)
        exact, _ = plant.free_response(run.t, 1.0, 0.0)
        err = float(np.max(np.abs(run.theta - exact)))
        radius = spectral_radius(plant, dt)
        rows.append([label, float(dt), radius, err, float(abs(run.theta[-1])), radius <= 1.0 + 1e-12])
        runs[dt] = run
    return rows, runs


def run(out_dir, quick=False, progress=None):
    import matplotlib.pyplot as plt

    base = study_plant(0.5)
    stiff = study_plant(10.0)
    h_base = max_stable_dt(base.eigenvalues())
    h_stiff = max_stable_dt(stiff.eigenvalues())
    large_base = (0.1, 0.3, 1.0, round(0.97 * h_base, 4), round(1.03 * h_base, 4))
    large_stiff = (0.1, 0.25, round(0.97 * h_stiff, 4), 0.3, round(1.1 * h_stiff, 4))

    rows_a, runs_a = case_rows("c = 0.5", base, STUDY_DTS + large_base, LONG_WINDOW)
    rows_b, runs_b = case_rows("c = 10", stiff, STUDY_DTS + large_stiff, LONG_WINDOW)
    check = run_free(base, CHECK_DT, WINDOW)
    exact_check, _ = base.free_response(check.t, 1.0, 0.0)
    check_err = float(np.max(np.abs(check.theta - exact_check)))

    fig, axes = plt.subplots(3, 1, figsize=(8, 10))
    tf = np.linspace(0, WINDOW, 1201)
    exact_f, _ = base.free_response(tf, 1.0, 0.0)
    ax = axes[0]
    ax.plot(tf, exact_f, "k", lw=2.5, alpha=0.3, label="analytic (eq. 8)")
    ax.plot(check.t, check.theta, "--", lw=1.2, label=f"RK4 Δt = {CHECK_DT:g} s (max error {check_err:.1e} rad)")
    for dt in STUDY_DTS:
        r = runs_a[dt]
        keep = r.t <= WINDOW + 1e-9
        ax.plot(r.t[keep], r.theta[keep], lw=0.9, label=f"RK4 Δt = {dt:g} s")
    ax.set_title("Validation case c = 0.5: study time steps vs analytic")
    ax.set_ylabel("θ [rad]")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7)
    for ax, plant, runs, large, h, label in ((axes[1], base, runs_a, large_base, h_base, "c = 0.5"),
                                             (axes[2], stiff, runs_b, large_stiff, h_stiff, "c = 10")):
        tl = np.linspace(0, LONG_WINDOW, 4001)
        ex, _ = plant.free_response(tl, 1.0, 0.0)
        ax.plot(tl, ex, "k", lw=2.5, alpha=0.3, label="analytic")
        for dt in large:
            r = runs[dt]
            tag = "stable" if spectral_radius(plant, dt) <= 1 else "UNSTABLE"
            ax.plot(r.t, r.theta, ".-", ms=3, lw=0.8, label=f"Δt = {dt:g} s ({tag})")
        ax.set_ylim(-1.6, 1.6)
        ax.set_xlim(0, LONG_WINDOW)
        ax.set_title(f"{label}: large steps; RK4 stability limit Δt* = {h:.4f} s")
        ax.set_ylabel("θ [rad]")
        ax.set_xlabel("t [s]")
        ax.legend(fontsize=7, ncol=2)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    figure = save_figure(fig, out_dir, "timestep")

    table = Table(f"Free response θ0 = 1 over {LONG_WINDOW:g} s: RK4 amplification max|R(λΔt)| and "
                  "max |θ_RK4 − θ_exact| over the run",
                  [("case", "{}"), ("Δt [s]", "{:g}"), ("max|R(λΔt)|", "{:.6f}"),
                   ("max error [rad]", "{:.3e}"), ("|θ| at end [rad]", "{:.3e}"), ("stable", "{}")],
                  rows_a + rows_b)
    limits = Table("Largest stable Δt (|R(λΔt)| ≤ 1 for both eigenvalues)",
                   [("case", "{}"), ("eigenvalues [1/s]", "{}"), ("Δt* [s]", "{:.6f}")],
                   [["c = 0.5", ", ".join(f"{e:.4g}" for e in base.eigenvalues()), h_base],
                    ["c = 10", ", ".join(f"{e:.4g}" for e in stiff.eigenvalues()), h_stiff]])
    metrics = {"max_stable_dt": {"c=0.5": h_base, "c=10": h_stiff},
               "check_dt": CHECK_DT, "check_max_error": check_err,
               "study_dt_max_error": {str(dt): runs_err for dt, runs_err in
                                      zip(STUDY_DTS, [r[3] for r in rows_a[:3]])},
               "stiff_dt_0.3_stable": bool(spectral_radius(stiff, 0.3) <= 1.0),
               "stiff_dt_0.3_radius": spectral_radius(stiff, 0.3)}
    reading = [
        f"At Δt = {CHECK_DT:g} s RK4 matches eq. 8 to {check_err:.1e} rad; Δt = 0.005, 0.015, 0.03 s differ "
        f"from it by at most {max(r[3] for r in rows_a[:3]):.1e} rad, so the curves of figure 3 coincide.",
        f"RK4 stays stable up to Δt* = {h_base:.4f} s for c = 0.5 but only Δt* = {h_stiff:.4f} s for c = 10 "
        f"(eigenvalue {min(stiff.eigenvalues().real):.3f} 1/s): Δt = 0.3 s diverges there "
        f"(|R| = {spectral_radius(stiff, 0.3):.3f} per step).",
    ]
    err_03 = next(r[3] for r in rows_a if r[1] == 0.3)
    metrics["validation_dt_0.3_max_error"] = err_03
    discrepancies = [Discrepancy(
        "§4.2: time steps 'on the order of 0.3 or less' are valid.",
        f"Not for the study's own stiff case: with c = 10 the RK4 limit is Δt* = {h_stiff:.4f} s and Δt = 0.3 s "
        f"diverges (|R| = {spectral_radius(stiff, 0.3):.3f} per step); for c = 0.5 it is stable but already "
        f"{err_03:.1e} rad off, {err_03 / next(r[3] for r in rows_a if r[1] == 0.03):.0f} times the error at "
        "Δt = 0.03 s.",
        h_stiff, "s")]
    return StudyResult(NAME, TITLE, reading, [figure], [limits, table], metrics,
                       {"inertia": 1.0, "stiffness": 2.0, "dampings": [0.5, 10.0], "theta0": 1.0,
                        "q0": 0.0, "window": LONG_WINDOW},
                       discrepancies,
                       printed=[f"largest stable dt: c=0.5 -> {h_base:.6f} s, c=10 -> {h_stiff:.6f} s"])
