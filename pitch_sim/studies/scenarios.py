"""Study 8 — the shipped scenarios (config/*.yaml) and the metrics every command reports for them.

Each file runs through the offline engine and ``evaluation.evaluate``, which is what
``pitch-sim simulate`` prints, what ``pitch-sim run`` prints for the run through the nodes
(identical states) and what ``pitch-sim analyze`` gives for its log. Every metric is judged
against the final value of ``final_value`` (model → estimated → last sample); the table
names it and its source.
"""

from ..base.resources import shipped_scenarios
from ..core.scenario import Scenario
from ..response.evaluation import evaluate, scenario_step
from ..sim.engine import simulate_scenario
from .common import StudyResult, Table

NAME = "scenarios"
TITLE = "Shipped scenarios: the metrics every command reports"


def loop_text(scenario):
    """'open loop', 'external controller' or 'PD Kp = …, Kd = …[, Ki = …], θ_ref = …'."""
    c = scenario.controller
    if c is None:
        return "external controller" if scenario.external_controller else "open loop"
    text = f"PD Kp = {c.kp:g}, Kd = {c.kd:g}" + (f", Ki = {c.ki:g}" if c.ki else "")
    return text + f", θ_ref = {c.theta_ref:g}"


def run(out_dir, quick=False, progress=None):
    rows, cases = [], {}
    files = shipped_scenarios()
    for n, (name, path) in enumerate(files.items(), 1):
        sc = Scenario.from_yaml(path)
        m = evaluate(sc, simulate_scenario(sc)).as_dict()
        window = sc.duration - scenario_step(sc)[0]
        cases[name] = {"file": path.name, "loop": loop_text(sc), "input": type(sc.inputs).__name__.lower(),
                       "window": window, "metrics": m}
        settle = m["settling_time"] if m["settled"] else f"not settled within {window:g} s"
        rows.append([name, cases[name]["loop"], cases[name]["input"], m["y_final"],
                     m["final_value_source"], m["overshoot"], m["peak_time"], settle,
                     m["steady_state_error"]])
        if progress:
            progress(n, len(files))
    table = Table(
        "Every shipped scenario as simulate, run and analyze report it: θ_final and where it comes from, "
        "overshoot, peak time and 2 % settling (times from the step) within the file's window.",
        [("scenario", "{}"), ("loop", "{}"), ("input", "{}"), ("θ_final [rad]", "{:.6g}"),
         ("θ_final from", "{}"), ("OS [%]", "{:.3f}"), ("t_peak [s]", "{:.4f}"), ("t_settle [s]", "{:.4f}"),
         ("e_ss [rad]", "{:.5g}")],
        rows)
    sources = [c["metrics"]["final_value_source"] for c in cases.values()]
    unsettled = [k for k, c in cases.items() if not c["metrics"]["settled"]]
    reading = [
        f"{sources.count('model')} of {len(sources)} shipped scenarios have a model final value "
        f"(closed-loop DC gain of a stable loop); the metrics of all are judged against it.",
        f"{len(unsettled)} of {len(cases)} are not settled within their window: {', '.join(unsettled)}.",
    ]
    return StudyResult(NAME, TITLE, reading, [], [table], {"cases": cases},
                       {"scenarios": [c["file"] for c in cases.values()]})
