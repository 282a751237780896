"""Study 7 — regimes over (c, k) (goes beyond the study): ζ and settling time of the open-loop step.

I = 1 kg·m², step U0 = 1 N·m at t = 0 from rest, 40 s window, Δt = 5 ms (RK4 error < 1e-8 rad).
ζ = c/(2√(I k)); the regime boundary ζ = 1 is c = 2√(I k). The measured regime is
"oscillatory" when the response overshoots θ_ss = U0/k; it must agree with ζ < 1 wherever the
theoretical overshoot exceeds OS_RESOLVABLE (closer to ζ = 1 the overshoot is too small to see).
Since t_s·ω_n depends on ζ only, a 1-D scan in ζ gives the damping ratio of fastest settling.
"""

import numpy as np

from ..core.inputs import Step
from ..sim.engine import sweep
from .common import (
    INERTIA,
    STEP_MOMENT,
    STIFFNESS,
    STUDY_DAMPINGS,
    Discrepancy,
    StudyResult,
    Table,
    save_figure,
    theoretical_overshoot,
)

NAME = "regimes"
TITLE = "Damping regimes over (c, k)"
DURATION = 40.0
DT = 0.005
OS_RESOLVABLE = 1e-3
C_RANGE = (0.05, 10.0)
K_RANGE = (0.25, 10.0)


