"""``pitch-sim sweep``: a scenario over grids and distributions of its parameters, on Dask."""

import time
from pathlib import Path


def add_arguments(parser):
    from ..sweep import space
    from ..sweep.spec import DEFAULT_OBJECTIVE, DEFAULT_SPEC

    parser.add_argument("scenario", nargs="?", default="pd",
                        help="scenario YAML (a path, or a name in config/); default: pd")
    axes = parser.add_argument_group("what varies", f"each flag takes {space.FORMS}; unset: the scenario's value")
    for name, (flag, node, _) in space.PARAMETERS.items():
        p = space.param(name)
        axes.add_argument(f"--{flag}", dest=f"axis:{name}", default=None, metavar="SWEEP",
                          help=f"{node} {p.name}" + (f" [{p.unit}]" if p.unit else ""))
    parser.add_argument("--duration", type=float, default=None, help="override the run length [s]")
    parser.add_argument("--samples", type=int, default=1000, help="Monte Carlo draws (with a distribution); default 1000")
    parser.add_argument("--seed", default=None, metavar="N",
                        help="the run's seed, as in pitch-sim simulate: every member's models' seed (plant seed) and "
                             "the seed of the Monte Carlo draws; --noise-seed sweeps the models' seed instead (then "
                             "--seed seeds the draws only); default: the scenario's seed, draws from 0")
    parser.add_argument("--spec", default=DEFAULT_SPEC,
                        help=f"conditions a member must meet, e.g. 'overshoot<=5,settling<=2' (default '{DEFAULT_SPEC}'; "
                             "stable and settled are always required)")
    parser.add_argument("--objective", default=DEFAULT_OBJECTIVE,
                        help=f"metric the best member minimises among those meeting the spec (default {DEFAULT_OBJECTIVE})")
    parser.add_argument("--scheduler", default="threads",
                        help="Dask scheduler: threads (default), sync (one thread), or tcp://host:port of a dask.distributed scheduler")
    parser.add_argument("--workers", type=int, default=None, help="threads for the threaded scheduler (default: all cores)")
    parser.add_argument("--out", default=None, help="output folder (default: out/sweep_<scenario>)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")


def scaled(value):
    """A count or rate with three significant digits and its SI prefix (k, M, G): '72 k', '38.3 k',
    '223 M' — a small sweep is not '0 M traj-steps/s'."""
    for factor, prefix in ((1e9, " G"), (1e6, " M"), (1e3, " k")):
        if value >= factor:
            return f"{value / factor:.3g}{prefix}"
    return f"{value:.3g}"


