"""Offline analysis of recorded runs: MCAP log -> time series -> step metrics, comparison.

A log may hold several loops (one per namespace, ``analysis.loops``); ``load_runs`` reads a log
once and gives a ``Run`` per loop, ``load_run`` the one run of a log (or of ``namespace``).
Series of a run, rebuilt from the loop's ``pitch/state`` (``analysis.state_series``: the last
run of the log, re-sent copies counted once, stamps that go backwards and values that are not
finite or beyond ±1e100 refused), or from ``pitch/truth`` when the plant published the true
state beside a measured one (the sensor model is on): then θ, q are the truth and
``theta_measured``/``q_measured`` what the controller saw. A log without ``pitch/truth`` whose
scenario has the sensor model on (recorded without that topic) gives the measured state as θ, q:
``Run.measured_sensor`` holds the sensor's parameters and a note says what that does to the
metrics (``measured_only_note``).

* t_n [s] from header.stamp (simulation time), θ_n = position [rad], q_n = velocity [rad/s].
* moment[n] [N·m] = the moment applied over [t_n, t_{n+1}) = effort of state n+1 (the plant
  publishes the moment that produced a state with it). The last moment[N] is the last
  recorded ``pitch/moment`` command plus the input profile at t_N (the engine's convention)
  when the scenario is known and a command answered every state (open loop: the input
  profile at t_N), else it repeats moment[N-1]. It is never applied, so θ and q do not
  depend on it. Before a gap (states missing from a damaged log) moment[n] repeats
  moment[n-1]: the state that carried it is lost.
* θ_ref(t_n) [rad]: the last ``pitch/reference`` value published before state n (by source
  time), or the scenario's θ_ref.

The scenario (plant, input, controller) is ``scenario=`` when given, else what the nodes
announced on ``pitch/parameters``, else the params file in the log's ``pitch_sim`` metadata
record (``analysis.recorded_scenario``); with it the metrics are
``evaluation.evaluate(scenario, trajectory, recorded=True)`` (identical to the offline engine's
for the same states; the scenario's plant and law are checked against the recorded series
before its model gives θ_final) and t_n = n·Δt exactly when the stamps are on the Δt grid.
Without it the step is at ``t_step`` if given, else at the first reference change, else at
the first change of the moment; the reference is the last θ_ref received (if any).

A damaged or incomplete log gives the states the reader could recover; ``Run.problems``
lists what it skipped (``logs.reader``) and the gaps in the states. A log that cannot give a
run (no states, values refused above, an invalid recorded scenario) is a LogError naming the
file; a run that ends at or before the step is analysed and its metrics say what does not apply.
"""

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..base.outputs import replaced
from ..base.validation import shown
from ..logs import loops as loop_topics
from ..logs.reader import FLOAT64, LogError, read_log
from ..sim.trajectory import command_per_state
from .exact_csv import csv_rows
from .recorded_scenario import scenario_of
from .stamp_grid import missing_states
from .state_series import MAX_ABS, read_states


#: What ``bounded``'s note says of values it leaves out (identify repeats those notes).
NOT_USED = "are not finite numbers within"


def bounded(values, topic, what, notes, effect):
    """``values`` (a Float64 topic's data) with those not finite or beyond ±MAX_ABS (the states'
    bound) made NaN, and a note in ``notes`` saying how many, the first, and ``effect``: they are
    not used (issue 17: NaN or 1e308 commands gave exit 0 without a word)."""
    values = np.asarray(values, float)
    bad = ~(np.abs(values) <= MAX_ABS)
    if not bad.any():
        return values
    k = int(np.argmax(bad))
    notes.append(f"{topic}: {int(bad.sum())} of {values.size} {what} {NOT_USED} ±{MAX_ABS:g} "
                 f"(first: message {k} = {shown(float(values[k]))}); not used ({effect})")
    return np.where(bad, np.nan, values)


