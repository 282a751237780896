"""Run a sweep: members from a scenario and its axes, final values, kernel blocks, results.

The members are split into independent blocks per time grid — ``block_members`` each, or by
default at most ``BLOCK`` with a block count that is a multiple of the local threads, so
that they finish together — run where ``scheduler`` says (``sweep.scheduler``). Results do not depend on the scheduler or
the block size: each member's numbers come from its own loop.
"""

import dataclasses
import math
import os
import time

import numpy as np

from ..base.validation import ParameterError
from ..core.closed_loop import STABILITY_MARGIN
from ..core.inputs import Zero
from ..core.integrator import rk4_coefficients
from ..response.evaluation import scenario_step
from ..response import final_value
from ..response.final_value import MODEL_CASES, SATURATED
from ..response.metrics import ZERO_STEP_RTOL, step_window
from ..core import flight
from . import flight_kernel, kernel, space
from .scheduler import compute_blocks

#: Largest default block [members]: a few MB of parameters and results per task.
BLOCK = 2048
METRIC_OPTIONS = {"settling_band": 0.02, "rise_limits": (0.1, 0.9), "settle_hold": 0.1}


@dataclasses.dataclass
class SweepResult:
    """Members {name: (M,)} and results {field: (M,)}; ``shape`` is the members' grid shape."""

    scenario: object
    members: dict
    results: dict
    shape: tuple
    grid: list
    random: list
    samples: int
    seed: int
    steps: dict
    seconds: float

    @property
    def size(self):
        return self.results["overshoot"].size

    @property
    def traj_steps(self):
        """Σ over members of their RK4 steps."""
        return int(sum(self.steps[dt] * int(np.count_nonzero(self.members["dt"] == dt)) for dt in self.steps))


def base_values(scenario):
    """{name: value} of every sweepable parameter in a scenario (open loop: zero gains)."""
    p, c = scenario.plant, scenario.controller
    values = {"inertia": p.inertia, "damping": p.damping, "stiffness": p.stiffness, "dt": scenario.dt,
              "theta0": scenario.theta0, "q0": scenario.q0,
              "magnitude": getattr(scenario.inputs, "magnitude", 0.0)}
    names = ("kp", "kd", "ki", "theta_ref", "feedforward_stiffness", "moment_limit", "integral_limit")
    if c is None:
        values.update(dict.fromkeys(names, 0.0), moment_limit=math.inf, integral_limit=math.inf)
    else:
        values.update({n: getattr(c, n) for n in names})
    values.update({**flight.defaults(), **scenario.flight})
    return values


def _check(scenario, axes, members):
    if scenario.inputs.final_moment() is None:
        raise ParameterError("input.type", type(scenario.inputs).__name__.lower(),
                             "a sweep needs an input that ends constant, so that each member has a model "
                             "final value (final_value rule)")
    if scenario.external_controller:
        raise ParameterError("scenario", scenario.name, "is closed by an external controller; a sweep needs "
                             "the pd_controller law (or open loop)")
    names = {a.name for a in axes}
    if scenario.controller is None:
        gains = sorted(n for n in names if space.PARAMETERS[n][1] == "controller")
        if gains:
            raise ParameterError("--" + space.PARAMETERS[gains[0]][0], "given",
                                 f"scenario {scenario.name} is open loop (no pd_controller section)")
    if "magnitude" in names and isinstance(scenario.inputs, Zero):
        raise ParameterError("--input-magnitude", "given", f"scenario {scenario.name} has no input profile")
    if not scenario.plant.allow_unstable:
        for name in ("damping", "stiffness"):
            if (members[name] < 0).any():
                raise ParameterError("--" + name, float(members[name][np.argmax(members[name] < 0)]),
                                     "must be >= 0 (the scenario does not set allow_unstable)")


def final_values(scenario, members, unit_final_moment):
    """``final_value.model_equilibrium`` of every member (the model branch of the final-value
    rule, the one every command uses: the gyro bias inside the law, stability with the delays and
    the lag); the input's final moment is magnitude × the unit profile's."""
    flight = final_value.flight_arguments(members) if scenario.controller is not None else {}
    return final_value.model_equilibrium(
        members["inertia"], members["damping"], members["stiffness"], members["dt"], members["kp"],
        members["kd"], members["ki"], members["theta_ref"], members["feedforward_stiffness"],
        members["moment_limit"], members["integral_limit"], members["magnitude"] * unit_final_moment,
        scenario.control_period, **flight)


