"""The scenario of a recorded loop: what the nodes announced, else the file the recorder was given.

1. **Announced** — the plant and pd_controller publish their parameters on ``pitch/parameters``
   (``nodes.ros_params.Announcement``: JSON ``{"node", "params_files", "parameters"}``), so a
   log recorded by hand holds the scenario that really ran, command-line overrides included.
   For each node the announcement in effect when the run's first state was published is used
   (the latest one published before it, else the first); an announcement published later
   (a live ``ros2 param set``) is listed in the notes. A later pd_controller announcement
   published before the run's last state is a **retune** (``Scenario.retunes``): its values
   apply from the first state published after it — the states published up to RETUNE_WINDOW s
   before it may have been answered with either, as the change came while they waited — so
   the recorded commands are checked against the gains in effect at each step, and θ_final
   follows the last gains (``response.evaluation``). A later plant announcement that changed its
   model (I, c, k, Δt, the sensor, actuator or air parameters) is a plant retune the same way
   (``Scenario.plant_retunes``): each step's states are checked against the plant in effect then,
   θ_final from the last, and a note names what changed and when. Every announcement is in the log however
   late the recorder came: the nodes keep a history of 1000 (``topics.PARAMETERS_HISTORY``).
2. **Recorded file** — the params file in the log's ``pitch_sim`` metadata record (the
   recorder's ``scenario`` parameter, which ``pitch-sim run`` and the launch file set).

Node by node, an announcement replaces the file's section (a log that lost one node's
announcement still has the file's section for it). A loop whose plant waits for command
publishers with neither a pd_controller announcement nor a section was closed by another
controller.

Both are checked like a scenario file; an invalid one is a LogError naming the log.
"""

import json
from dataclasses import replace
from pathlib import Path

from ..base.validation import LogError, ParameterError
from ..core.scenario import Scenario

STRING = "std_msgs/msg/String"
#: States published this long [s] before a pd_controller announcement may have been answered with
#: its new values (``ros2 param set`` applies them before the node announces them; in real time a
#: few states may wait to be answered).
RETUNE_WINDOW = 0.1


def announcements(log, loop):
    """[(publish_time [ns], node, params_files, {name: value})] of the loop's ``pitch/parameters``
    channel in publication order; messages that are not such JSON are left out."""
    info = log.channel(loop.parameters)
    if info is None or info.schema_name != STRING:
        return []
    out = []
    for _, publish_time, msg in log.decoded(loop.parameters):
        try:
            data = json.loads(msg.data)
            node, values = str(data["node"]), dict(data["parameters"])
            files = [str(f) for f in data.get("params_files", [])]
        except (ValueError, TypeError, KeyError, AttributeError):
            continue
        out.append((int(publish_time), node, files, values))
    out.sort(key=lambda a: a[0])
    return out


def _in_effect(entries, start_ns):
    """The entry in effect at ``start_ns`` (latest published at or before it, else the first) and the later ones."""
    before = [e for e in entries if e[0] <= start_ns]
    chosen = before[-1] if before else entries[0]
    return chosen, [e for e in entries if e[0] > chosen[0]]


def _changes(chosen, later, t0_ns):
    """'name a → b at +s' for the values a later announcement changed."""
    out = []
    previous = chosen[3]
    for when, _, _, values in later:
        changed = [f"{k} {previous.get(k)!r} → {v!r}" for k, v in values.items() if previous.get(k) != v]
        if changed:
            out.append(f"{', '.join(changed[:4])} at {(when - t0_ns) / 1e9:+.3f} s")
        previous = values
    return out


def _windows(log, loop, later, start_ns):
    """[(t_from [s], t_either [s], values)] of a node's ``later`` announcements that the run used:
    its values apply from the first state published after it, the states published up to
    RETUNE_WINDOW s before it may have come under either (module doc)."""
    import numpy as np

    states = log.columns(loop.state)
    if not later or not states:
        return []
    published = np.asarray(states["publish_time"], np.int64)
    stamps = np.asarray(states["sec"], np.int64) * 1_000_000_000 + np.asarray(states["nanosec"], np.int64)
    mine = published >= start_ns  # (the analysed run: a log may hold an earlier one)
    published, stamps = published[mine], stamps[mine]
    out = []
    for when, _, _, announced in later:
        values = {k: v for k, v in announced.items() if k != "use_sim_time"}
        after = np.flatnonzero(published > when)
        if not after.size:
            break  # (announced after the run's last state: nothing of the run used it)
        either = np.flatnonzero(published >= when - int(RETUNE_WINDOW * 1e9))
        out.append((stamps[after[0]] / 1e9, stamps[either[0]] / 1e9, values))
    return out


def _retunes(log, loop, later, plant_values, controller_values, start_ns):
    """(Scenario.retunes, note or None) of the pd_controller's ``later`` announcements (module doc)."""
    out = [(t_from, t_either, Scenario.from_params(plant_values, values).controller)
           for t_from, t_either, values in _windows(log, loop, later, start_ns)]
    if not out:
        return (), None
    last = out[-1][2]
    note = (f"pd_controller retuned during the run (from t = {', '.join(f'{r[0]:g}' for r in out[:5])}"
            + (", …" if len(out) > 5 else "") + " s): each step's command is checked against the gains in "
            f"effect then; θ_final follows the last (Kp={last.kp:g}, Kd={last.kd:g}, Ki={last.ki:g})")
    return tuple(out), note


