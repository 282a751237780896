"""Parameter validation with errors that name the parameter, the value and the rule, and
the error of an input file (a log) that cannot be used."""

import math


class LogError(ValueError):
    """A log that cannot be read or lacks what is needed; the text names the file, what is
    wrong and where."""


def shown(value):
    """``repr`` of a value for a message, numpy scalars and arrays as the Python numbers and
    lists they hold (``2.0``, not ``np.float64(2.0)``); long sequences are cut."""
    if hasattr(value, "tolist") and callable(value.tolist):  # numpy scalar or array
        value = value.tolist()
    if isinstance(value, (list, tuple)) and len(value) > 8:
        head = ", ".join(shown(v) for v in value[:6])
        return f"[{head}, … ({len(value)} values)]"
    if isinstance(value, list):
        return "[" + ", ".join(shown(v) for v in value) + "]"
    text = repr(value)
    return text if len(text) <= 200 else text[:197] + "..."


class ParameterError(ValueError):
    """A parameter value that breaks a stated rule."""

    def __init__(self, name, value, rule):
        self.name = name
        self.value = value
        self.rule = rule
        super().__init__(f"{name}={shown(value)} is invalid: {rule}")


def finite(name, value):
    """Return ``value`` as float; raise if it is not a finite real number."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a real number") from None
    if not math.isfinite(x):
        raise ParameterError(name, value, "must be finite")
    return x


def positive(name, value):
    """Return ``value`` as float; raise unless finite and > 0."""
    x = finite(name, value)
    if x <= 0.0:
        raise ParameterError(name, value, "must be > 0")
    return x


def non_negative(name, value):
    """Return ``value`` as float; raise unless finite and >= 0."""
    x = finite(name, value)
    if x < 0.0:
        raise ParameterError(name, value, "must be >= 0")
    return x


def positive_or_inf(name, value):
    """Return ``value`` as float; raise unless > 0 (``inf`` allowed, meaning no limit)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, "must be a real number") from None
    if math.isnan(x) or x <= 0.0:
        raise ParameterError(name, value, "must be > 0 (inf for no limit)")
    return x


def positive_int(name, value, rule="must be an integer >= 1"):
    """Return ``value`` as int; raise unless it is a whole number >= 1 (bools refused)."""
    try:
        whole = not isinstance(value, bool) and float(value) == int(value)
    except (TypeError, ValueError, OverflowError):
        whole = False
    if not whole or int(value) < 1:
        raise ParameterError(name, value, rule)
    return int(value)
