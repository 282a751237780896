"""ROS parameters declared from the ``pitch_sim.core.parameters`` tables, with validated live updates.

``ParameterSet(node, table, apply)`` declares every ``Param`` with a ParameterDescriptor
(description with unit and rule, FloatingPointRange/IntegerRange when both bounds are finite,
"Start-up only" in the description when the table says it is not live). Parameters keep their
declared type: an integer given for a real parameter (``ros2 param set /plant inertia 2``,
``inertia: 2`` in a params file) is stored as the double 2.0, so ``ros2 param describe`` keeps
saying double.
Every set request is checked against the table and then by ``apply(values, changed)``; a
``ParameterError`` from either becomes ``SetParametersResult(successful=False, reason=...)``
with the table's one format — ``inertia=-1.0 is invalid: must be in [1e-09, 1e+09] kg·m²`` —
the node logs it, and nothing changes. rclpy's own checks (type, range) run before a node's
set-callback and would answer first in their own words, so the table's rules are applied in
the pre-set callback: a refused value is replaced there by the current one (which passes
rclpy's checks) and the set-callback then refuses the request with the table's reason.

Start values are checked the same way: rclpy's own refusals while declaring (a value out of
the descriptor's range, a wrong type) become the table's ``ParameterError`` naming the
parameter, the value and the rule, which the nodes' main turns into one line and exit 2.
A start-up parameter is not an rclpy read-only one (whose refusal, "Trying to set a read-only
parameter", names neither the value nor the remedy): a change of it is refused in the same
format — ``qos_depth=5 is invalid: qos_depth is a start-up parameter (read-only while the node
runs); restart the node with -p qos_depth:=5`` — and setting it to the value it has is accepted
(``ros2 param load`` of a dump). A number that reached a node as a string (``ros2 param set``
reads YAML 1.1, where ``1e6`` is a string) is refused with the spelling that works (``1.0e+6``).
"""

import math

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterUninitializedException)
from rclpy.parameter import Parameter

from ..base.validation import ParameterError, advice, ros_setting, yaml_float

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
          list: ParameterType.PARAMETER_STRING_ARRAY}


def descriptor(param):
    """ParameterDescriptor for one table entry."""
    kind = type(param.default)
    # Start-up parameters are not rclpy read-only (its refusal names neither the value nor the
    # remedy): ParameterSet refuses a change in the one format; the description says it.
    text = param.describe() if param.live else (f"{param.describe()} Start-up only: read-only while the node "
                                                f"runs (restart it with -p {param.name}:=VALUE).")
    d = ParameterDescriptor(name=param.name, type=_TYPES[kind], description=text)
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
        raise ParameterError(param.name, value, f"must be in {param.range_text()} {param.unit}".rstrip())
    if param.choices and value not in param.choices:
        raise ParameterError(param.name, value, f"must be one of {', '.join(param.choices)}")
    return value


class ParameterSet:
    """The node's table parameters: ``values`` holds the accepted ones (flat dotted names);
    ``on_change(values)`` is called after every accepted change."""

    def __init__(self, node, table, apply, on_change=None):
        self.node = node
        self.table = {p.name: p for p in table}
        self.apply = apply
        self.on_change = on_change
        self._refused = None  # the table's reason for the request being set (pre-set callback)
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
        retyped = []
        for name, p in self.table.items():
            try:
                value = node.get_parameter(name).value
            except ParameterUninitializedException:  # ('-p remap:=[]': rcl gives an empty list no type)
                value = type(p.default)() if isinstance(p.default, (list, tuple)) else None
            self.values[name] = coerce(p, value)
            if type(value) is not type(self.values[name]) and type(p.default) is float:
                retyped.append(Parameter(name, Parameter.Type.DOUBLE, self.values[name]))
        with advice(ros_setting):
            apply(dict(self.values), set(self.values))
        if retyped:  # an integer start value (``inertia: 2``) is stored as the double it means
            node.set_parameters(retyped)
        node.add_pre_set_parameters_callback(self._pre_set)
        node.add_on_set_parameters_callback(self._on_set)

    def __getitem__(self, name):
        return self.values[name]

    def _check(self, entry, value):
        """``value`` for one parameter of a set request, or ParameterError: the table's rules,
        and a start-up parameter keeps its value while the node runs (module doc)."""
        with advice(ros_setting):
            value = coerce(entry, value)
        if not entry.live and value != self.values[entry.name]:
            raise ParameterError(entry.name, value, f"{entry.name} is a start-up parameter (read-only while the "
                                 f"node runs); restart the node with {ros_setting(entry.name, value)}")
        return value

    def _pre_set(self, params):
        """Integers for real parameters become doubles; a value the table refuses is replaced by
        the current one and its reason kept for ``_on_set`` (module doc)."""
        self._refused = None
        out = []
        for p in params:
            entry = self.table.get(p.name)
            if entry is None:
                out.append(p)
                continue
            try:
                value = self._check(entry, p.value)
            except ParameterError as exc:
                self._refused = self._refused or str(exc)
                out.append(Parameter(p.name, Parameter.Type.from_parameter_value(self.values[p.name]),
                                     self.values[p.name]))
                continue
            if type(entry.default) is float and type(p.value) is not float:
                out.append(Parameter(p.name, Parameter.Type.DOUBLE, value))
            else:
                out.append(p)
        return out

    def _on_set(self, params):
        candidate = dict(self.values)
        changed = set()
        try:
            if self._refused:
                raise _Refused(self._refused)
            for p in params:
                if p.name not in self.table:
                    continue
                value = self._check(self.table[p.name], p.value)
                if value == self.values[p.name] and not self.table[p.name].live:
                    continue  # (a start-up parameter set to the value it has: ros2 param load of a dump)
                candidate[p.name] = value
                changed.add(p.name)
            if changed:
                with advice(ros_setting):
                    self.apply(candidate, changed)
        except (ParameterError, _Refused) as exc:
            self._refused = None
            self.node.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self.values = candidate
        if changed and self.on_change is not None:
            self.on_change(dict(self.values))
        return SetParametersResult(successful=True)


