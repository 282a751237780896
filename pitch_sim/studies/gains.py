"""Study 6 — PD gains (goes beyond the study): a Kp × Kd grid on the study's PD case.

Plant I = 1, c = 0.5, k = 2; PD u = −Kp θ − Kd q (θ_ref = 0) rejecting U0 = 1 N·m at t = 2 s;
metrics over 10 s after the step against the model's final value θ_ss = U0/(k + Kp). All
grid points go through ``pitch-sim sweep``'s code path (``sweep.run.run_sweep``, spec
overshoot ≤ 5 %, best = least settling time). The ζ_cl = 1 curve is Kd = 2√(I (k + Kp)) − c.
The best pair is re-checked by a single ``engine.simulate`` run with a PDController (the
node's code path).
"""

import math

import numpy as np

from ..core.control import PDController
from ..core.inputs import Step
from ..core.scenario import Scenario
from ..response.evaluation import evaluate
from ..sim.engine import simulate_scenario
from ..sweep.run import run_sweep
from ..sweep.space import Axis
from ..sweep.spec import best, meets, parse_spec
from .common import INERTIA, STEP_MOMENT, STEP_TIME, STIFFNESS, StudyResult, Table, save_figure, study_plant

NAME = "gains"
TITLE = "PD gain maps"
DAMPING = 0.5
DURATION = STEP_TIME + 10.0
OVERSHOOT_LIMIT = 5.0
KP_RANGE = (0.0, 20.0)
KD_RANGE = (0.0, 10.0)


def grid(quick=False):
    """(kp values, kd values, dt)."""
    n = 21 if quick else 81
    return (np.linspace(*KP_RANGE, n), np.linspace(*KD_RANGE, n), 0.002 if quick else 0.001)


def closed_loop_zeta(kp, kd, damping=DAMPING):
    """ζ_cl = (c + Kd) / (2 √(I (k + Kp)))."""
    return (damping + kd) / (2.0 * np.sqrt(INERTIA * (STIFFNESS + kp)))


def pair_scenario(kp, kd, dt):
    """The study's PD case with gains (Kp, Kd) at Δt = dt."""
    return Scenario(plant=study_plant(DAMPING), inputs=Step(STEP_TIME, STEP_MOMENT),
                    controller=PDController(kp=kp, kd=kd), dt=dt, duration=DURATION, name=NAME)


def evaluate_pair(kp, kd, dt):
    """Brute-force metrics of one gain pair: engine.simulate with a PDController, then
    evaluation.evaluate (what ``pitch-sim simulate`` reports)."""
    scenario = pair_scenario(kp, kd, dt)
    return evaluate(scenario, simulate_scenario(scenario)).as_dict()


def grid_sweep(kps, kds, dt, progress=None):
    """The Kp × Kd grid through the sweep's code path: (SweepResult, meets-spec mask, best index)."""
    result = run_sweep(pair_scenario(0.0, 0.0, dt), [Axis("kp", tuple(float(v) for v in kps)), Axis("kd", tuple(float(v) for v in kds))],
                       progress=progress)
    ok = meets(result.results, parse_spec(f"overshoot<={OVERSHOOT_LIMIT:g}"))
    return result, ok, best(result.results, ok)


