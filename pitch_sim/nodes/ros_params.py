"""ROS parameters declared from the ``pitch_sim.core.parameters`` tables, with validated live updates.

``ParameterSet(node, table, apply)`` declares every ``Param`` with a ParameterDescriptor
(description with unit and rule, FloatingPointRange/IntegerRange when both bounds are finite,
read-only when the table says it is not live). Numbers accept integers or floats
(``ros2 param set /plant inertia 2`` works). Every set request is checked against the
table and then by ``apply(values, changed)``; a ``ParameterError`` from either becomes
``SetParametersResult(successful=False, reason=...)`` and nothing changes.

Start values are checked the same way: rclpy's own refusals while declaring (a value out of
the descriptor's range, a wrong type) become the table's ``ParameterError`` naming the
parameter, the value and the rule, which the nodes' main turns into one line and exit 2.
A number that reached a node as a string (``ros2 param set`` reads YAML 1.1, where ``1e6`` is
a string) is refused with the spelling that works (``1.0e+6``).
"""

import math

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

from ..base.validation import ParameterError

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
          list: ParameterType.PARAMETER_STRING_ARRAY}


def descriptor(param):
    """ParameterDescriptor for one table entry."""
    kind = type(param.default)
    d = ParameterDescriptor(name=param.name, type=_TYPES[kind], description=param.describe(),
                            read_only=not param.live)
    bounded = math.isfinite(param.low) and math.isfinite(param.high)
    if kind is float:
        d.dynamic_typing = True
        if bounded:
            d.floating_point_range = [FloatingPointRange(from_value=float(param.low),
                                                         to_value=float(param.high))]
    elif kind is int and bounded:
        d.integer_range = [IntegerRange(from_value=int(param.low), to_value=int(param.high), step=1)]
    if param.choices:
        d.additional_constraints = f"one of: {', '.join(param.choices)}"
    return d


def yaml_float(text):
    """``text`` written as a float that YAML 1.1 (ros2 param set) reads as one, or None."""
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


def coerce(param, value):
    """``value`` checked against one table entry (type, range, choices); returns the clean value."""
    kind = type(param.default)
    if kind is float:
        if isinstance(value, str) and yaml_float(value) is not None:
            raise ParameterError(param.name, value, f"must be a number, not the string {value!r} "
                                 f"(YAML 1.1 reads that as text: write {yaml_float(value)})")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(param.name, value, "must be a number")
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not math.isinf(param.high)):
            raise ParameterError(param.name, value, "must be finite")
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(param.name, value, "must be an integer")
    elif kind is bool:
        if not isinstance(value, bool):
            raise ParameterError(param.name, value, "must be true or false")
    elif kind is str:
        if not isinstance(value, str):
            raise ParameterError(param.name, value, "must be a string")
    elif kind is list:
        value = [str(v) for v in value]
    if kind in (int, float) and not (param.low <= value <= param.high):
        raise ParameterError(param.name, value, f"must be in [{param.low:g}, {param.high:g}] {param.unit}".rstrip())
    if param.choices and value not in param.choices:
        raise ParameterError(param.name, value, f"must be one of {', '.join(param.choices)}")
    return value


class ParameterSet:
    """The node's table parameters: ``values`` holds the accepted ones (flat dotted names)."""

    def __init__(self, node, table, apply):
        self.node = node
        self.table = {p.name: p for p in table}
        self.apply = apply
        for p in table:
            try:
                node.declare_parameter(p.name, p.default, descriptor(p))
            except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
                # rclpy refused the start value (range or type); name the table's rule instead.
                override = getattr(node, "_parameter_overrides", {}).get(p.name)
                value = override.value if override is not None else None
                coerce(p, value)
                raise ParameterError(p.name, value, str(exc)) from None
        self.values = {}
        for name, p in self.table.items():
            self.values[name] = coerce(p, node.get_parameter(name).value)
        apply(dict(self.values), set(self.values))
        node.add_on_set_parameters_callback(self._on_set)

    def __getitem__(self, name):
        return self.values[name]

    def _on_set(self, params):
        candidate = dict(self.values)
        changed = set()
        try:
            for p in params:
                if p.name not in self.table:
                    continue
                candidate[p.name] = coerce(self.table[p.name], p.value)
                changed.add(p.name)
            if changed:
                self.apply(candidate, changed)
        except ParameterError as exc:
            self.node.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self.values = candidate
        return SetParametersResult(successful=True)
