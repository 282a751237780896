"""``pitch-sim simulate``: run a scenario offline and write trajectory.csv, metrics.json, figures."""

import json
from pathlib import Path

from ..base import outputs
from ..base.validation import ParameterError
from ..core import flight

#: Command-line overrides: flag -> (node, parameter).
OVERRIDES = {
    "inertia": ("plant", "inertia"), "damping": ("plant", "damping"),
    "stiffness": ("plant", "stiffness"), "dt": ("plant", "dt"), "duration": ("plant", "duration"),
    "theta0": ("plant", "theta0"), "q0": ("plant", "q0"), "input": ("plant", "input.type"),
    "input_time": ("plant", "input.time"), "input_magnitude": ("plant", "input.magnitude"),
    "kp": ("controller", "kp"), "kd": ("controller", "kd"), "theta_ref": ("controller", "theta_ref"),
    "moment_limit": ("controller", "moment_limit"),
    "feedforward_stiffness": ("controller", "feedforward_stiffness"), "ki": ("controller", "ki"),
}
#: The flight-like loop's plant parameters by the same rule (sensor.q_noise -> --sensor-q-noise).
OVERRIDES.update({name.replace(".", "_"): ("plant", name) for name in flight.NAMES})


def add_scenario_arguments(parser):
    """Scenario file plus per-parameter overrides (shared with ``pitch-sim run``)."""
    parser.add_argument("scenario", nargs="?", default="pd",
                        help="scenario YAML (a path, or a name in config/: pd, step_c0.5, ...); default: pd")
    from ..core import parameters

    tables = {"plant": {p.name: p for p in parameters.PLANT},
              "controller": {p.name: p for p in parameters.CONTROLLER}}
    for flag, (node, name) in OVERRIDES.items():
        param = tables[node][name]
        # numbers are taken as text and converted by ``scenario_params``: a bad one is the one-line
        # refusal naming the flag, not argparse's usage block
        parser.add_argument(f"--{flag.replace('_', '-')}", dest=flag, default=None,
                            metavar="TYPE" if flag == "input" else "VALUE",
                            help=f"override {node} {name}: {param.describe()}")
    allow = tables["plant"]["allow_unstable"]
    parser.add_argument("--allow-unstable", dest="allow_unstable", action="store_true", default=None,
                        help=f"override plant allow_unstable with true: {allow.describe()}")
    parser.add_argument("--open-loop", action="store_true", help="drop the controller section")
    from ..base.validation import option_setting
    parser.set_defaults(_setting=option_setting)  # (advice in messages names these options: cli.main)


def flag_value(flag, node, name, text):
    """The value of override ``--flag`` (text from the command line) as its parameter's type: an
    integer parameter takes a whole number, a real one any number (the tables then check the
    range); anything else is a ParameterError naming the flag, one line like every bad value."""
    from ..core import parameters

    if flag == "input" or not isinstance(text, str):
        return text
    param = {p.name: p for p in (parameters.PLANT if node == "plant" else parameters.CONTROLLER)}[name]
    option = "--" + flag.replace("_", "-")
    if isinstance(param.default, int) and not isinstance(param.default, bool):
        try:
            return int(text)
        except ValueError:
            unit = f" of {param.unit}" if param.unit else ""
            raise ParameterError(option, text, f"must be a whole number{unit}") from None
    try:
        return float(text)
    except ValueError:
        raise ParameterError(option, text, "must be a number (e.g. 0.5 or 1e-3)") from None


def scenario_params(args):
    """(path, plant values, controller values or None): the scenario file plus the overrides."""
    from ..base.resources import config_path
    from ..core.scenario import load_params

    path = config_path(args.scenario)
    plant_values, controller_values = load_params(path)
    if args.open_loop:
        controller_values = None
        plant_values["command_publishers"] = 0
    for flag, (node, name) in OVERRIDES.items():
        value = getattr(args, flag)
        if value is None:
            continue
        value = flag_value(flag, node, name, value)
        if node == "plant":
            plant_values[name] = value
        else:
            controller_values = {**(controller_values or {}), name: value}
    if args.allow_unstable:
        plant_values["allow_unstable"] = True
    return path, plant_values, controller_values


