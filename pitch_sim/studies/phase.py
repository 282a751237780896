"""Study 4 — phase portraits θ vs q (study §4.4, figure 5) for the damping set.

(a) the study's step U0 = 1 N·m at t = 2 s from rest: start (0, 0), equilibrium (U0/k, 0);
(b) the free response from θ0 = 1 rad, q0 = 0: equilibrium at the origin.
Crossings = sign changes of θ − θ_eq (0 for ζ ≥ 1); distance = |(θ − θ_eq, q)| at a time.
"""

import numpy as np

from ..core.inputs import Step
from ..sim.engine import sweep
from .common import (
    INERTIA,
    STEP_MOMENT,
    STEP_TIME,
    STIFFNESS,
    STUDY_DURATION,
    Discrepancy,
    StudyResult,
    Table,
    damping_set,
    save_figure,
    study_plant,
)

NAME = "phase"
TITLE = "Phase portraits"
WINDOW = STEP_TIME + 30.0


def crossings(x):
    """Number of sign changes of x, ignoring exact zeros and the start at rest."""
    s = np.sign(x)
    s = s[s != 0]
    return int(np.count_nonzero(s[1:] != s[:-1]))


def run(out_dir, quick=False, progress=None):
    import matplotlib.pyplot as plt

    cases = damping_set()
    cs = np.array([c for _, c in cases])
    dt = 0.002 if quick else 0.001
    theta_eq = STEP_MOMENT / STIFFNESS
    step = sweep(inertia=INERTIA, damping=cs, stiffness=STIFFNESS, inputs=Step(STEP_TIME, STEP_MOMENT),
                 dt=dt, duration=WINDOW, metrics=False, progress=progress)
    free = sweep(inertia=INERTIA, damping=cs, stiffness=STIFFNESS, theta0=1.0, dt=dt,
                 duration=WINDOW - STEP_TIME, metrics=False, progress=progress)
    t = step["t"]
    after = t >= STEP_TIME
    i6 = int(round(STUDY_DURATION / dt))
    i4 = int(round((STUDY_DURATION - STEP_TIME) / dt))

    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5))
    rows, per_case = [], {}
    for i, (label, c) in enumerate(cases):
        plant = study_plant(c)
        th, q = step["theta"][i], step["q"][i]
        line, = axes[0].plot(th, q, lw=1.1, label=f"{label} (ζ = {plant.damping_ratio:.3g})")
        th_f, q_f = free["theta"][i], free["q"][i]
        axes[1].plot(th_f, q_f, lw=1.1, color=line.get_color(), label=label)
        n_step = crossings(th[after] - theta_eq)
        n_free = crossings(th_f)
        d6 = float(np.hypot(th[i6] - theta_eq, q[i6]))
        d_end = float(np.hypot(th[-1] - theta_eq, q[-1]))
        d4_free = float(np.hypot(th_f[i4], q_f[i4]))
        per_case[label] = {"damping": c, "damping_ratio": plant.damping_ratio, "regime": plant.regime(),
                           "step_crossings": n_step, "free_crossings": n_free,
                           "step_distance_6s": d6, "step_distance_end": d_end,
                           "free_distance_4s": d4_free}
        rows.append([label, plant.damping_ratio, plant.regime(), n_step, d6, d_end, n_free, d4_free])
    for ax, eq, title in ((axes[0], theta_eq, "(a) step U0 = 1 N·m at t = 2 s from rest"),
                          (axes[1], 0.0, "(b) free response from θ0 = 1 rad")):
        start = (0.0, 0.0) if eq else (1.0, 0.0)
        ax.plot(*start, "ko", mfc="white", ms=8, label="start", zorder=5)
        ax.plot(eq, 0.0, "k*", ms=12, label="equilibrium", zorder=5)
        ax.set_xlabel("θ [rad]")
        ax.set_ylabel("q [rad/s]")
        ax.set_title(title + f", {WINDOW - STEP_TIME:g} s")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    figure = save_figure(fig, out_dir, "phase")

    table = Table(
        f"Phase-plane measures: crossings of the equilibrium and distance |(θ − θ_eq, q)| "
        f"(step: at t = 6 s and t = {WINDOW:g} s; free: at t = 4 s)",
        [("case", "{}"), ("ζ", "{:.4f}"), ("regime", "{}"), ("step crossings", "{:d}"),
         ("step dist. at 6 s", "{:.3e}"), (f"step dist. at {WINDOW:g} s", "{:.3e}"),
         ("free crossings", "{:d}"), ("free dist. at 4 s", "{:.3e}")],
        rows)
    labels = list(per_case)
    under = per_case[labels[0]]
    crit = next(v for v in per_case.values() if v["regime"] == "critically damped")
    c10 = next(v for v in per_case.values() if v["damping"] == 10.0)
    discrepancies = [
        Discrepancy("§4.4: the underdamped portrait keeps rotating around the phase plot until infinity.",
                    f"It spirals into the equilibrium: for c = 0.2 the distance falls from "
                    f"{under['step_distance_6s']:.3f} at 6 s to {under['step_distance_end']:.2e} at {WINDOW:g} s "
                    f"(envelope e^(−ct/2I)); it crosses θ_ss {under['step_crossings']} times in {WINDOW - STEP_TIME:g} s.",
                    under["step_distance_end"]),
        Discrepancy("§4.4: the critically damped case reaches the origin in one oscillation; the overdamped never does.",
                    f"Neither oscillates (0 crossings) and both approach the equilibrium asymptotically; the step "
                    f"equilibrium is (U0/k, 0) = ({theta_eq:g}, 0), not the origin. At 6 s: distance "
                    f"{crit['step_distance_6s']:.3e} (critical) vs {c10['step_distance_6s']:.3e} (c = 10).",
                    crit["step_distance_6s"]),
    ]
    reading = [
        f"Underdamped cases spiral into the equilibrium ({under['step_crossings']} crossings for c = 0.2 in "
        f"{WINDOW - STEP_TIME:g} s); ζ ≥ 1 cases approach it without crossing.",
        f"The step portraits end at (U0/k, 0) = ({theta_eq:g}, 0), the free ones at the origin; the c = 10 "
        f"trajectory first runs along the fast eigen-direction, then creeps along the slow one.",
    ]
    return StudyResult(NAME, TITLE, reading, [figure], [table], {"cases": per_case},
                       {"inertia": INERTIA, "stiffness": STIFFNESS, "step_moment": STEP_MOMENT,
                        "step_time": STEP_TIME, "dt": dt, "window": WINDOW, "dampings": cs},
                       discrepancies)