def run(out_dir, quick=False, progress=None):
    import matplotlib.pyplot as plt
    from matplotlib.colors import TwoSlopeNorm

    kps, kds, dt = grid(quick)
    KP, KD = np.meshgrid(kps, kds, indexing="ij")
    result, _, winner = grid_sweep(kps, kds, dt, progress)
    overshoot = result.results["overshoot"].reshape(KP.shape)
    settling = result.results["settling_time"].reshape(KP.shape)
    zeta = closed_loop_zeta(KP, KD)
    i, j = (int(v) for v in np.unravel_index(winner, KP.shape))
    kp_best, kd_best = float(kps[i]), float(kds[j])
    brute = evaluate_pair(kp_best, kd_best, dt)
    zeta_best = float(zeta[i, j])

    ext = [kps[0], kps[-1], kds[0], kds[-1]]
    fig, axes = plt.subplots(1, 3, figsize=(16, 5))
    kp_line = np.linspace(*KP_RANGE, 400)
    kd_crit = 2.0 * np.sqrt(INERTIA * (STIFFNESS + kp_line)) - DAMPING
    panels = ((overshoot, "overshoot [%]", "viridis"), (settling, "2 % settling time [s]", "magma_r"),
              (zeta, "ζ_cl", "coolwarm"))
    for ax, (values, label, cmap) in zip(axes, panels):
        norm = TwoSlopeNorm(vmin=0.0, vcenter=1.0, vmax=max(2.0, float(np.nanmax(zeta)))) if label == "ζ_cl" else None
        img = ax.imshow(values.T, origin="lower", extent=ext, aspect="auto", cmap=cmap,
                        interpolation="nearest", norm=norm)
        fig.colorbar(img, ax=ax, label=label)
        ax.plot(kp_line, kd_crit, "w-", lw=2)
        ax.plot(kp_line, kd_crit, "k--", lw=1, label="ζ_cl = 1")
        ax.contour(KP, KD, overshoot, levels=[OVERSHOOT_LIMIT], colors="tab:red", linewidths=1)
        ax.plot(kp_best, kd_best, "r*", ms=14, mec="k", label=f"best: Kp = {kp_best:g}, Kd = {kd_best:g}")
        ax.plot(4.0, 1.0, "wo", mec="k", label="study: Kp = 4, Kd = 1")
        ax.set_xlim(ext[:2])
        ax.set_ylim(ext[2:])
        ax.set_xlabel("Kp [N·m/rad]")
        ax.set_ylabel("Kd [N·m·s/rad]")
        ax.set_title(label + (" (blank: not settled in 10 s)" if "settling" in label else ""))
    axes[0].legend(fontsize=7, loc="upper left")
    fig.suptitle("PD rejecting U0 = 1 N·m (I = 1, c = 0.5, k = 2); red contour: overshoot = 5 %")
    fig.tight_layout()
    figure = save_figure(fig, out_dir, "gains")

    i4 = int(np.argmin(np.abs(kps - 4.0)))
    j1 = int(np.argmin(np.abs(kds - 1.0)))
    rows = [["best on grid (sweep)", kp_best, kd_best, zeta_best, float(overshoot[i, j]), float(settling[i, j])],
            ["best pair, brute force (simulate)", kp_best, kd_best, zeta_best, brute["overshoot"],
             brute["settling_time"]],
            ["study pair (sweep)", float(kps[i4]), float(kds[j1]), float(zeta[i4, j1]),
             float(overshoot[i4, j1]), float(settling[i4, j1])]]
    table = Table(f"Best gain pair on the {kps.size} × {kds.size} grid (min settling time with overshoot "
                  f"≤ {OVERSHOOT_LIMIT:g} %) and its brute-force re-evaluation",
                  [("case", "{}"), ("Kp [N·m/rad]", "{:g}"), ("Kd [N·m·s/rad]", "{:g}"), ("ζ_cl", "{:.4f}"),
                   ("OS [%]", "{:.4f}"), ("t_settle [s]", "{:.4f}")], rows)
    on_edge = i == kps.size - 1
    metrics = {
        "kp": kps, "kd": kds, "dt": dt, "best": {
            "kp": kp_best, "kd": kd_best, "zeta_cl": zeta_best,
            "natural_frequency_cl": math.sqrt((STIFFNESS + kp_best) / INERTIA),
            "overshoot": float(overshoot[i, j]), "settling_time": float(settling[i, j]),
            "brute_force_overshoot": brute["overshoot"], "brute_force_settling_time": brute["settling_time"],
            "on_kp_edge": bool(on_edge)},
        "study_pair": {"kp": 4.0, "kd": 1.0, "zeta_cl": float(zeta[i4, j1]),
                       "overshoot": float(overshoot[i4, j1]), "settling_time": float(settling[i4, j1])},
        "feasible_points": int(np.count_nonzero((overshoot <= OVERSHOOT_LIMIT) & np.isfinite(settling))),
        "points": int(overshoot.size),
    }
    reading = [
        f"The fastest pair with overshoot ≤ {OVERSHOOT_LIMIT:g} % is Kp = {kp_best:g}, Kd = {kd_best:g} "
        f"(ζ_cl = {zeta_best:.3f}, t_s = {settling[i, j]:.3f} s, OS = {overshoot[i, j]:.2f} %), just "
        f"underdamped, inside the ζ_cl = 1 curve; the study's Kp = 4, Kd = 1 gives OS {overshoot[i4, j1]:.1f} %.",
        ("It lies on the Kp edge of the grid: settling keeps shrinking with ω_n,cl = √((k + Kp)/I), so in practice "
         "the moment limit and sensor noise, not the plant, bound the gains." if on_edge else
         "The optimum is interior to the grid."),
    ]
    return StudyResult(NAME, TITLE, reading, [figure], [table], metrics,
                       {"inertia": INERTIA, "damping": DAMPING, "stiffness": STIFFNESS,
                        "step_moment": STEP_MOMENT, "step_time": STEP_TIME, "duration": DURATION, "dt": dt,
                        "kp_range": KP_RANGE, "kd_range": KD_RANGE, "grid": [kps.size, kds.size],
                        "overshoot_limit": OVERSHOOT_LIMIT},
                       printed=[f"best gains: Kp={kp_best:g} Kd={kd_best:g} ζ_cl={zeta_best:.3f} "
                                f"t_s={settling[i, j]:.3f} s OS={overshoot[i, j]:.2f} %"])
