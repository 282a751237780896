"""Offline analysis of recorded runs: MCAP log -> time series -> step metrics, comparison.

Series of a run (``Run``), rebuilt from ``pitch/state`` (sensor_msgs/JointState):

* t_n [s] from header.stamp (simulation time), θ_n = position [rad], q_n = velocity [rad/s];
  states are sorted by stamp and a repeated stamp keeps its first message. A lockstep plant
  publishes its first state again while its answer is overdue: such copies (the previous
  state's stamp) are counted once, and ``Run.notes`` says how many. A log of a plant that
  was restarted under a running recorder holds several runs (the stamps go back to the
  first state's stamp after another state): the last run is analysed and the note says which
  states of the log it is.
* moment[n] [N·m] = the moment applied over [t_n, t_{n+1}) = effort of state n+1 (the plant
  publishes the moment that produced a state with it). The last moment[N] is the last
  recorded ``pitch/moment`` command plus the input profile at t_N (the engine's convention)
  when the scenario is known and a command answered every state (open loop: the input
  profile at t_N), else it repeats moment[N-1]. It is never applied, so θ and q do not
  depend on it. Before a gap (states missing from a damaged log) moment[n] repeats
  moment[n-1]: the state that carried it is lost.
* θ_ref(t_n) [rad]: the last ``pitch/reference`` value received before state n (by receive
  time), or the scenario's θ_ref.

The scenario (plant, input, controller) comes from the log's ``pitch_sim`` metadata record
(the params file the recorder was given) or from ``scenario=``; with it the metrics are
``evaluation.evaluate(scenario, trajectory)`` (identical to the offline engine's for the
same states) and t_n = n·Δt exactly when the stamps are on the Δt grid. Without it the step
is at ``t_step`` if given, else at the first reference change, else at the first change of
the moment; the reference is the last θ_ref received (if any). θ_final follows the rule of
``pitch_sim.response.final_value``: the scenario's model when its law is the one that ran (the recorded
commands are checked against it), else estimated from the recorded tail, else the last sample.

A damaged or incomplete log gives the states the reader could recover; ``Run.problems``
lists what it skipped (``logs.reader``) and the gaps in the states. A log that cannot give a
run (no states, non-finite values, an invalid recorded scenario, the step outside the
states) is a LogError naming the file.
"""

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..logs.reader import FLOAT64, JOINT_STATE, LogError, read_log
from .exact_csv import csv_rows

STATE, MOMENT, REFERENCE = "/pitch/state", "/pitch/moment", "/pitch/reference"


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

    def trajectory(self):
        """The series as an engine Trajectory."""
        from ..sim.trajectory import Trajectory
        return Trajectory(self.t, self.theta, self.q, self.moment)

    def write_csv(self, path):
        """Columns t, theta, q, moment, theta_ref (nan when unknown); see ``csv_rows``."""
        ref = self.theta_ref if self.theta_ref is not None else np.full(self.t.shape, np.nan)
        columns = (self.t, self.theta, self.q, self.moment, ref)
        block = 200_000
        with open(path, "wb") as fh:
            fh.write(b"t,theta,q,moment,theta_ref\n")
            for start in range(0, self.t.size, block):
                fh.write(csv_rows([c[start:start + block] for c in columns]))


def recorded_scenario(log):
    """The scenario in the log's ``pitch_sim`` metadata record (None without one), checked
    like a scenario file; a bad one is a LogError naming the log and the record."""
    from ..base.validation import ParameterError
    from ..core.scenario import Scenario
    record = log.metadata.get("pitch_sim", {})
    text = record.get("scenario_yaml")
    if not text:
        return None
    source = f"{log.path} (its pitch_sim metadata record)"
    try:
        return Scenario.from_text(text, Path(record.get("scenario_file", "recorded")).stem, source)
    except ParameterError as exc:
        raise LogError(f"{log.path}: the scenario recorded in the log is invalid ({exc}); "
                       "give one with --scenario") from None


def _state(log):
    """' (file incomplete: …)' / ' (file damaged: …)' for error messages, '' for a sound log."""
    if not log.problems:
        return ""
    return f" (file {'damaged' if log.complete else 'incomplete'}: {log.note()})"


def _require(log, topic, type_name):
    info = log.channel(topic)
    present = ", ".join(f"{k} [{v[0]}]" for k, v in sorted(log.topics().items())) or "none"
    if info is None:
        raise LogError(f"{log.path}: no {topic} ({type_name}) channel in the log; topics present: {present}"
                       + _state(log))
    if info.schema_name != type_name or info.message_encoding != "cdr":
        raise LogError(f"{log.path}: {topic} has type {info.schema_name} ({info.message_encoding}), "
                       f"expected {type_name} (cdr)")
    cols = log.columns(topic)
    if not cols or len(cols.get("log_time", ())) == 0:
        raise LogError(f"{log.path}: {topic} has no readable {type_name} messages" + _state(log))
    return cols