class _Refused(Exception):
    """A request the pre-set callback found against the table (its text is the reason)."""


def params_files(node_kwargs, argv=None):
    """The ``--params-file`` paths a node was started with: its own ``cli_args`` and, unless it
    ignores them, the process's ROS arguments (``sys.argv``)."""
    import sys

    args = list(node_kwargs.get("cli_args") or [])
    if node_kwargs.get("use_global_arguments", True):
        args += list(sys.argv if argv is None else argv)
    return [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--params-file"]


def check_params_files(files):
    """Each ``--params-file`` read by pitch-sim's loader too (``core.params_yaml``): what it
    refuses — an explicit tag (``kp: !!str 4``, text for rcl, a number for YAML), a key twice, a
    YAML-1.1 number — is a ParameterError naming the file and the line, so one file is refused by
    the node and by pitch-sim alike instead of meaning two things. A file that cannot be read is
    left to rcl (it has read it already)."""
    from pathlib import Path

    from ..core import params_yaml

    for path in files:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            continue
        params_yaml.load(text, str(path))


class Announcement:
    """A loop node's current parameters on ``pitch/parameters`` (module ``topics``): one
    std_msgs/String of JSON ``{"node": fully qualified name, "params_files": [...],
    "parameters": {name: value}}`` (infinite limits as JSON ``Infinity``), transient local with
    a history of ``topics.PARAMETERS_HISTORY`` (1000) announcements, so a recorder that comes
    later still gets every one — the values at start and each live change, in order. Published
    at start and after every accepted change; a log then holds the scenario that really ran, also
    when the nodes were started by hand, and a live retune as one."""

    def __init__(self, node, files=()):
        from std_msgs.msg import String

        from . import topics

        self.node, self.files = node, list(files)
        check_params_files(self.files)  # (before the parameters are declared)
        self._msg = String()
        self.publisher = node.create_publisher(String, topics.PARAMETERS, topics.writer_qos(topics.PARAMETERS_HISTORY))

    def publish(self, values):
        import json

        name = self.node.get_fully_qualified_name()
        self._msg.data = json.dumps({"node": name, "params_files": self.files, "parameters": values})
        self.publisher.publish(self._msg)


class LoopPeers:
    """The parameters the other node of the loop announced (``Announcement``): the plant for the
    controller, pd_controller for the plant, in the node's namespace. ``values`` is None until
    one arrives; ``on_change(values)`` is called with each new one."""

    def __init__(self, node, peer, on_change=None):
        from std_msgs.msg import String

        from . import topics

        ns = node.get_namespace().rstrip("/")
        self.peer, self.values, self.on_change = f"{ns}/{peer}", None, on_change
        node.create_subscription(String, topics.PARAMETERS, self._on_message, topics.observer_qos(10))

    def _on_message(self, msg):
        import json

        try:
            data = json.loads(msg.data)
            if data.get("node") != self.peer:
                return
            values = dict(data["parameters"])
        except (ValueError, TypeError, KeyError, AttributeError):
            return
        self.values = values
        if self.on_change is not None:
            self.on_change(values)
