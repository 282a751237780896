"""Study 5 — open-loop step vs PD (study §4.5, figure 6), and PD tracking a θ_ref step.

Cases (I = 1, c = 0.5, k = 2, Δt = 1 ms, T = 6 s as in the study):

* open loop: step U0 = 1 N·m at t = 2 s (config/step_c0.5.yaml);
* PD Kp = 4, Kd = 1 rejecting the same step, θ_ref = 0 (config/pd.yaml);
* PD tracking θ_ref = 0.2 rad from rest (config/pd_track.yaml), and the same with
  feed-forward k_ff = k.

Closed loop I θ'' + (c + Kd) θ' + (k + Kp) θ = Kp θ_ref + k_ff θ_ref + u_dist:
ζ_cl = (c + Kd)/(2√(I(k + Kp))), ω_n,cl = √((k + Kp)/I), θ_ss = ((Kp + k_ff) θ_ref + U0)/(k + Kp),
which is the final value every metric is judged against (``final_value``, source model).
"""

import math
from dataclasses import replace

from ..base.resources import config_path
from ..core.control import PDController
from ..core.scenario import Scenario
from ..response.evaluation import evaluate, scenario_step
from ..response.final_value import model_final_value
from ..sim.engine import simulate_scenario
from .common import Discrepancy, StudyResult, Table, save_figure, settling_cell, theoretical_overshoot

NAME = "step-vs-pd"
TITLE = "Open-loop step vs PD control"
LONG_EXTRA = 30.0


def scenarios():
    """[(label, Scenario)] of the study's comparison."""
    step = Scenario.from_yaml(config_path("step_c0.5"))
    pd = Scenario.from_yaml(config_path("pd"))
    track = Scenario.from_yaml(config_path("pd_track"))
    c = track.controller
    ff = replace(track, controller=PDController(kp=c.kp, kd=c.kd, theta_ref=c.theta_ref,
                                                feedforward_stiffness=track.plant.stiffness),
                 name="pd_track_ff")
    return [("open-loop step", step), ("PD rejecting step", pd), ("PD tracking θ_ref", track),
            ("PD tracking θ_ref + feed-forward", ff)]


def describe(scenario):
    """Short text of a scenario's parameters."""
    p, c = scenario.plant, scenario.controller
    text = f"{scenario.name}: c = {p.damping:g}, input {type(scenario.inputs).__name__.lower()}"
    if c is not None:
        text += f", Kp = {c.kp:g}, Kd = {c.kd:g}, θ_ref = {c.theta_ref:g}, k_ff = {c.feedforward_stiffness:g}"
    return text


def theory(scenario):
    """{zeta, natural_frequency, theta_ss, overshoot, peak_time} of the (closed) loop; theta_ss is
    the model's final value (``final_value.model_final_value``)."""
    p, c = scenario.plant, scenario.controller
    zeta, wn = (p.damping_ratio, p.natural_frequency) if c is None else c.closed_loop(p)[:2]
    wd = wn * math.sqrt(1 - zeta ** 2) if zeta < 1 else 0.0
    return {"zeta": zeta, "natural_frequency": wn, "theta_ss": model_final_value(scenario)[0].value,
            "overshoot": float(theoretical_overshoot(zeta)),
            "peak_time": math.pi / wd if wd > 0 else None}


