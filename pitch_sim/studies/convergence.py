"""Study 1 — RK4 convergence (study §2.5, figure 1): |θ_RK4(T) − θ_exact(T)| vs Δt.

Validation case u = 0, θ0 = 1 rad, q0 = 0, I = 1, k = 2, c = 0.5, T = 6 s. The fitted
log-log slope is the observed order (theory 4); the reference line is C·Δt⁴.
"""

import numpy as np

from ..sim.convergence import VALIDATION_PLANT, convergence_study
from .common import StudyResult, Table, save_figure

NAME = "convergence"
TITLE = "RK4 error convergence"
DTS = (0.2, 0.1, 0.05, 0.025, 0.0125, 0.00625, 0.003125)


def run(out_dir, quick=False, progress=None):
    """Run the study, write its figure, return a StudyResult."""
    import matplotlib.pyplot as plt

    dts = DTS[:-1] if quick else DTS
    res = convergence_study(VALIDATION_PLANT, theta0=1.0, q0=0.0, duration=6.0, dts=dts)
    dt, err, err_max = res["dt"], res["error_at_T"], res["max_error"]
    order = np.concatenate([[np.nan], np.log(err[:-1] / err[1:]) / np.log(dt[:-1] / dt[1:])])
    mid = len(dt) // 2
    ref = err[mid] * (dt / dt[mid]) ** 4

    fig, ax = plt.subplots(figsize=(6.5, 5))
    ax.loglog(dt, err, "o-", label="|θ_RK4(T) − θ_exact(T)|")
    ax.loglog(dt, err_max, "s--", ms=4, label="max over [0, T]")
    ax.loglog(dt, np.exp(res["intercept"]) * dt ** res["slope"], "k:",
              label=f"fit: slope {res['slope']:.3f}")
    ax.loglog(dt, ref, color="tab:red", lw=0.8, label="O(Δt⁴) reference")
    ax.set_xlabel("Δt [s]")
    ax.set_ylabel("absolute error in θ [rad]")
    ax.set_title("RK4 convergence, validation case (u = 0, θ0 = 1, c = 0.5)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    figure = save_figure(fig, out_dir, "convergence")

    table = Table("Error at T = 6 s and maximum error vs Δt; local order log(e_i/e_i+1)/log(Δt_i/Δt_i+1)",
                  [("Δt [s]", "{:g}"), ("error at T [rad]", "{:.3e}"), ("max error [rad]", "{:.3e}"),
                   ("local order", "{:.3f}")],
                  [[float(a), float(b), float(c), float(d)] for a, b, c, d in zip(dt, err, err_max, order)])
    metrics = {"slope": res["slope"], "intercept": res["intercept"], "theory_order": 4.0,
               "dt": dt, "error_at_T": err, "max_error": err_max, "local_order": order}
    reading = [
        f"The error at T falls on a straight line of slope {res['slope']:.3f} in log-log (theory: 4), "
        f"from {err[0]:.2e} rad at Δt = {dt[0]:g} s to {err[-1]:.2e} rad at Δt = {dt[-1]:g} s.",
        f"At the study's Δt = 1 ms the error would be about {np.exp(res['intercept']) * 1e-3 ** res['slope']:.1e} rad: "
        "the integrator is far more accurate than any plotted quantity needs.",
    ]
    return StudyResult(NAME, TITLE, reading, [figure], [table], metrics,
                       {"inertia": 1.0, "damping": 0.5, "stiffness": 2.0, "theta0": 1.0, "q0": 0.0,
                        "duration": 6.0, "dts": list(dts)},
                       printed=[f"convergence slope = {res['slope']:.4f} (theory 4)"])
