"""``pitch-sim analyze``: metrics, series CSV and figures from recorded MCAP logs (no ROS needed)."""

import json
import re
from pathlib import Path

from ..base import outputs

#: ``LOG@NS``: a log and the namespace of the loop in it (``both.mcap@/uav1``, ``both.mcap@uav2``).
_AT_NAMESPACE = re.compile(r"(?P<path>.+)@(?P<ns>/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*/?|/)")


def log_and_namespace(text, namespace=None):
    """(path, namespace, name) of a LOG or LOG@NS argument: ``@NS`` chooses the loop of that
    file (over ``namespace``, the --namespace of every file) and names the run after both
    (``both_uav1``; None: the log's stem); a file whose own name ends like that is the file."""
    match = _AT_NAMESPACE.fullmatch(str(text))
    if match is None or Path(text).exists():
        return str(text), namespace, None
    from ..logs.loops import normalize

    ns = normalize(match["ns"])
    return match["path"], ns, Path(match["path"]).stem + ("" if ns == "/" else "_" + ns.strip("/").replace("/", "_"))


def add_arguments(parser):
    parser.add_argument("logs", nargs="*", metavar="LOG.mcap", help="recorded log(s) to analyze; LOG.mcap@NS: "
                        "only the loop of namespace NS in it")
    parser.add_argument("--compare", nargs=2, metavar=("A.mcap", "B.mcap"), default=None,
                        help="overlay two runs and tabulate the metric differences (B − A); A.mcap@NS, "
                             "B.mcap@NS choose the loop of each (two loops of one log: both.mcap@/uav1 "
                             "both.mcap@/uav2)")
    parser.add_argument("--scenario", default=None,
                        help="scenario YAML (path or config name) to use instead of the one recorded in the log")
    parser.add_argument("--t-step", dest="t_step", type=float, default=None,
                        help="step instant [s] (default: from the scenario, else the first reference "
                             "or moment change)")
    parser.add_argument("--namespace", default=None, metavar="NS",
                        help="the loop of this namespace (e.g. /uav1) in every log without its own @NS; "
                             "default: every loop in the log, each in its own row and folder")
    parser.add_argument("--out", default=None, help="output folder (default: out/<log name>)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")


def _report(run):
    from ..analysis import recorded_run

    counts = ", ".join(f"{k}: {v}" for k, v in sorted(run.counts.items()))
    note = recorded_run.salvage_note(run)
    if note:
        print(f"{run.path}: {note}; recovered {run.messages} messages ({counts})")
    else:
        print(f"{run.path}: {run.messages} messages ({counts})")
    source = (f"scenario {run.scenario.name} ({run.scenario_source})" if run.scenario is not None
              else "no scenario (step found from the data)")
    where = "" if run.namespace == "/" else f"loop {run.namespace}: "
    print(f"  {where}{run.t.size} states, t = {run.t[0]:g} … {run.t[-1]:g} s, step at {run.t_step:g} s, {source}")
    for line in run.notes:
        print(f"  {line}")
    recording = run.recording
    if recording and recording["report"].get("missing"):
        print(f"  the recorder missed {recording['report']['missing']} message(s):")
        for line in recording["lines"]:
            print(f"    {line}")