#: The plant's parameters that a plant retune is (its model and the flight-like models'); a live change of
#: the others (pacing, timeouts, limits, the input) is only listed among the changes.
_PLANT_MODEL = ("inertia", "damping", "stiffness", "dt")
_FLIGHT_PREFIXES = ("sensor.", "actuator.", "air.")


def _plant_retunes(log, loop, chosen, later, plant_values, controller_values, start_ns):
    """(Scenario.plant_retunes, note or None) of the plant's ``later`` announcements that changed its
    model (``_PLANT_MODEL``, the flight-like models), like the controller's (module doc)."""
    from ..base.validation import shown

    out, said, previous = [], [], {k: v for k, v in chosen[3].items() if k != "use_sim_time"}
    for t_from, t_either, values in _windows(log, loop, later, start_ns):
        changed = [f"{k} {shown(previous.get(k))} → {shown(v)}" for k, v in values.items()
                   if (k in _PLANT_MODEL or k.startswith(_FLIGHT_PREFIXES)) and previous.get(k) != v]
        previous = values
        if changed:
            out.append((t_from, t_either, Scenario.from_params(values, controller_values)))
            said.append(f"t = {t_from:g} s: {', '.join(changed[:4])}" + (", …" if len(changed) > 4 else ""))
    if not out:
        return (), None
    last = out[-1][2]
    p = last.plant
    start = Scenario.from_params(plant_values, controller_values).flight
    noise = log.channel(loop.truth) is None and any(k.startswith("sensor.") for k in (*start, *last.flight))
    note = (f"the plant was retuned at {'; '.join(said[:3])}" + ("; …" if len(said) > 3 else "")
            + ": each step is checked against the plant in effect then"
            + (", the measured states with the sensor noise in effect then" if noise else "")
            + f"; θ_final from the last (I={p.inertia:g}, c={p.damping:g}, k={p.stiffness:g}, Δt={last.dt:g} s)")
    return tuple(out), note


def recorded_file(log):
    """(plant values, controller values or None, name) of the params file in the log's
    ``pitch_sim`` metadata record, or None without one; LogError when it is invalid."""
    from ..core.scenario import params_from_text

    record = log.metadata.get("pitch_sim", {})
    text = record.get("scenario_yaml")
    if not text:
        return None
    try:
        plant, controller = params_from_text(text, f"{log.path} (its pitch_sim metadata record)")
    except ParameterError as exc:
        raise LogError(f"{log.path}: the scenario recorded in the log is invalid ({exc}); "
                       "give one with --scenario") from None
    return plant, controller, Path(record.get("scenario_file", "recorded")).stem


def scenario_of(log, loop, first_state_publish_ns):
    """(Scenario or None, source text, notes) of ``loop`` in ``log`` (module doc)."""
    entries = announcements(log, loop)
    notes, chosen, retuned, changed = [], {}, [], []
    for who, node in (("plant", loop.plant_node()), ("pd_controller", loop.controller_node())):
        mine = [e for e in entries if e[1] == node]
        if mine:
            chosen[who], later = _in_effect(mine, first_state_publish_ns)
            notes += [f"{who} parameters changed during the recording: {c}"
                      for c in _changes(chosen[who], later, first_state_publish_ns)]
            if who == "pd_controller":
                retuned = later
            else:
                changed = later
    filed = recorded_file(log)
    if not chosen and filed is None:
        return None, "", notes
    plant_values, controller_values, name = filed if filed is not None else ({}, None, "announced")
    parts = []
    for who in ("plant", "pd_controller"):
        if who in chosen:
            values = {k: v for k, v in chosen[who][3].items() if k != "use_sim_time"}
            if who == "plant":
                plant_values = values
            else:
                controller_values = values
            files = chosen[who][2]
            name = Path(files[0]).stem if files and filed is None else name
            parts.append(f"{who} announced")
        elif filed is not None and (who == "plant" or controller_values is not None):
            parts.append(f"{who} from the recorded file")
    if "plant" not in chosen and filed is None:
        return None, "", notes + [f"{loop.parameters}: a pd_controller announcement but none of the plant: no scenario"]
    source = f"{name}: " + ", ".join(parts)
    try:
        scenario = Scenario.from_params(plant_values, controller_values, name=name)
        if retuned and controller_values is not None:
            retunes, note = _retunes(log, loop, retuned, plant_values, controller_values, first_state_publish_ns)
            if retunes:
                scenario = replace(scenario, retunes=retunes)
                notes.append(note)
        if changed:
            plant_retunes, note = _plant_retunes(log, loop, chosen["plant"], changed, plant_values, controller_values,
                                                 first_state_publish_ns)
            if plant_retunes:
                scenario = replace(scenario, plant_retunes=plant_retunes)
                notes.append(note)
        return scenario, source, notes
    except ParameterError as exc:
        raise LogError(f"{log.path}: the scenario recorded in the log is invalid ({exc}; {source}); "
                       "give one with --scenario") from None