def load_scenario(args):
    """Scenario from ``args.scenario`` with the command-line overrides applied."""
    from ..core.scenario import Scenario

    path, plant_values, controller_values = scenario_params(args)
    scenario = Scenario.from_params(plant_values, controller_values, name=Path(path).stem)
    if scenario.external_controller:
        raise ParameterError("scenario", str(path), "has no pd_controller section but its plant waits for "
                             f"command_publishers={plant_values.get('command_publishers', 1)}: an external "
                             "controller closes that loop, which pitch-sim cannot run (add a pd_controller "
                             "section, set command_publishers: 0 for open loop, or use --open-loop)")
    return scenario


def add_arguments(parser):
    add_scenario_arguments(parser)
    parser.add_argument("--out", default=None, help="output folder (default: out/<scenario>)")
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")


def check_cost(scenario, out, what="the run"):
    """Refuse, before anything is allocated, a run whose trajectory does not fit the memory
    budget or whose trajectory.csv does not fit the disk (``base.budget``)."""
    from ..base import budget

    steps = scenario.steps + 1
    what = f"{what} of {steps:,} steps (duration {scenario.duration:g} s / dt {scenario.dt:g} s)"
    budget.check_memory("duration", scenario.duration, steps * budget.SIMULATE_STEP, what)
    budget.check_disk("duration", scenario.duration, out, steps * budget.CSV_ROW, what)


def write_outputs(scenario, trajectory, metrics, out, plots=True, label="offline"):
    """Write trajectory.csv, metrics.json and (optionally) response/phase PNGs into ``out``
    (matplotlib is imported only for them)."""

    outputs.folder(out)
    with outputs.batch(out, OUTPUTS):  # (one set: a full disk half-way leaves the earlier run's)
        return _write_outputs(scenario, trajectory, metrics, out, plots, label)


#: The files ``write_outputs`` may write (one set, ``base.outputs.batch``).
OUTPUTS = ("trajectory.csv", "metrics.json", "response.png", "phase.png")


def _write_outputs(scenario, trajectory, metrics, out, plots, label):
    trajectory.write_csv(out / "trajectory.csv")
    summary = {"scenario": scenario.name, "source": label, "metrics": metrics.as_dict(),
               "plant": {"inertia": scenario.plant.inertia, "damping": scenario.plant.damping,
                         "stiffness": scenario.plant.stiffness,
                         "damping_ratio": scenario.plant.damping_ratio,
                         "regime": scenario.plant.regime()},
               "parameters": {"plant": scenario.plant_params(), "controller": scenario.controller_params()}}
    outputs.write_text(out / "metrics.json", json.dumps(summary, indent=2, default=float))
    written = [out / "trajectory.csv", out / "metrics.json"]
    if plots:
        from ..analysis import plots as figures
        from ..response.evaluation import scenario_step

        t_step, _ = scenario_step(scenario)
        fig = figures.response_figure(trajectory.t, trajectory.theta, trajectory.q, trajectory.moment,
                                      metrics.as_dict(), t_step, title=f"{scenario.name} ({label})")
        written += figures.save(fig, out / "response")
        fig = figures.phase_figure({scenario.name: (trajectory.theta, trajectory.q)})
        written += figures.save(fig, out / "phase")
    return written


def main(args):
    from ..analysis.tables import metrics_table
    from ..core.integrator import check_dt
    from ..response.evaluation import evaluate
    from ..sim.engine import simulate_scenario

    scenario = load_scenario(args)
    c = scenario.controller
    limit = check_dt(scenario.plant, scenario.dt, c.kp if c else 0.0, c.kd if c else 0.0)
    out = outputs.folder(Path(args.out) if args.out else Path("out") / scenario.name)
    check_cost(scenario, out)
    trajectory = simulate_scenario(scenario)
    metrics = evaluate(scenario, trajectory)
    p = scenario.plant
    print(f"scenario {scenario.name}: I={p.inertia:g} kg·m², c={p.damping:g} N·m·s/rad, "
          f"k={p.stiffness:g} N·m/rad, ζ={p.damping_ratio:.4g} ({p.regime()}), "
          f"dt={scenario.dt:g} s (RK4 stable up to {limit:.4g} s), T={scenario.duration:g} s, "
          f"{'PD Kp=%g Kd=%g' % (c.kp, c.kd) if c else 'open loop'}")
    print(metrics_table({scenario.name: metrics.as_dict()}))
    for path in write_outputs(scenario, trajectory, metrics, out, plots=not args.no_plots):
        print(f"wrote {path}")
    return 0