@dataclass
class Run:
    """One recorded run: series, scenario (or None), step instant, reference, provenance."""

    name: str
    path: Path
    t: np.ndarray
    theta: np.ndarray
    q: np.ndarray
    moment: np.ndarray
    theta_ref: np.ndarray | None
    scenario: object
    t_step: float
    reference: float | None
    complete: bool
    problem: str | None
    messages: int
    counts: dict = field(default_factory=dict)
    problems: list = field(default_factory=list)  # what the reader skipped and where, state gaps
    recording: dict | None = None  # the recorder's own accounting of what it missed (completeness)
    notes: list = field(default_factory=list)  # how the series was read: runs in the log, re-sent states
    namespace: str = "/"  # the loop's namespace in the log
    scenario_source: str = ""  # where the scenario came from
    theta_measured: np.ndarray | None = None  # what the controller saw (pitch/state) when pitch/truth is logged
    q_measured: np.ndarray | None = None
    command: np.ndarray | None = None  # pitch/moment per state, as sent (with the flight-like models on)
    measured_sensor: dict | None = None  # θ, q are a measurement: the scenario's sensor parameters, no pitch/truth

    def trajectory(self):
        """The series as an engine Trajectory."""
        from ..sim.trajectory import Trajectory
        return Trajectory(self.t, self.theta, self.q, self.moment, self.theta_measured, self.q_measured,
                          self.command)

    def write_csv(self, path):
        """Columns t, theta, q, moment, theta_ref (nan when unknown), then theta_measured,
        q_measured when the log holds a measured state beside the truth and command when the
        flight-like models stand between the command and the moment; see ``csv_rows``."""
        ref = self.theta_ref if self.theta_ref is not None else np.full(self.t.shape, np.nan)
        names = ["t", "theta", "q", "moment", "theta_ref"]
        columns = [self.t, self.theta, self.q, self.moment, ref]
        if self.theta_measured is not None:
            names += ["theta_measured", "q_measured"]
            columns += [self.theta_measured, self.q_measured]
        if self.command is not None:
            names.append("command")
            columns.append(self.command)
        block = 200_000
        with replaced(path, "wb") as fh:
            fh.write((",".join(names) + "\n").encode())
            for start in range(0, self.t.size, block):
                fh.write(csv_rows([c[start:start + block] for c in columns]))


def load_runs(path, scenario=None, t_step=None, name=None, namespace=None):
    """Every loop of a log (or the one of ``namespace``) as a ``Run`` (module doc); the log is read once.
    ``scenario`` replaces the recorded one (for every loop)."""
    log = read_log(path)
    loops = loop_topics.select(log, namespace)
    several = len(loops) > 1
    base = name or Path(path).stem
    return [_run(log, loop, scenario, t_step, base + ("_" + loop.namespace.strip("/").replace("/", "_")
                                                        if several else "")) for loop in loops]


def load_run(path, scenario=None, t_step=None, name=None, namespace=None):
    """The run of a log with one loop, or of its loop in ``namespace``; a log with several loops
    and no ``namespace`` is a LogError that lists them."""
    log = read_log(path)
    loops = loop_topics.select(log, namespace)
    if len(loops) > 1:
        raise LogError(f"{log.path}: the log holds {len(loops)} loops, in "
                       + ", ".join(loop.namespace for loop in loops)
                       + ": choose one with --namespace NS, or per log with LOG.mcap@NS")
    return _run(log, loops[0], scenario, t_step, name or Path(path).stem)