def _gaps(t, dt):
    """(indices n after which states are missing, '… states missing …' text or None) of a
    state series on a Δt grid."""
    steps = np.rint(np.diff(t) / dt).astype(np.int64)
    holes = np.flatnonzero(steps > 1)
    if not holes.size:
        return holes, None
    spans = ", ".join(f"{t[i] + dt:g} … {t[i + 1] - dt:g} s" for i in holes[:3].tolist())
    return holes, (f"{int(np.sum(steps[holes] - 1))} states missing in {holes.size} gap(s) (t = {spans}"
                   + (", …" if holes.size > 3 else "") + ")")


def load_run(path, scenario=None, t_step=None, name=None):
    """Read a log into a ``Run`` (see module doc). ``scenario`` overrides the recorded one."""
    log = read_log(path)
    states = _require(log, STATE, JOINT_STATE)
    stamp = states["sec"].astype(np.int64) * 1_000_000_000 + states["nanosec"].astype(np.int64)
    received = np.argsort(states["log_time"], kind="stable")  # (the recorder's order)
    in_received = stamp[received]
    resent = np.concatenate([[False], in_received[1:] == in_received[:-1]])
    starts = np.flatnonzero((in_received == in_received[0]) & ~resent)
    notes = []
    if starts.size > 1:
        notes.append(f"{STATE}: {starts.size} runs in the log (the stamps go back to t = {in_received[0] / 1e9:g} s: "
                     f"a restarted plant); analyzing the last, states {int(starts[-1])}..{stamp.size - 1} "
                     "in the order received")
    if resent[starts[-1]:].any():
        notes.append(f"{STATE}: {int(resent[starts[-1]:].sum())} re-sent state(s) (the previous state's stamp) "
                     "counted once")
    run_states = received[starts[-1]:]
    order = run_states[np.argsort(stamp[run_states], kind="stable")]
    stamp = stamp[order]
    keep = np.ones(stamp.size, bool)
    keep[1:] = stamp[1:] != stamp[:-1]
    idx = order[keep]
    stamp = stamp[keep]
    if stamp.size < 3:
        raise LogError(f"{log.path}: only {stamp.size} {STATE} message(s); the metrics need at least 3")
    theta = states["position"][idx]
    q = states["velocity"][idx]
    effort = states["effort"][idx]
    state_log_time = states["log_time"][idx]
    for label, values in (("position θ", theta), ("velocity q", q), ("effort u", effort)):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise LogError(f"{log.path}: {STATE} state {int(bad[0])} (t = {stamp[bad[0]] / 1e9:g} s) has "
                           f"{label} = {values[bad[0]]!r}; the metrics need finite values")

    if scenario is None:
        scenario = recorded_scenario(log)
    t = stamp / 1e9
    if scenario is not None:
        n = np.rint(stamp / (scenario.dt * 1e9)).astype(np.int64)
        if np.all(np.abs(n * scenario.dt * 1e9 - stamp) <= 1.0):
            t = n.astype(float) * scenario.dt

    moments = log.columns(MOMENT) if (log.channel(MOMENT) and log.channel(MOMENT).schema_name == FLOAT64) else {}
    moment = np.empty_like(theta)
    moment[:-1] = effort[1:]
    holes, gaps = _gaps(t, scenario.dt if scenario is not None else float(np.median(np.diff(t))))
    before = holes[holes > 0]
    moment[before] = moment[before - 1]  # the state that carried it is missing: hold the last one
    # The command answering the last state exists only if the controller sent it before it stopped.
    last_command = float(moments["data"][-1]) if moments and len(moments["data"]) >= theta.size else None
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

    refs = log.columns(REFERENCE) if (log.channel(REFERENCE) and log.channel(REFERENCE).schema_name == FLOAT64) else {}
    theta_ref = None
    if refs and len(refs["data"]):
        ro = np.argsort(refs["log_time"], kind="stable")
        r_time, r_val = refs["log_time"][ro], refs["data"][ro]
        k = np.searchsorted(r_time, state_log_time, side="right") - 1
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
    if not t[0] <= step < t[-1]:
        raise LogError(f"{log.path}: the states span t = {t[0]:g} … {t[-1]:g} s, which does not contain "
                       f"the step at {step:g} s" + _state(log))
    counts = {topic: n for topic, (_, n) in log.topics().items()}
    problems = ([f"{STATE}: {gaps}"] if gaps else []) + log.problems
    return Run(name or Path(path).stem, Path(path), t, theta, q, moment, theta_ref, scenario,
               float(step), reference, log.complete, "; ".join(problems) or None, log.message_count(), counts,
               problems=problems, recording=recorder_accounting(log), notes=notes)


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
                        recorded=True, **options)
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
            "scenario": None if s is None else {"name": s.name, "plant": s.plant_params(),
                                                "controller": s.controller_params()},
            "recorder_missed": None if run.recording is None else run.recording["report"],
            "notes": run.notes,
            "metrics": metrics.as_dict()}