def pack(members, index, controlled, y_final, target, y_initial=None):
    """The kernel's parameter array (kernel.PARAMS rows) for the members at ``index``;
    ``y_initial`` (per member, at ``index``) replaces the interpolated one."""
    m = {k: v[index] for k, v in members.items()}
    par = np.empty((len(kernel.PARAMS), index.size))
    coefficients = rk4_coefficients(m["inertia"], m["damping"], m["stiffness"], m["dt"])
    for row, values in zip(kernel.PARAMS[:6], coefficients):
        par[kernel.P[row]] = values
    for row in ("kp", "kd", "theta_ref", "ki", "moment_limit", "magnitude", "theta0", "q0"):
        par[kernel.P[row]] = m[row]
    par[kernel.P["feedforward_moment"]] = m["feedforward_stiffness"] * m["theta_ref"]
    with np.errstate(divide="ignore", invalid="ignore"):
        par[kernel.P["integral_bound"]] = np.where(m["ki"] != 0.0, m["integral_limit"] / m["ki"], np.inf)
    par[kernel.P["effort_input"]] = 0.0 if controlled else m["magnitude"]
    par[kernel.P["y_final"]] = y_final[index]
    par[kernel.P["target"]] = target[index]
    par[kernel.P["y_initial"]] = np.nan if y_initial is None else y_initial
    return par


def run_sweep(scenario, axes=(), samples=1, seed=0, scheduler="threads", workers=None,
              block_members=None, progress=False):
    """Every member's metrics (``SweepResult``); see the module doc for the scheduler."""
    loading = kernel.load_in_background()
    members, shape, grid, random = space.build(axes, base_values(scenario), samples, seed)
    _check(scenario, axes, members)
    controlled = scenario.controller is not None
    unit = Zero() if isinstance(scenario.inputs, Zero) else dataclasses.replace(scenario.inputs, magnitude=1.0)
    t_step, _ = scenario_step(scenario)
    dts = np.unique(members["dt"])
    grids = {}
    for dt in dts:
        n = dataclasses.replace(scenario, dt=float(dt)).steps
        t = np.arange(n + 1) * float(dt)
        if not t[0] <= t_step < t[-1]:
            raise ParameterError("input.time", t_step, f"must lie in the run [0, {t[-1]:g}) s")
        grids[float(dt)] = (n, t, np.asarray(unit(t), dtype=float))
    model = final_values(scenario, members, unit.final_moment())
    y_final = model["value"]
    target = members["theta_ref"] if controlled else y_final
    grid_args = {}
    for dt, (n, t, shape_in) in grids.items():
        first, j, w_j = step_window(t, t_step)
        grid_args[dt] = (t, shape_in, dt, scenario.control_period, first, j, w_j, t_step,
                         METRIC_OPTIONS["settling_band"], *METRIC_OPTIONS["rise_limits"],
                         METRIC_OPTIONS["settle_hold"], ZERO_STEP_RTOL)
    loading.join()
    kernel.compile_now()          # loaded (or compiled) by now, so that ``seconds`` is the sweep's
    start = time.perf_counter()
    everyone = np.arange(members["dt"].size)
    results = _run(members, everyone, grid_args, controlled, y_final, target, None, block_members, scheduler,
                   workers, progress)
    no_step = (results["zero_step"] == 1.0) & np.isfinite(y_final)
    if no_step.any():
        _judge_no_step(results, np.flatnonzero(no_step), members, grid_args, controlled, y_final, target,
                       block_members, scheduler, workers)
    seconds = time.perf_counter() - start
    results["settled"] = results["settled"] == 1.0
    results["step"] = (results["zero_step"] == 0.0) & np.isfinite(y_final)
    del results["zero_step"], results["window_max"], results["window_min"]
    results["steady_state_error"] = (members["theta_ref"] - y_final) if controlled else np.full_like(y_final, np.nan)
    window = scenario.duration - t_step  # RMS over the window of the error integrals and the effort sums
    results["rms_error"] = np.sqrt(results["ise"] / window)
    results["rms_moment"] = np.sqrt(results["effort_sq"] / window)
    results["stable"] = model["rho"] <= 1.0 - STABILITY_MARGIN
    results["final_value_source"] = np.where(np.isfinite(y_final), "model", "none").astype(object)
    results["final_value_case"] = np.asarray(MODEL_CASES, dtype=object)[model["case"]]
    results["saturated_equilibrium"] = model["case"] == SATURATED
    return SweepResult(scenario, members, results, shape, grid, random, samples if random else 1, seed,
                       {dt: g[0] for dt, g in grids.items()}, seconds)