def main(args):
    from ..analysis import recorded_run
    from ..analysis.tables import metrics_table
    from ..base.validation import LogError, ParameterError, finite

    if args.t_step is not None:
        finite("t_step", args.t_step)  # (--t-step nan: one line before any log is read)
    scenario = None
    if args.scenario:
        from ..base.resources import config_path
        from ..core.scenario import Scenario
        scenario = Scenario.from_yaml(config_path(args.scenario))
    paths = list(args.compare) if args.compare else args.logs
    if not paths:
        raise ParameterError("LOG.mcap", "", "give at least one log (or --compare A.mcap B.mcap)")
    chosen = [log_and_namespace(p, args.namespace) for p in paths]
    if args.compare:
        runs = [recorded_run.load_run(p, scenario=scenario, t_step=args.t_step, namespace=ns, name=name)
                for p, ns, name in chosen]
    else:
        runs = [run for p, ns, name in chosen for run in recorded_run.load_runs(
            p, scenario=scenario, t_step=args.t_step, namespace=ns, name=name)]
    for run in runs:  # a step the user gives must be one of the data (a run's own may not be: not_applicable)
        if args.t_step is not None and not run.t[0] <= args.t_step <= run.t[-1]:
            raise ParameterError("--t-step", args.t_step, f"must lie within the data of {run.name}, "
                                 f"[{run.t[0]:g}, {run.t[-1]:g}] s")
    labels = []
    for run in runs:
        label = run.name
        while label in labels:
            label += "'"
        labels.append(label)
    results = {}
    for label, run in zip(labels, runs):
        _report(run)
        try:
            results[label] = recorded_run.run_metrics(run)
        except ParameterError as exc:  # e.g. a salvaged log that holds no step
            note = recorded_run.salvage_note(run)
            raise LogError(f"{run.path}: no step metrics from its states ({exc})"
                           + (f"; {note}" if note else "")) from None
    rows = {label: m.as_dict() for label, m in results.items()}
    if args.compare:
        a, b = labels
        rows[f"{b} − {a}"] = differences(rows[a], rows[b])
    print(metrics_table(rows))
    base = Path(args.out) if args.out else Path("out") / ("compare_" + "_vs_".join(labels) if args.compare
                                                         else runs[0].name)
    written = []
    for label, run in zip(labels, runs):
        folder = base / label if len(runs) > 1 else base
        written += write_run_outputs(run, results[label], folder, plots=not args.no_plots)
    if args.compare:
        a, b = labels
        outputs.folder(base)
        outputs.write_text(base / "compare.json", json.dumps(
            {"a": a, "b": b, "metrics": {a: rows[a], b: rows[b]}, "difference_b_minus_a": rows[f"{b} − {a}"]},
            indent=2, default=float))
        written.append(base / "compare.json")
        if not args.no_plots:
            from ..analysis import plots as figures
            written += figures.save(figures.compare_figure(dict(zip(labels, runs))), base / "compare_response")
            sl = {label: figures.plot_slice(r.t.size) for label, r in zip(labels, runs)}
            written += figures.save(figures.phase_figure({l: (r.theta[sl[l]], r.q[sl[l]]) for l, r in zip(labels, runs)}),
                                    base / "compare_phase")
    for path in written:
        print(f"wrote {path}")
    return 0


def write_run_outputs(run, metrics, out, plots=True):
    """metrics.json, series.csv and (optionally) response.png / phase.png into ``out``."""
    from ..analysis import recorded_run

    out = Path(out)
    outputs.folder(out)
    with outputs.batch(out, ("metrics.json", "series.csv", "response.png", "phase.png")):  # (one set)
        outputs.write_text(out / "metrics.json", json.dumps(recorded_run.summary(run, metrics), indent=2,
                                                            default=float))
        run.write_csv(out / "series.csv")
        written = [out / "metrics.json", out / "series.csv"]
        if plots:
            from ..analysis import plots as figures
            sl = figures.plot_slice(run.t.size)
            fig = figures.response_figure(run.t[sl], run.theta[sl], run.q[sl], run.moment[sl], metrics.as_dict(),
                                          run.t_step, title=f"{run.name} (recorded)")
            written += figures.save(fig, out / "response")
            fig = figures.phase_figure({run.name: (run.theta[sl], run.q[sl])})
            written += figures.save(fig, out / "phase")
    return written


def differences(a, b):
    """{metric: b − a} for the numeric metrics both have (None where either is missing)."""
    out = {}
    for key, va in a.items():
        vb = b.get(key)
        if isinstance(va, bool) or isinstance(vb, bool):
            continue
        if isinstance(va, (int, float)) and isinstance(vb, (int, float)):
            out[key] = float(vb) - float(va)
        elif key in b:
            out[key] = None
    return out