def run(out_dir, quick=False, progress=None):
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    n = 25 if quick else 80
    cs = np.linspace(*C_RANGE, n)
    ks = np.linspace(*K_RANGE, n)
    C, K = np.meshgrid(cs, ks, indexing="ij")
    m = sweep(inertia=INERTIA, damping=C, stiffness=K, inputs=Step(0.0, STEP_MOMENT), dt=DT,
              duration=DURATION, final_value="theory", progress=progress)
    zeta = C / (2.0 * np.sqrt(INERTIA * K))
    os_theory = theoretical_overshoot(zeta)
    settling = m["settling_time"]
    oscillatory = m["overshoot"] > 0.5 * OS_RESOLVABLE
    resolvable = (zeta >= 1.0) | (os_theory > OS_RESOLVABLE)
    mismatches = int(np.count_nonzero(resolvable & (oscillatory != (zeta < 1.0))))
    os_error = np.abs(m["overshoot"] - os_theory)
    os_rel = np.where(os_theory > 1.0, os_error / np.where(os_theory > 1.0, os_theory, 1.0), 0.0)

    zetas = np.linspace(0.3, 2.0, 86 if quick else 341)
    c_scan = zetas * 2.0 * np.sqrt(INERTIA * STIFFNESS)
    scan = sweep(inertia=INERTIA, damping=c_scan, stiffness=STIFFNESS, inputs=Step(0.0, STEP_MOMENT),
                 dt=0.002, duration=20.0, final_value="theory", progress=progress)
    wn = np.sqrt(STIFFNESS / INERTIA)
    ts_wn = scan["settling_time"] * wn
    k_opt = int(np.nanargmin(ts_wn))
    zeta_opt = float(zetas[k_opt])
    crit = int(np.argmin(np.abs(zetas - 1.0)))

    fig, axes = plt.subplots(1, 3, figsize=(17, 5))
    ext = [cs[0], cs[-1], ks[0], ks[-1]]
    k_line = np.linspace(*K_RANGE, 400)
    for ax, values, label, cmap in ((axes[0], zeta, "ζ", "coolwarm"),
                                    (axes[1], settling, "2 % settling time [s]", "magma_r")):
        norm = TwoSlopeNorm(vmin=0.0, vcenter=1.0, vmax=3.0) if label == "ζ" else None
        img = ax.imshow(values.T, origin="lower", extent=ext, aspect="auto", cmap=cmap,
                        interpolation="nearest", norm=norm)
        fig.colorbar(img, ax=ax, label=label)
        ax.plot(2.0 * np.sqrt(INERTIA * k_line), k_line, "w-", lw=2.2)
        ax.plot(2.0 * np.sqrt(INERTIA * k_line), k_line, "k--", lw=1,
                label="ζ = 1 (critical): c = 2√(I k)")
        ax.plot(STUDY_DAMPINGS, [STIFFNESS] * len(STUDY_DAMPINGS), "g^", mec="k", label="study cases (k = 2)")
        ax.set_xlim(ext[:2])
        ax.set_ylim(ext[2:])
        ax.set_xlabel("c [N·m·s/rad]")
        ax.set_ylabel("k [N·m/rad]")
        ax.text(1.0, 8.5, "underdamped", fontsize=9, color="k")
        ax.text(7.5, 1.2, "overdamped", fontsize=9, color="k")
    axes[0].set_title("damping ratio ζ (white: ζ = 1; colour clipped at 3)")
    axes[1].set_title(f"settling time, open-loop step (blank: not settled in {DURATION:g} s)")
    axes[0].legend(fontsize=7, loc="center right")
    ax = axes[2]
    ax.plot(zetas, ts_wn, lw=1.2)
    ax.axvline(1.0, color="k", ls="--", lw=0.8, label="ζ = 1")
    ax.plot(zeta_opt, ts_wn[k_opt], "r*", ms=12, label=f"fastest: ζ = {zeta_opt:.3f}")
    ax.set_xlabel("ζ")
    ax.set_ylabel("t_s · ω_n (2 % band) [rad]")
    ax.set_title("normalised settling time vs ζ")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    figure = save_figure(fig, out_dir, "regimes")

    counts = {"underdamped": int(np.count_nonzero(zeta < 1)), "overdamped": int(np.count_nonzero(zeta > 1)),
              "critical": int(np.count_nonzero(zeta == 1))}
    table = Table(
        f"Regime check on the {n} × {n} (c, k) grid and the fastest-settling damping ratio",
        [("quantity", "{}"), ("value", "{:.4g}")],
        [["grid points", float(zeta.size)], ["underdamped points (ζ < 1)", float(counts["underdamped"])],
         ["overdamped points (ζ > 1)", float(counts["overdamped"])],
         ["regime mismatches (measured overshoot vs ζ < 1)", float(mismatches)],
         ["points too close to ζ = 1 to resolve", float(np.count_nonzero(~resolvable))],
         ["max |OS − OS_theory| [% points]", float(os_error.max())],
         ["max relative OS error (OS_theory > 1 %)", float(os_rel.max())],
         ["points not settled in 40 s", float(np.count_nonzero(np.isnan(settling)))],
         ["ζ of fastest 2 % settling", zeta_opt], ["t_s·ω_n at that ζ", float(ts_wn[k_opt])],
         ["t_s·ω_n at ζ = 1", float(ts_wn[crit])],
         ["overshoot at the fastest ζ [%]", float(theoretical_overshoot(zeta_opt))]])
    metrics = {"grid": n, "dt": DT, "duration": DURATION, "regime_mismatches": mismatches,
               "unresolved_points": int(np.count_nonzero(~resolvable)), "counts": counts,
               "max_overshoot_error": float(os_error.max()), "max_overshoot_rel_error": float(os_rel.max()),
               "not_settled_points": int(np.count_nonzero(np.isnan(settling))),
               "zeta_fastest": zeta_opt, "ts_wn_fastest": float(ts_wn[k_opt]),
               "ts_wn_critical": float(ts_wn[crit]),
               "overshoot_at_fastest": float(theoretical_overshoot(zeta_opt)),
               "settling_time_fastest_k2": float(scan["settling_time"][k_opt]),
               "settling_time_critical_k2": float(scan["settling_time"][crit])}
    discrepancies = [Discrepancy(
        "§4.3: critical damping is the balance point where the system reaches equilibrium most rapidly.",
        f"The 2 % settling time is shortest at ζ ≈ {zeta_opt:.3f} (t_s·ω_n = {ts_wn[k_opt]:.3f}, with "
        f"{theoretical_overshoot(zeta_opt):.2f} % overshoot), not at ζ = 1 (t_s·ω_n = {ts_wn[crit]:.3f}); "
        f"for k = 2: {scan['settling_time'][k_opt]:.3f} s vs {scan['settling_time'][crit]:.3f} s.",
        zeta_opt)]
    reading = [
        f"The measured regime (overshoot or not) matches ζ < 1 at every resolvable point of the grid "
        f"({mismatches} mismatches of {zeta.size}); the boundary is the curve c = 2√(I k).",
        f"Settling time grows both towards small c and far past the boundary; in normalised form it is "
        f"smallest at ζ ≈ {zeta_opt:.3f}, slightly underdamped.",
    ]
    return StudyResult(NAME, TITLE, reading, [figure], [table], metrics,
                       {"inertia": INERTIA, "step_moment": STEP_MOMENT, "step_time": 0.0, "dt": DT,
                        "duration": DURATION, "c_range": C_RANGE, "k_range": K_RANGE, "grid": [n, n],
                        "zeta_scan": [0.3, 2.0, zetas.size]},
                       discrepancies)
