"""Parameter validation with errors that name the parameter, the value and the rule, and
the error of an input file (a log) that cannot be used."""

import contextvars
import math
from contextlib import contextmanager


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
    if isinstance(value, bool):  # as a params file, ``-p`` and ``ros2 param set`` write it
        return "true" if value else "false"
    text = repr(value)
    return text if len(text) <= 200 else text[:197] + "..."


def yaml_float(text):
    """``text`` written as a float that YAML 1.1 (``-p``, ros2 param set) reads as one, or None."""
    try:
        x = float(text)
    except (TypeError, ValueError):
        return None
    if not math.isfinite(x):
        return ".nan" if math.isnan(x) else (".inf" if x > 0 else "-.inf")
    mantissa, _, exponent = repr(x).partition("e")
    if not exponent:
        return mantissa
    mantissa = mantissa if "." in mantissa else mantissa + ".0"
    return f"{mantissa}e{'' if exponent[0] in '+-' else '+'}{exponent}"


def ros_text(value):
    """``value`` as ``-p NAME:=…`` and ``ros2 param set`` read it back (YAML 1.1): true/false,
    floats with a dot (``1.0e+6``, ``.inf``), strings bare, lists in brackets."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return yaml_float(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(ros_text(v) for v in value) + "]"
    return str(value)


def ros_setting(name, value):
    """``-p NAME:=VALUE``: how a ROS node takes a parameter (``setting``)."""
    return f"-p {name}:={ros_text(value)}"


def scenario_setting(name, value):
    """``NAME: VALUE`` in a scenario file: the setting where a command has no option for it."""
    return f"{name}: {ros_text(value)} in the scenario's plant section"


def option_setting(name, value):
    """``--name`` (a flag set true) or ``--name VALUE``: pitch-sim's options of parameters
    (``commands.simulate``: the parameter's name, '_' and '.' written '-')."""
    flag = "--" + name.replace("_", "-").replace(".", "-")
    return flag if value is True else f"{flag} {ros_text(value)}"


#: How the tool that runs spells setting a parameter in advice (``setting``): the ROS nodes'
#: ``-p NAME:=VALUE`` unless a command line with its own options says otherwise (``advice``).
_SETTING = contextvars.ContextVar("pitch_sim_setting", default=ros_setting)


def setting(name, value):
    """The option that sets parameter ``name`` to ``value`` in the running tool, for advice in a
    message (``-p allow_unstable:=true`` in a node, ``--allow-unstable`` in pitch-sim)."""
    return _SETTING.get()(name, value)


@contextmanager
def advice(how):
    """Messages raised inside spell settings with ``how(name, value)`` (``setting``)."""
    token = _SETTING.set(how)
    try:
        yield
    finally:
        _SETTING.reset(token)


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