def main(args):
    import math

    import numpy as np

    from ..base import budget, outputs
    from ..base.resources import config_path
    from ..base.validation import ParameterError
    from ..core import parameters
    from ..core.scenario import Scenario
    from ..sweep import report, space
    from ..sweep.run import recheck, run_sweep
    from ..sweep.spec import best, meets, metric_name, parse_spec, summary

    scenario = Scenario.from_yaml(config_path(args.scenario))
    if args.duration is not None:
        # the plant table's range, as simulate and run check it: the steps (duration / dt) stay a
        # finite count (at most 1e9 s / 1e-7 s = 1e16) for the cost check below
        rule = next(p for p in parameters.PLANT if p.name == "duration")
        if not rule.low <= args.duration <= rule.high:
            raise ParameterError("duration", args.duration, f"must be in {rule.range_text()} {rule.unit}")
        scenario.duration = args.duration
    given = {name: getattr(args, f"axis:{name}") for name in space.PARAMETERS}
    axes = [space.parse_axis(name, text) for name, text in given.items() if text is not None]
    axes, seed = space.run_seed(axes, args.seed)
    conditions = parse_spec(args.spec)
    objective = metric_name(args.objective, "--objective")
    out = outputs.folder(Path(args.out) if args.out else Path("out") / f"sweep_{scenario.name}")
    members = space.count(axes, args.samples)
    budget.check_memory("members", members, members * budget.SWEEP_MEMBER, f"a sweep of {members:,} members")
    budget.check_disk("members", members, out, members * budget.CSV_ROW * 3, f"a sweep of {members:,} members")
    # (a constant --dt too: every member runs at it)
    dts = next((np.asarray(a.values, float) for a in axes if a.name == "dt" and not a.distribution),
               np.array([scenario.dt]))
    dt_range = space.param("dt")
    dts = dts[(dts >= dt_range.low) & (dts <= dt_range.high)]  # (the others: the range's own one-line refusal)
    if dts.size and scenario.duration > 0 and math.isfinite(scenario.duration):  # (else the run refuses it)
        steps = scenario.duration / dts
        most = float(np.max(steps))
        count = f"{most:,.0f}" if most < 1e12 else f"{most:.3g}"
        budget.check_memory("duration", scenario.duration, float(np.sum(steps + 1)) * budget.SWEEP_STEP,
                            f"a time grid of up to {count} steps (duration / dt) for each of {dts.size} dt value(s)")
    start = time.perf_counter()
    sweep = run_sweep(scenario, axes, samples=args.samples, seed=seed, scheduler=args.scheduler,
                      workers=args.workers, progress=True)
    ok = meets(sweep.results, conditions)
    winner = best(sweep.results, ok, objective)
    info = summary(sweep.results, ok)
    shape = " × ".join(f"{a.name} {len(a.values)}" for a in sweep.grid)
    if sweep.random:
        shape = (shape + " × " if shape else "") + f"{sweep.samples} draws of " + ", ".join(
            f"{a.name}~{a.describe()}" for a in sweep.random)
    steps = ", ".join(f"{n} steps at dt = {dt:g} s" for dt, n in sweep.steps.items())
    print(f"sweep {scenario.name}: {sweep.size} members ({shape or 'one member'}), {steps}; "
          f"spec: {args.spec or 'none'} (and stable, settled)")
    print(f"{scaled(sweep.traj_steps)} traj-steps with metrics in {sweep.seconds:.3g} s = "
          f"{scaled(sweep.traj_steps / sweep.seconds) if sweep.seconds > 0 else 'n/a'} traj-steps/s ({args.scheduler})")
    print(_percentile_table(info))
    print(f"stable {info['stable']}/{info['members']}, settled {info['settled']}, meet the spec "
          f"{info['meet_spec']} ({100 * info['fraction_meeting_spec']:.1f} %)")
    if winner is None:
        print("best: no member meets the spec")
    else:
        print(_describe_best(sweep, winner, objective))
        check = recheck(sweep, winner)
        print(f"best member re-run as pitch-sim simulate does (engine.simulate, evaluate): max |Δ metric| = {check:.1e}")
    info.update(scenario=scenario.name, spec=args.spec, objective=objective, seconds=sweep.seconds,
                traj_steps=sweep.traj_steps, scheduler=str(args.scheduler), shape=list(sweep.shape),
                axes={a.name: a.describe() for a in axes}, samples=sweep.samples, seed=sweep.seed,
                best=None if winner is None else _member_record(sweep, winner))
    # one set (base.outputs.batch): a full disk half-way leaves the earlier sweep's files, not a mix
    # (the tables are written in C++ threads while the figures are drawn)
    with outputs.batch(out, ("members.csv", "members.parquet", "summary.json")):
        tables = outputs.in_background(report.write_tables, sweep, ok, out)
        try:
            figures = [] if args.no_plots else report.figures(sweep, ok, winner, out, conditions)
        finally:
            written, notes = tables.result()
        written.append(report.write_summary(out / "summary.json", info))
        written += figures
    for note in notes:
        print(f"note: {note}")
    for path in written:
        print(f"wrote {path}")
    print(f"total {time.perf_counter() - start:.2f} s")
    return 0


def _percentile_table(info):
    from ..sweep.spec import PERCENTILES, SUMMARY_METRICS

    rows = [["metric"] + [f"p{p}" for p in PERCENTILES] + ["members with a value"]]
    for name, label in SUMMARY_METRICS:
        stats = info["percentiles"][name]
        rows.append([label] + [f"{stats[f'p{p}']:.4g}" if stats["n"] else "n/a" for p in PERCENTILES] + [str(stats["n"])])
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths)))
                     for r in rows)


def _member_record(sweep, index):
    from ..sweep.report import METRIC_COLUMNS

    record = {"member": index, "parameters": {k: float(v[index]) for k, v in sweep.members.items()},
              "final_value_source": str(sweep.results["final_value_source"][index]),
              "final_value_case": str(sweep.results["final_value_case"][index])}
    record["metrics"] = {k: sweep.results[k][index].item() for k in METRIC_COLUMNS}
    return record


def _describe_best(sweep, index, objective):
    swept = [a.name for a in sweep.grid + sweep.random]
    params = " ".join(f"{name}={sweep.members[name][index]:.6g}" for name in swept)
    r = sweep.results
    return (f"best (min {objective}): {params}: overshoot {r['overshoot'][index]:.3f} %, settling "
            f"{r['settling_time'][index]:.4f} s, peak moment {r['effort_max'][index]:.4g} N·m, "
            f"final value {r['y_final'][index]:.6g} rad ({r['final_value_source'][index]}, "
            f"{r['final_value_case'][index]})")
