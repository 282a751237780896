"""``pitch-sim identify LOG``: estimate I, c, k (and a moment bias) from a recorded θ, q, u series."""

import json
import math
from pathlib import Path

from ..base import outputs


def add_arguments(parser):
    parser.add_argument("log", help="recorded run: an MCAP log (.mcap) or a CSV with columns t,theta,q,moment "
                                    "(the engine's trajectory.csv: its theta_measured, q_measured, command "
                                    "columns, and series.csv's theta_ref, are ignored and named)")
    parser.add_argument("--namespace", default=None, metavar="NS",
                        help="the loop of this namespace in a log that holds several (e.g. /uav1)")
    parser.add_argument("--no-bias", action="store_true", help="fix the moment bias b at 0")
    parser.add_argument("--t-start", type=float, default=None, help="use samples from this time [s]")
    parser.add_argument("--t-end", type=float, default=None, help="use samples up to this time [s]")
    parser.add_argument("--true", default=None, metavar="I,c,k[,b]",
                        help="known parameters to compare with (e.g. 1,0.5,2)")
    parser.add_argument("--json", default=None, help="write the result as JSON to this file")
    parser.add_argument("--plot", default=None, help="write the fit figure to this path (without extension)")


def main(args):
    from ..analysis.identification import UNITS, fit_figure, identify
    from ..analysis.recorded_series import read_series
    from ..base.validation import ParameterError

    truth = None
    if args.true:
        try:
            values = [float(v) for v in args.true.split(",")]
        except ValueError:
            raise ParameterError("--true", args.true, "must be comma-separated numbers I,c,k[,b]") from None
        if len(values) not in (3, 4):
            raise ParameterError("--true", args.true, "must have 3 or 4 values: I,c,k[,b]")
        truth = dict(zip(("inertia", "damping", "stiffness", "bias"), values + [0.0] * (4 - len(values))))
        for name, value in truth.items():  # (the errors in % are against these: a NaN would be no comparison)
            if not math.isfinite(value) or (name == "inertia" and value <= 0):
                raise ParameterError("--true", args.true, f"{name} = {value:g} must be a finite number"
                                     + (" > 0" if name == "inertia" else ""))
    for option, path in (("--json", args.json), ("--plot", args.plot)):  # outputs checked before the fit
        if path and Path(path).is_dir():
            raise ParameterError(option, path, "is a folder; give a file name")
    for path in ([args.json] if args.json else []) + ([f"{args.plot}.png", f"{args.plot}.svg"] if args.plot else []):
        outputs.target(path)
    series = read_series(args.log, args.namespace)
    result = identify(series, fit_bias=not args.no_bias, t_start=args.t_start, t_end=args.t_end)
    print(f"log {args.log}: {result.samples} samples, Δt = {result.dt:g} s, "
          f"noise σ_θ = {result.noise['theta']:.3g} rad, σ_q = {result.noise['q']:.3g} rad/s")
    if series.note:
        print(f"  {series.note}")
    if result.fit["segments"] > 1 or result.fit["missing_samples"]:
        print(f"  the log misses {result.fit['missing_samples']} samples: fitted on {result.fit['segments']} runs "
              f"of consecutive samples, each from its own initial state ({result.fit['unused_samples']} "
              f"samples in runs too short to use)")
    misfit = result.misfit_note()
    if misfit:
        print(f"  {misfit}")
    head = f"{'parameter':<10} {'estimate':>12} {'std. error':>11} {'95 % interval':>27}  unit"
    if truth:
        head += f"  {'true':>9} {'error [%]':>9}"
    print(head)
    rows = ("inertia", "damping", "stiffness", "bias") if result.bias_fitted else ("inertia", "damping", "stiffness")
    for name in rows + ("theta0", "q0"):
        est, se = result.estimates[name], result.standard_errors[name]
        line = (f"{name:<10} {est:>12.6g} {se:>11.3g} [{est - 1.96 * se:>12.6g}, {est + 1.96 * se:>12.6g}]  "
                f"{UNITS[name]}")
        if truth and name in truth:
            err = f"{100.0 * (est - truth[name]) / truth[name]:>9.4f}" if truth[name] else f"{'n/a':>9}"
            line += f"  {truth[name]:>9.6g} {err}"
        print(line)
    d = result.derived()
    f = result.fit
    print(f"fitted plant: ζ = {d['damping_ratio']:.4g}, ω_n = {d['natural_frequency']:.4g} rad/s")
    print(f"free simulation of the fitted model vs the log: R²(θ) = {f['r2_theta']:.6f}, R²(q) = {f['r2_q']:.6f}, "
          f"NRMSE(θ) = {100 * f['nrmse_theta']:.3f} %, NRMSE(q) = {100 * f['nrmse_q']:.3f} % "
          f"(RMS residual {f['rms_residual_theta']:.3g} rad, {f['rms_residual_q']:.3g} rad/s; "
          f"weighted residual variance {f['weighted_residual_variance']:.3g}, 1 = noise level)")
    if args.json:
        data = {**result.as_dict(), "derived": d, "misfit_note": misfit}
        if truth:
            data["true"] = truth
        outputs.write_text(args.json, json.dumps(data, indent=2, default=float))
        print(f"wrote {args.json}")
    if args.plot:
        from ..analysis.plots import save

        outputs.folder(Path(args.plot).parent)
        for path in save(fit_figure(series, result), args.plot, formats=("png", "svg")):
            print(f"wrote {path}")
    return 0
