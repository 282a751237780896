"""A sweep's acceptance spec, its summary statistics and the best member.

A spec is a comma-separated list of conditions ``METRIC OP VALUE`` (OP one of <=, <, >=, >),
e.g. ``overshoot<=5,settling<=2``; metrics by their ``StepMetrics`` names or the aliases in
``ALIASES`` (``settling`` = settling_time [s], ``peak_moment`` = effort_max [N·m], …).
A member meets a spec only when its loop is stable, it has a model final value, it settles
within the run and every condition holds (a NaN metric, e.g. the overshoot of a response
with no step, fails its condition). The best member minimises the objective
(default: the settling time) among the members that meet the spec.
"""

import operator
import re

import numpy as np

from ..base.validation import ParameterError

#: The default spec: at most 5 % overshoot (and, as for every spec, stable and settled).
DEFAULT_SPEC = "overshoot<=5"
DEFAULT_OBJECTIVE = "settling_time"
ALIASES = {"settling": "settling_time", "rise": "rise_time", "peak_moment": "effort_max",
           "os": "overshoot", "sse": "steady_state_error"}
METRICS = ("overshoot", "undershoot", "peak", "peak_time", "rise_time", "settling_time", "iae", "ise",
           "itae", "effort_abs", "effort_sq", "effort_max", "steady_state_error", "y_final", "rms_error",
           "rms_moment", "saturated")
OPS = {"<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt}
#: Percentiles in the summary, and the metrics they are taken of.
PERCENTILES = (5, 50, 95)
SUMMARY_METRICS = (("overshoot", "overshoot [%]"), ("settling_time", "settling time [s]"),
                   ("effort_max", "peak moment [N·m]"), ("rms_error", "RMS error [rad]"),
                   ("rms_moment", "RMS moment [N·m]"), ("saturated", "saturated [% of the window]"))


def metric_name(text, what="--spec"):
    """Canonical metric name of ``text`` (an alias or a StepMetrics name)."""
    name = ALIASES.get(text.strip().lower(), text.strip().lower())
    if name not in METRICS:
        raise ParameterError(what, text, f"is not a metric ({', '.join(sorted(set(METRICS) | set(ALIASES)))})")
    return name


def parse_spec(text):
    """[(metric, op text, value)] from ``overshoot<=5,settling<=2`` ('': no condition). Refused in
    one line: a blank or empty condition, a VALUE that is not a finite number (1e400, nan, inf),
    and conditions that no value of a metric can meet together (overshoot>=5,overshoot<=3)."""
    conditions = []
    text = str(text)
    parts = [p.strip() for p in text.split(",")]
    if text and not all(parts):
        raise ParameterError("--spec", text, "has an empty condition: METRIC OP VALUE[,METRIC OP VALUE...] "
                                             "(e.g. overshoot<=5,settling<=2), or '' for none")
    for part in filter(None, parts):
        match = re.fullmatch(r"([A-Za-z_]+)\s*(<=|>=|<|>)\s*(\S+)", part)
        if not match:
            raise ParameterError("--spec", part, "must be METRIC OP VALUE with OP one of <=, <, >=, > "
                                 "(e.g. overshoot<=5,settling<=2)")
        try:
            value = float(match.group(3))
        except ValueError:
            value = None
        if value is None or not np.isfinite(value):
            raise ParameterError("--spec", part, "VALUE must be a finite number")
        conditions.append((metric_name(match.group(1)), match.group(2), value))
    _check_satisfiable(conditions, text)
    return conditions


def _check_satisfiable(conditions, text):
    """ParameterError when the conditions on one metric leave no value (a lower bound above an
    upper one, or equal with a strict one): every member would fail the spec."""
    for name in dict.fromkeys(n for n, _, _ in conditions):
        lower = max(((v, op == ">") for n, op, v in conditions if n == name and op in (">=", ">")), default=None)
        upper = min(((v, op == "<") for n, op, v in conditions if n == name and op in ("<=", "<")), default=None,
                    key=lambda bound: (bound[0], not bound[1]))  # (of equal values the strict one)
        if lower is None or upper is None:
            continue
        if lower[0] > upper[0] or (lower[0] == upper[0] and (lower[1] or upper[1])):
            raise ParameterError("--spec", text, f"no {name} meets {'>' if lower[1] else '>='} {lower[0]:g} and "
                                 f"{'<' if upper[1] else '<='} {upper[0]:g} together: every member would fail")


def meets(results, conditions):
    """Bool per member: stable, a model final value, settled, and every condition (NaN fails)."""
    ok = results["stable"] & np.isfinite(results["y_final"]) & results["settled"]
    for name, op, value in conditions:
        values = results[name]
        with np.errstate(invalid="ignore"):
            ok &= OPS[op](values, value) & np.isfinite(values)
    return ok


def best(results, ok, objective=DEFAULT_OBJECTIVE):
    """Index of the member minimising ``objective`` among ``ok`` (first on ties), or None."""
    score = np.where(ok & np.isfinite(results[objective]), results[objective], np.inf)
    if not np.isfinite(score).any():
        return None
    return int(np.argmin(score))


def summary(results, ok):
    """Counts, fraction meeting the spec and percentiles (of the members where a value exists)."""
    size = ok.size
    out = {"members": int(size), "stable": int(np.count_nonzero(results["stable"])),
           "settled": int(np.count_nonzero(results["settled"])), "meet_spec": int(np.count_nonzero(ok)),
           "fraction_meeting_spec": float(np.count_nonzero(ok) / size) if size else 0.0, "percentiles": {}}
    for name, _ in SUMMARY_METRICS:
        values = results[name][np.isfinite(results[name])]
        out["percentiles"][name] = ({f"p{p}": float(v) for p, v in zip(PERCENTILES, np.percentile(values, PERCENTILES))}
                                    | {"n": int(values.size)}) if values.size else {"n": 0}
    return out