def run(out_dir, quick=False, progress=None):
    import matplotlib.pyplot as plt

    rows, per_case, runs = [], {}, {}
    for label, sc in scenarios():
        th = theory(sc)
        traj = simulate_scenario(sc)
        m6 = evaluate(sc, traj).as_dict()
        long_sc = replace(sc, duration=sc.duration + LONG_EXTRA)
        long_run = simulate_scenario(long_sc)
        m_long = evaluate(long_sc, long_run).as_dict()
        ref = sc.controller.theta_ref if sc.controller is not None else None
        theta_end = float(long_run.theta[-1])
        case = {
            "scenario": sc.name, "theory": th,
            "kp": sc.controller.kp if sc.controller else None,
            "kd": sc.controller.kd if sc.controller else None,
            "feedforward_stiffness": sc.controller.feedforward_stiffness if sc.controller else None,
            "final_value": m6["y_final"], "final_value_source": m6["final_value_source"],
            "overshoot": m6["overshoot"], "peak_time": m6["peak_time"], "rise_time": m6["rise_time"],
            "settled_within_window": m6["settled"], "settling_time_window": m6["settling_time"],
            "settling_time": m_long["settling_time"], "theta_final": theta_end,
            "steady_state_error": None if ref is None else ref - theta_end,
            "steady_state_error_theory": m6["steady_state_error"],
            "iae_window": m6["iae"], "effort_max": m6["effort_max"], "metrics_window": m6,
        }
        per_case[label] = case
        runs[label] = (sc, traj)
        settle = {"settled": m6["settled"], "settling_time": m6["settling_time"],
                  "needed": m_long["settling_time"], "window": sc.duration - scenario_step(sc)[0]}
        rows.append([label, th["zeta"], th["natural_frequency"], m6["overshoot"], th["overshoot"],
                     m6["peak_time"], th["peak_time"], settle, theta_end, m6["y_final"],
                     case["steady_state_error"], case["steady_state_error_theory"], m6["effort_max"]])

    pd_sc = runs["PD rejecting step"][0]
    half = replace(pd_sc, dt=pd_sc.dt / 2)
    os_half = evaluate(half, simulate_scenario(half)).overshoot
    sampled = {"dt": pd_sc.dt, "overshoot": per_case["PD rejecting step"]["overshoot"],
               "half_dt": half.dt, "overshoot_half_dt": os_half,
               "overshoot_theory": per_case["PD rejecting step"]["theory"]["overshoot"]}

    fig, axes = plt.subplots(2, 2, figsize=(12, 7.5), sharex=True)
    for col, labels in enumerate((("open-loop step", "PD rejecting step"),
                                  ("PD tracking θ_ref", "PD tracking θ_ref + feed-forward"))):
        for label in labels:
            sc, traj = runs[label]
            axes[0, col].plot(traj.t, traj.theta, lw=1.3, label=label)
            axes[1, col].step(traj.t, traj.moment, where="post", lw=1.1, label=label)
            axes[0, col].axhline(per_case[label]["theory"]["theta_ss"], ls="--", lw=0.7,
                                 color=axes[0, col].lines[-1].get_color())
        axes[0, col].set_ylabel("θ [rad]")
        axes[1, col].set_ylabel("u [N·m] (total moment)")
        axes[1, col].set_xlabel("t [s]")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    axes[0, 1].axhline(0.2, color="k", lw=0.8, label="θ_ref")
    axes[0, 0].set_title("Step moment U0 = 1 N·m at 2 s: open loop vs PD (Kp = 4, Kd = 1)")
    axes[0, 1].set_title("PD tracking θ_ref = 0.2 rad (dashed: theoretical θ_ss)")
    fig.tight_layout()
    figure = save_figure(fig, out_dir, "step_vs_pd")

    table = Table(
        "Open loop vs PD; overshoot/peak/settling in the study's 6 s window against the model's final value "
        f"θ_final (closed-loop DC gain); θ measured {LONG_EXTRA:g} s later and e_ss = θ_ref − that θ beside the "
        "model's θ_ref − θ_final. The PD overshoot exceeds the "
        f"continuous-time formula by {sampled['overshoot'] - sampled['overshoot_theory']:.3f} % points because the "
        f"command is computed from θ_n and held over the step (a Δt/2 delay): at Δt = {sampled['half_dt']:g} s the "
        f"excess is {sampled['overshoot_half_dt'] - sampled['overshoot_theory']:.3f}.",
        [("case", "{}"), ("ζ_cl", "{:.4f}"), ("ω_n,cl [rad/s]", "{:.4f}"), ("OS [%]", "{:.3f}"),
         ("OS theory [%]", "{:.3f}"), ("t_peak [s]", "{:.4f}"), ("π/ω_d [s]", "{:.4f}"),
         ("t_settle [s]", settling_cell), (f"θ(T + {LONG_EXTRA:g} s) [rad]", "{:.5f}"),
         ("θ_final (model) [rad]", "{:.5f}"), ("e_ss [rad]", "{:.5f}"), ("e_ss model [rad]", "{:.5f}"),
         ("max|u_ctrl| [N·m]", "{:.4f}")],
        rows)
    ol, pd = per_case["open-loop step"], per_case["PD rejecting step"]
    tr, ff = per_case["PD tracking θ_ref"], per_case["PD tracking θ_ref + feed-forward"]
    discrepancies = [
        Discrepancy("§4.5: the PD response matches how an overdamped system would act.",
                    f"ζ_cl = (c + Kd)/(2√(I(k + Kp))) = {pd['theory']['zeta']:.4f} < 1: the PD loop is underdamped; "
                    f"it overshoots by {pd['overshoot']:.2f} % (theory {pd['theory']['overshoot']:.2f} %).",
                    pd["theory"]["zeta"]),
        Discrepancy("§4.5: the PD-controlled response 'converges to equilibrium' (θ = 0 for u = −Kp θ − Kd q, eq. 9).",
                    f"PD without integral action leaves a steady-state error: under U0 = 1 N·m θ settles at "
                    f"{pd['theta_final']:.5f} rad = U0/(k + Kp), e_ss = {pd['steady_state_error']:.5f} rad; "
                    f"tracking θ_ref = 0.2 it leaves e_ss = {tr['steady_state_error']:.5f} rad "
                    f"(feed-forward k_ff = k removes it: {ff['steady_state_error']:.1e} rad).",
                    pd["steady_state_error"], "rad"),
        Discrepancy("§4.5 / figure 6: in the 6 s plot the PD response 'converges to equilibrium'.",
                    f"PD does settle faster than the open loop ({pd['settling_time']:.2f} s vs "
                    f"{ol['settling_time']:.2f} s after the step), but it is still outside the 2 % band at 6 s: "
                    f"the window leaves only 4 s after the step.",
                    pd["settling_time"], "s"),
    ]
    reading = [
        f"PD (ζ_cl = {pd['theory']['zeta']:.3f}, ω_n,cl = {pd['theory']['natural_frequency']:.3f} rad/s) cuts the "
        f"overshoot from {ol['overshoot']:.1f} % to {pd['overshoot']:.1f} % and settling from {ol['settling_time']:.1f} s "
        f"to {pd['settling_time']:.1f} s, and the deflection from {ol['theta_final']:.3f} to {pd['theta_final']:.3f} rad.",
        f"Tracking θ_ref = 0.2 rad plain PD stops at {tr['theta_final']:.4f} rad (Kp θ_ref/(k + Kp)); with "
        f"k_ff = k it reaches {ff['theta_final']:.4f} rad with the same ζ_cl and overshoot.",
    ]
    return StudyResult(NAME, TITLE, reading, [figure], [table], {"cases": per_case, "sampled_data": sampled},
                       {label: describe(sc) for label, sc in scenarios()},
                       discrepancies)