def _run(members, index, grid_args, controlled, y_final, target, y_initial, block_members, scheduler, workers,
         progress):
    """Kernel results {field: (len(index),)} of the members at ``index``, in blocks per Δt."""
    blocks = []
    models = flight_on(members)
    for dt, args in grid_args.items():
        mine = np.flatnonzero(members["dt"][index] == dt)
        size = block_members or _block_size(mine.size, scheduler, workers)
        for lo in range(0, mine.size, size):
            sub = mine[lo:lo + size]
            models_of = flight_kernel.pack_flight(members, index[sub], dt) if models else kernel.no_flight()
            blocks.append((sub, (pack(members, index[sub], controlled, y_final, target,
                                      None if y_initial is None else y_initial[sub]), models_of), args))
    outputs = compute_blocks(blocks, scheduler, workers, progress)
    results = {name: np.empty(index.size) for name in kernel.RESULTS}
    for (sub, _, _), out in zip(blocks, outputs):
        for name, row in kernel.R.items():
            results[name][sub] = out[row]
    return results


def flight_on(members):
    """True when any member has a flight-like model on (the kernel then steps the models); the
    seed and the parameters that only shape a model switch none on."""
    base = flight.defaults()
    shaping = ("seed", "air.gust_length", "air.airspeed", "air.gust_moment")
    return any(bool(np.any(members[n] != base[n])) for n in flight.NAMES if n not in shaping)


def _block_size(members, scheduler, workers):
    """Members per block: ≤ BLOCK, and a block count that is a multiple of the local threads."""
    threads = (workers or os.cpu_count() or 1) if scheduler == "threads" else 1
    blocks = -(-max(members, 1) // BLOCK)
    blocks = -(-blocks // threads) * threads
    return max(1, -(-members // blocks))


def _judge_no_step(results, index, members, grid_args, controlled, y_final, target, block_members, scheduler,
                   workers):
    """Members whose final value equals their initial value, judged as ``evaluation.judge``
    does: the band and peak relative to the largest deviation from θ_final in the window;
    overshoot, undershoot and rise time do not exist. Rerun with that y_initial."""
    yf = y_final[index]
    high = results["window_max"][index] - yf
    low = results["window_min"][index] - yf
    deviation = np.where(np.abs(high) >= np.abs(low), high, low)
    sign = np.where(deviation >= 0.0, 1.0, -1.0)
    scale = np.maximum(np.abs(deviation), 1e-9 * np.maximum(1.0, results["max_abs_theta"][index]))
    again = _run(members, index, grid_args, controlled, y_final, target, yf - sign * scale, block_members,
                 scheduler, workers, False)
    for name in kernel.RESULTS:
        if name not in ("y_initial", "step_size", "zero_step"):
            results[name][index] = again[name]
    for name in ("overshoot", "undershoot", "rise_time"):
        results[name][index] = np.nan


def member_scenario(sweep, index):
    """The Scenario of one member (for ``engine.simulate``)."""
    from ..core.control import PDController
    from ..core.model import PitchPlant

    m = {k: float(v[index]) for k, v in sweep.members.items()}
    base = sweep.scenario
    controller = None
    if base.controller is not None:
        controller = PDController(kp=m["kp"], kd=m["kd"], theta_ref=m["theta_ref"], moment_limit=m["moment_limit"],
                                  feedforward_stiffness=m["feedforward_stiffness"], ki=m["ki"],
                                  integral_limit=m["integral_limit"])
    inputs = base.inputs if isinstance(base.inputs, Zero) else dataclasses.replace(base.inputs, magnitude=m["magnitude"])
    defaults = flight.defaults()
    models = {name: (int(m[name]) if isinstance(defaults[name], int) else m[name]) for name in flight.NAMES
              if m[name] != defaults[name]}
    return dataclasses.replace(base, plant=PitchPlant(m["inertia"], m["damping"], m["stiffness"], base.plant.allow_unstable),
                               inputs=inputs, controller=controller, theta0=m["theta0"], q0=m["q0"], dt=m["dt"],
                               flight=models)


def simulate_member(sweep, index):
    """One member the way ``pitch-sim simulate`` runs it: engine.simulate, then
    evaluation.evaluate (final-value rule, step_metrics); the StepMetrics as a dict."""
    from ..response.evaluation import evaluate
    from ..sim.engine import simulate_scenario

    scenario = member_scenario(sweep, index)
    return evaluate(scenario, simulate_scenario(scenario), **METRIC_OPTIONS).as_dict()


def recheck(sweep, index):
    """max |sweep − simulate| over the metrics of one member (relative above 1)."""
    single = simulate_member(sweep, index)
    worst = 0.0
    for key, value in single.items():
        if key not in sweep.results or value is None or isinstance(value, (bool, str)):
            continue
        mine = float(sweep.results[key][index])
        if np.isnan(mine) and np.isnan(value):
            continue
        worst = max(worst, abs(mine - value) / max(1.0, abs(value)))
    return worst
