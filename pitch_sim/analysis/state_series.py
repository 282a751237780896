"""The states of one recorded loop topic, checked as strictly as a parameter.

A ``pitch/state`` (or ``pitch/truth``) channel is read in the order the recorder received its
messages (the writer's order: DDS delivers a reliable writer's samples in order):

* **runs** — the stamps go back to the first state's stamp after another state: the plant
  was restarted (or reset) under the recorder; the last run is used and a note says which
  states of the log it is;
* **re-sent states** — a state with the previous state's stamp (a lockstep plant re-sends its
  first state while its answer is overdue) counts once, and a note says how many;
* **time going backwards** anywhere else (a second writer, a damaged or forged log) is
  refused: a LogError names the state, its stamp and the one before;
* **values** must be finite and within ``MAX_ABS`` (|θ| rad, |q| rad/s, |u| N·m): a larger one
  is a diverged or damaged run, refused naming the state, t and the value, so no metric is
  ever computed from an overflow.

The joint is taken by name (``cdr_layouts.JOINT``): a message without a joint ``pitch`` is
not a state (``logs.salvage`` drops and counts it), a log with none is refused.
"""

from dataclasses import dataclass, field

import numpy as np

from ..base.validation import LogError, shown
from ..logs.cdr_layouts import JOINT, JOINT_STATE

#: Largest |θ| [rad], |q| [rad/s], |u| [N·m] accepted in a log (squares stay finite, 1e200).
MAX_ABS = 1e100


@dataclass
class States:
    """One run of a state topic, in stamp order: stamp [ns], θ [rad], q [rad/s], effort [N·m],
    receive and publish times [ns]; ``notes`` say how it was read."""

    stamp: np.ndarray
    theta: np.ndarray
    q: np.ndarray
    effort: np.ndarray
    log_time: np.ndarray
    publish_time: np.ndarray
    notes: list = field(default_factory=list)


def require(log, topic, type_name):
    """The decoded columns of ``topic``; LogError naming what the log has when it cannot give them."""
    info = log.channel(topic)
    present = ", ".join(f"{k} [{v[0]}]" for k, v in sorted(log.topics().items())) or "none"
    if info is None:
        raise LogError(f"{log.path}: no {topic} ({type_name}) channel in the log; topics present: {present}"
                       + log.condition())
    if info.schema_name != type_name or info.message_encoding != "cdr":
        raise LogError(f"{log.path}: {topic} has type {info.schema_name} ({info.message_encoding}), "
                       f"expected {type_name} (cdr)")
    cols = log.columns(topic)
    if not cols or len(cols.get("log_time", ())) == 0:
        series = log.series.get(info.id)
        why = (f"; {series.unusable} message(s) have no joint named {JOINT!r}, or more than one "
               f"({series.unusable_example})"
               if series is not None and series.unusable else "")
        raise LogError(f"{log.path}: {topic} has no readable {type_name} messages{why}" + log.condition())
    return cols


def read_states(log, topic, minimum=3):
    """The last run of ``topic``'s states (module doc); LogError when there is none to use."""
    cols = require(log, topic, JOINT_STATE)
    stamp = cols["sec"].astype(np.int64) * 1_000_000_000 + cols["nanosec"].astype(np.int64)
    received = np.argsort(cols["log_time"], kind="stable")  # (the recorder's order)
    in_received = stamp[received]
    resent = np.concatenate([[False], in_received[1:] == in_received[:-1]])
    first = in_received[0]
    starts = np.flatnonzero((in_received == first) & ~resent)
    back = np.flatnonzero(np.diff(in_received) < 0) + 1
    wrong = back[~np.isin(back, starts)]
    if wrong.size:
        k = int(wrong[0])
        raise LogError(f"{log.path}: {topic} time goes backwards at state {k} in the order received: stamp "
                       f"{in_received[k] / 1e9:.9g} s after {in_received[k - 1] / 1e9:.9g} s, and not back to the "
                       f"first state's {first / 1e9:.9g} s (a restart); {wrong.size} such step(s). The states "
                       "of one run have increasing stamps" + log.condition())
    notes = []
    if starts.size > 1:
        notes.append(f"{topic}: {starts.size} runs in the log (the stamps go back to t = {first / 1e9:g} s: "
                     f"a restarted plant); analyzing the last, states {int(starts[-1])}..{stamp.size - 1} "
                     "in the order received")
    if resent[starts[-1]:].any():
        notes.append(f"{topic}: {int(resent[starts[-1]:].sum())} re-sent state(s) (the previous state's stamp) "
                     "counted once")
    run = received[starts[-1]:]
    keep = np.concatenate([[True], ~resent[starts[-1]:][1:]])
    idx = run[keep]
    if idx.size < minimum:
        raise LogError(f"{log.path}: only {idx.size} {topic} message(s); the metrics need at least {minimum}"
                       + log.condition())
    values = {name: cols[key][idx] for name, key in (("theta", "position"), ("q", "velocity"), ("effort", "effort"))}
    stamp = stamp[idx]
    for label, name in (("position θ", "theta"), ("velocity q", "q"), ("effort u", "effort")):
        bad = np.flatnonzero(~(np.abs(values[name]) <= MAX_ABS))
        if bad.size:
            i = int(bad[0])
            raise LogError(f"{log.path}: {topic} state {i} (t = {stamp[i] / 1e9:g} s) has {label} = "
                           f"{shown(values[name][i])}; a state must be finite and within ±{MAX_ABS:g} "
                           f"({bad.size} such state(s))")
    return States(stamp, values["theta"], values["q"], values["effort"], cols["log_time"][idx],
                  cols["publish_time"][idx], notes)