def _run(log, loop, scenario, t_step, name):
    truth = log.channel(loop.truth) is not None
    states = read_states(log, loop.truth if truth else loop.state)
    stamp, theta, q, effort = states.stamp, states.theta, states.q, states.effort
    notes = list(states.notes)
    measured_theta = measured_q = None
    if truth:
        measured = read_states(log, loop.state, minimum=1)
        where = np.searchsorted(measured.stamp, stamp)
        found = (where < measured.stamp.size) & (measured.stamp[np.minimum(where, measured.stamp.size - 1)] == stamp)
        measured_theta = np.where(found, measured.theta[np.minimum(where, measured.stamp.size - 1)], np.nan)
        measured_q = np.where(found, measured.q[np.minimum(where, measured.stamp.size - 1)], np.nan)
        notes.append(f"θ, q from {loop.truth} (the true state); {loop.state} (measured) in theta_measured, "
                     f"q_measured ({int(found.sum())} of {stamp.size} states)")
    source = "given" if scenario is not None else ""
    if scenario is None:
        scenario, source, more = scenario_of(log, loop, int(states.publish_time[0]))
        notes += more
    measured_sensor = None
    if not truth and scenario is not None:
        measured_sensor = {k: v for k, v in sorted(scenario.flight.items()) if k.startswith("sensor.")} or None
        if measured_sensor:
            notes.append(measured_only_note(loop, measured_sensor, scenario.dt))
    t = stamp / 1e9
    if scenario is not None:
        n = np.rint(stamp / (scenario.dt * 1e9)).astype(np.int64)
        if np.all(np.abs(n * scenario.dt * 1e9 - stamp) <= 1.0):
            t = n.astype(float) * scenario.dt

    moment_info = log.channel(loop.moment)
    moments = log.columns(loop.moment) if (moment_info and moment_info.schema_name == FLOAT64) else {}
    if moments:  # (a plant refuses such a command and applies its timeout policy: the states hold what it applied)
        moments = {**moments, "data": bounded(moments["data"], loop.moment, "commands", notes,
                                              "the states carry the moment the plant applied")}
    moment = np.empty_like(theta)
    moment[:-1] = effort[1:]
    holes, gaps = (missing_states(t, scenario.dt) if scenario is not None
                   else missing_states(t, float(np.median(np.diff(t))) if t.size > 1 else math.nan, estimated=True))
    before = holes[holes > 0]
    moment[before] = moment[before - 1]  # the state that carried it is missing: hold the last one
    # The command answering the last state exists only if the controller sent it before it stopped.
    last_command = float(moments["data"][-1]) if moments and len(moments["data"]) >= theta.size else None
    last_command = last_command if last_command is not None and math.isfinite(last_command) else None
    if scenario is not None:
        u_in = float(np.asarray(scenario.inputs(np.array([t[-1]])), float)[0])
        if scenario.controller is not None and last_command is not None:
            moment[-1] = last_command + u_in
        elif scenario.controller is None:
            moment[-1] = u_in
        else:
            moment[-1] = moment[-2]
    else:
        moment[-1] = moment[-2]

    if measured_theta is not None:
        notes.append(measurement_note(theta, q, measured_theta, measured_q, scenario))
    # the command answering state n, as sent (the actuator and the air stand between it and the moment)
    command = (command_per_state(moments["data"], theta.size)
               if scenario is not None and scenario.flight and moments else None)
    if scenario is not None and scenario.flight:
        moment[-1] = moment[-2]  # the moment the last state would get depends on the actuator and the air

    ref_info = log.channel(loop.reference)
    refs = log.columns(loop.reference) if (ref_info and ref_info.schema_name == FLOAT64) else {}
    theta_ref = None
    if refs and len(refs["data"]):
        usable = np.isfinite(bounded(refs["data"], loop.reference, "references", notes, "θ_ref holds the one before"))
        refs = {k: v[usable] for k, v in refs.items()}
    if refs and len(refs["data"]):
        ro = np.argsort(refs["publish_time"], kind="stable")
        r_time, r_val = refs["publish_time"][ro], refs["data"][ro]
        k = np.searchsorted(r_time, states.publish_time, side="right") - 1
        initial = scenario.controller.theta_ref if (scenario is not None and scenario.controller) else math.nan
        theta_ref = np.where(k >= 0, r_val[np.clip(k, 0, None)], initial)
    elif scenario is not None and scenario.controller is not None:
        theta_ref = np.full(t.shape, scenario.controller.theta_ref)

    reference = None
    if scenario is not None:
        from ..response.evaluation import scenario_step
        step, reference = scenario_step(scenario)
    else:
        step = t_step
        if theta_ref is not None:
            finite = theta_ref[np.isfinite(theta_ref)]
            reference = float(finite[-1]) if finite.size else None
        if step is None and theta_ref is not None:
            change = np.nonzero(np.diff(theta_ref) != 0)[0]
            step = float(t[change[0] + 1]) if change.size else None
        if step is None:
            change = np.nonzero(moment != moment[0])[0]
            step = float(t[max(change[0] - 1, 0)] if change.size and change[0] > 0 else t[0])
    if t_step is not None:
        step = t_step
    counts = {topic: n for topic, (_, n) in log.topics().items()}
    problems = ([f"{loop.state}: {gaps}"] if gaps else []) + log.problems
    return Run(name, log.path, t, theta, q, moment, theta_ref, scenario,
               float(step), reference, log.complete, "; ".join(problems) or None, log.message_count(), counts,
               problems=problems, recording=recorder_accounting(log), notes=notes, namespace=loop.namespace,
               scenario_source=source, theta_measured=measured_theta, q_measured=measured_q,
               command=command, measured_sensor=measured_sensor)


def measured_only_note(loop, sensor, dt):
    """One line: θ, q of this run are the measured state (the log has no pitch/truth though the
    scenario's sensor model is on, ``sensor`` {name: value}), and what that does to the metrics,
    which are judged on θ."""
    on = ", ".join(f"{name}={shown(value)}" for name, value in sensor.items())
    effects = []
    if sensor.get("sensor.theta_noise", 0) or sensor.get("sensor.quantization", 0):
        effects.append("the noise and rounding on θ lift the peak and the overshoot and can hold θ outside the "
                       "settling band")
    delay = int(sensor.get("sensor.delay_steps", 0))
    if delay:
        effects.append(f"the sensor's delay shifts every time by {delay * dt:g} s ({delay} steps)")
    if not effects:
        effects.append("θ itself is measured without error (the model acts on q only), so the step metrics are "
                       "the truth's; q is the gyro's")
    return (f"θ, q from {loop.state}, the measured state: the log has no {loop.truth} though the scenario's sensor "
            f"model is on ({on}), so the metrics judge the measurement, not the truth: {'; '.join(effects)}")


def measurement_note(theta, q, theta_measured, q_measured, scenario=None):
    """'measurement: …' — the error of the measured state against the truth it measured (the
    state ``sensor.delay_steps`` of the scenario earlier), mean and standard deviation."""
    d = int(scenario.flight.get("sensor.delay_steps", 0)) if scenario is not None else 0
    d = min(d, max(theta.size - 1, 0))
    parts = []
    for name, unit, true, seen in (("θ", "rad", theta, theta_measured), ("q", "rad/s", q, q_measured)):
        error = seen[d:] - true[:true.size - d]
        error = error[np.isfinite(error)]
        if error.size:
            parts.append(f"{name}̃ − {name} mean {float(error.mean()):.3g} {unit}, std {float(error.std()):.3g} {unit}")
    delay = f" (against the state {d} steps earlier: sensor.delay_steps)" if d else ""
    return "measurement: " + "; ".join(parts) + delay


def recorder_accounting(log):
    """The recorder's 'pitch_sim_completeness' record ({"report": dict, "lines": [str]}) or None
    (a killed recorder or another writer leaves none)."""
    record = log.metadata.get("pitch_sim_completeness")
    if not record:
        return None
    try:
        report = json.loads(record.get("report", ""))
    except ValueError:
        return None
    return {"report": report if isinstance(report, dict) else {},
            "lines": [line for line in str(record.get("lines", "")).splitlines() if line]}


def salvage_note(run, limit=3):
    """'file incomplete (…)' / 'file damaged (…)' with the first ``limit`` problems of a run
    read from a damaged or incomplete log, or None for a sound one."""
    if not run.problems:
        return None
    more = len(run.problems) - limit
    shown = "; ".join(run.problems[:limit]) + (f" (and {more} more, listed in metrics.json)" if more > 0 else "")
    return f"file {'damaged' if run.complete else 'incomplete'} ({shown})"


def run_metrics(run, **options):
    """StepMetrics of a run, judged against its final value (``evaluation`` module doc): with its
    scenario ``evaluate`` (the recorded commands checked against the scenario's law), else
    ``judge`` with θ_final estimated from the series."""
    from ..response.evaluation import evaluate, judge
    if run.scenario is not None:
        return evaluate(run.scenario, run.trajectory(), t_step=run.t_step, theta_ref=run.theta_ref,
                        recorded=True, measured=bool(run.measured_sensor), **options)
    from ..response.final_value import final_value
    final = final_value(None, run.t, run.theta, run.q, run.t_step)
    return judge(run.t, run.theta, run.t_step, final, u=run.moment, reference=run.reference, **options)


def summary(run, metrics):
    """JSON-ready summary of a run and its metrics."""
    s = run.scenario
    return {"log": str(run.path), "complete": run.complete, "problem": run.problem,
            "messages_recovered": run.messages, "messages_per_topic": run.counts,
            "samples": int(run.t.size), "t_start": float(run.t[0]), "t_end": float(run.t[-1]),
            "t_step": run.t_step, "reference": run.reference,
            "namespace": run.namespace, "scenario_source": run.scenario_source,
            "scenario": None if s is None else {"name": s.name, "plant": s.plant_params(),
                                                "controller": s.controller_params()},
            "recorder_missed": None if run.recording is None else run.recording["report"],
            "notes": run.notes,
            "metrics": metrics.as_dict()}
