"""A scenario: plant, input profile, optional PD controller, initial state, Δt, duration.

Scenario files are ROS 2 parameter files (``--params-file`` layout), so the same file runs
the nodes and the offline engine::

    /**/plant:                  # the node named plant, in any namespace
      ros__parameters: {inertia: 1.0, damping: 0.5, stiffness: 2.0, dt: 0.001,
                        duration: 6.0, input: {type: step, time: 2.0, magnitude: 1.0}}
    /**/pd_controller:          # omit for an open-loop run (then command_publishers: 0)
      ros__parameters: {kp: 4.0, kd: 1.0}

Without a pd_controller section the plant still waits for ``command_publishers`` (default 1)
command publishers: such a file describes a loop closed by an external controller that
pitch_sim does not know (``Scenario.external_controller``); with ``command_publishers: 0``
it is open loop.

Section keys are matched against a node's fully qualified name the way rcl does (rclpy
and rclcpp alike): a leading ``/`` is implied, ``/*`` stands for one namespace level and
``/**`` for any number (``/**`` alone: every node), keys may nest (``uav1: plant:``), and
where several sections set a parameter the last one in the file wins. ``load_params``
applies exactly that for a given namespace, so ``pitch-sim`` reads what the nodes get.
Nested mappings flatten to dotted names (``input.type``), as ROS does.
"""

import difflib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ..base.validation import ParameterError, positive
from . import flight, parameters, params_yaml
from .closed_loop import control_period_steps
from .control import PDController
from .inputs import Zero, describe_input, make_input
from .model import PitchPlant
from .params_yaml import Quoted

PLANT_NODE = "plant"
CONTROLLER_NODE = "pd_controller"


#: Most parameters a scenario may name (bounds the work on hostile or aliased YAML).
MAX_PARAMS = 1000


def flatten(mapping, prefix="", out=None):
    """{'input': {'type': 'step'}} -> {'input.type': 'step'} (ROS params-file semantics)."""
    out = {} if out is None else out
    for key, value in (mapping or {}).items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            flatten(value, name + ".", out)
        else:
            out[name] = value
        if len(out) > MAX_PARAMS:
            raise ParameterError("scenario", name, f"more than {MAX_PARAMS} parameters")
    return out


def _check_names(node, values, table):
    known = {p.name for p in table} | {"use_sim_time"}
    for name in values:
        if name not in known:
            raise ParameterError(f"{node}.{name}", values[name],
                                 f"is not a parameter of the {node} node (known: {', '.join(sorted(known))})")


def _check_values(node, values, table):
    """Each value of the type and in the range its table entry states (the same rules as the
    node's descriptors; rules that depend on several values, e.g. the stable Δt, are checked
    where the values are used)."""
    for p in table:
        if p.name not in values:
            continue
        value, name = values[p.name], f"{node}.{p.name}"
        if isinstance(value, Quoted) and not isinstance(p.default, str):
            raise ParameterError(name, str(value), f"is quoted (line {value.line}): ROS reads a quoted value as text; "
                                                   "write it without quotes")
        if isinstance(p.default, bool):
            if not isinstance(value, bool):
                raise ParameterError(name, value, "must be true or false")
        elif p.choices:
            if value not in p.choices:
                raise ParameterError(name, value, f"must be one of {', '.join(p.choices)}")
        elif isinstance(p.default, list):
            if not (isinstance(value, list) and all(isinstance(v, str) for v in value)):
                raise ParameterError(name, value, "must be a list of strings")
        elif isinstance(p.default, str):
            if not isinstance(value, str):
                raise ParameterError(name, value, "must be text")
        else:
            number = _number(value)
            if number is None:
                raise ParameterError(name, value, f"must be a number ({p.unit or 'no unit'})")
            if isinstance(p.default, int) and not isinstance(value, int):
                raise ParameterError(name, value, "must be a whole number (an integer parameter)")
            if not p.low <= (value if isinstance(value, int) else number) <= p.high:  # (an int exactly: 2^53 + 1)
                raise ParameterError(name, value, f"must be in {p.range_text()} {p.unit}".rstrip())


def _number(value):
    """float of a number (``params_yaml`` reads 1e-3 as a double, as ROS does); None for anything
    else (text, a quoted number) and NaN."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        number = float(value)
    except (ValueError, OverflowError):
        return None
    return None if math.isnan(number) else number


def input_from_params(values):
    """Build the input profile from flat ``input.*`` plant parameters."""
    kind = str(values.get("input.type", "none"))
    if kind in ("none", "zero"):
        return Zero()
    spec = {"type": kind}
    fields_by_type = {
        "step": ("time", "magnitude"), "pulse": ("time", "magnitude", "width"),
        "doublet": ("time", "magnitude", "width"), "sine": ("time", "magnitude", "frequency"),
        "chirp": ("time", "magnitude", "frequency", "frequency_end", "duration"),
    }
    if kind not in fields_by_type:
        raise ParameterError("input.type", kind, f"must be one of {', '.join(parameters.INPUT_TYPES)}")
    table = parameters.defaults(parameters.PLANT)
    for f in fields_by_type[kind]:
        spec[f] = values.get(f"input.{f}", table[f"input.{f}"])
    return make_input(spec)


def input_to_params(profile):
    """Inverse of ``input_from_params``: flat ``input.*`` parameters."""
    spec = describe_input(profile)
    return {f"input.{k}": v for k, v in spec.items()}


def nest(values):
    """Inverse of ``flatten``: {'input.type': 'step'} -> {'input': {'type': 'step'}}; infinite
    values are left out (the nodes' defaults are infinite where a limit is off)."""
    out = {}
    for name, value in values.items():
        if isinstance(value, float) and math.isinf(value):
            continue
        *parents, leaf = name.split(".")
        node = out
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = value
    return out


def params_document(plant_values, controller_values=None):
    """A scenario file's content ({section: {'ros__parameters': ...}}) with sections that apply in
    any namespace (``/**/plant``, ``/**/pd_controller``)."""
    data = {f"/**/{PLANT_NODE}": {"ros__parameters": nest(plant_values)}}
    if controller_values is not None:
        data[f"/**/{CONTROLLER_NODE}"] = {"ros__parameters": nest(controller_values)}
    return data


def _mapping(value, where, source):
    """``value`` as a mapping (None = empty); a ParameterError naming ``where`` otherwise."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ParameterError("scenario", source, f"{where} must be a mapping, not {type(value).__name__}")
    return value


def _sections(data, source, prefix=""):
    """(node key, flat parameters) of every ``ros__parameters`` section, in file order; a
    mapping without ``ros__parameters`` is a namespace level (``uav1: plant: ...``). A node
    name one typo away from the scenario's nodes is refused with the likely one."""
    nodes = (PLANT_NODE, CONTROLLER_NODE)
    for key, value in data.items():
        name = f"{prefix}/{str(key).strip('/')}" if prefix else "/" + str(key).lstrip("/")
        value = _mapping(value, repr(name), source)
        if "ros__parameters" not in value:
            yield from _sections(value, source, name)
            continue
        node = name.rsplit("/", 1)[-1]
        near = difflib.get_close_matches(node, nodes + ("**",), n=1, cutoff=0.75)
        if near and node not in nodes + ("**", "*"):
            raise ParameterError("scenario", source, f"section {key!r} is not a node of the scenario; "
                                                     f"did you mean {near[0]!r}? (nodes: {', '.join(nodes)}, /**)")
        for other in value:
            if other != "ros__parameters":
                raise ParameterError("scenario", source, f"{key}.{other} is not allowed: a node section holds "
                                                         "only 'ros__parameters'")
        yield name, flatten(_mapping(value["ros__parameters"], f"{key}.ros__parameters", source))


def key_matches(key, node_fqn):
    """True when the params-file section ``key`` applies to the node ``node_fqn`` (rcl's rule:
    ``/*`` one namespace level, ``/**`` any number of levels)."""
    pattern = r"(/\w+)*".join(r"(/\w+)".join(map(re.escape, piece.split("/*")))
                               for piece in key.split("/**"))
    return re.fullmatch(pattern, node_fqn) is not None


def load_params(path, namespace="/"):
    """(plant values, controller values or None) as flat dicts, as the nodes named ``plant`` and
    ``pd_controller`` in ``namespace`` get them from the params file ``path`` (module doc).

    The controller values are None (open loop) unless a section names ``pd_controller``
    itself (a ``/**`` section for every node does not)."""
    import stat

    from ..base.budget import MAX_PARAMS_FILE, human

    path = Path(path)
    try:
        info = path.stat()
        if stat.S_ISREG(info.st_mode) and info.st_size > MAX_PARAMS_FILE:
            raise ParameterError("scenario", str(path), f"is {human(info.st_size)}; a params file is at most "
                                                        f"{human(MAX_PARAMS_FILE)}")
        if not stat.S_ISREG(info.st_mode) and not stat.S_ISDIR(info.st_mode):
            raise ParameterError("scenario", str(path), "is not a regular file (a device, a pipe, …)")
        text = path.read_text()
    except FileNotFoundError:
        raise ParameterError("scenario", str(path), "file does not exist") from None
    except IsADirectoryError:
        raise ParameterError("scenario", str(path), "is a folder, not a params file") from None
    except UnicodeDecodeError as exc:
        raise ParameterError("scenario", str(path), f"is not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise ParameterError("scenario", str(path), f"cannot be read ({exc.strerror})") from None
    return params_from_text(text, str(path), namespace)


def params_from_text(text, source, namespace="/"):
    """``load_params`` of a params file's text; ``source`` names it in the errors."""
    data = params_yaml.load(text, source)
    sections = list(_sections(_mapping(data, "the file", source), source))
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""

    def section(node):
        values, named = {}, False
        for key, params in sections:
            if key_matches(key, f"{ns}/{node}"):
                values.update(params)
                named = named or key.rsplit("/", 1)[-1] == node
        values.pop("use_sim_time", None)
        return values if named else None

    plant_values = section(PLANT_NODE)
    if plant_values is None:
        raise ParameterError("scenario", source, f"has no section for the {PLANT_NODE} node in "
                             f"namespace {ns or '/'} (e.g. '/**/{PLANT_NODE}: ros__parameters:')")
    return plant_values, section(CONTROLLER_NODE)


@dataclass
class Scenario:
    """Everything one run needs. ``controller`` None means open loop (input profile only),
    unless ``external_controller``: a controller that is not pd_controller closes the loop."""

    plant: PitchPlant = field(default_factory=PitchPlant)
    inputs: object = field(default_factory=Zero)
    controller: PDController | None = None
    theta0: float = 0.0
    q0: float = 0.0
    dt: float = 0.001
    duration: float = 6.0
    name: str = "scenario"
    control_period: int = 1
    external_controller: bool = False
    flight: dict = field(default_factory=dict)  # the flight-like models' parameters that are on (core.flight)
    #: Live changes of the controller during a recorded run (``analysis.recorded_scenario``):
    #: ((t_from [s], t_either [s], PDController), ...) in time order — its gains from the state at
    #: t_from on; states from t_either up to it may have been answered with either (the change
    #: came while they waited). Empty for a scenario file.
    retunes: tuple = ()
    #: Live changes of the plant's model parameters (I, c, k, Δt, the flight-like models'), the same
    #: way: ((t_from [s], t_either [s], Scenario of the new plant parameters), ...); its plant, dt
    #: and flight apply from the state at t_from on. Empty for a scenario file.
    plant_retunes: tuple = ()

    @classmethod
    def from_params(cls, plant_values, controller_values=None, name="scenario"):
        """Build from flat parameter mappings (plant node, controller node or None)."""
        table = parameters.defaults(parameters.PLANT)
        _check_names(PLANT_NODE, plant_values, parameters.PLANT)
        _check_values(PLANT_NODE, plant_values, parameters.PLANT)
        v = {**table, **plant_values}
        plant = PitchPlant(v["inertia"], v["damping"], v["stiffness"], bool(v["allow_unstable"]))
        controller = None
        if controller_values is not None:
            _check_names(CONTROLLER_NODE, controller_values, parameters.CONTROLLER)
            _check_values(CONTROLLER_NODE, controller_values, parameters.CONTROLLER)
            cv = {**parameters.defaults(parameters.CONTROLLER), **controller_values}
            cv.pop("qos_depth")
            cv.pop("allow_unstable")  # (a node's guard on live changes, not part of the law)
            controller = PDController(**cv)
        duration = float(v["duration"])
        return cls(plant=plant, inputs=input_from_params(v), controller=controller,
                   theta0=float(v["theta0"]), q0=float(v["q0"]), dt=positive("dt", v["dt"]),
                   duration=duration, name=name, control_period=control_period_steps(v["control_period"]),
                   external_controller=controller is None and int(v["command_publishers"]) >= 1,
                   flight=flight.active(v))

    @classmethod
    def from_yaml(cls, path):
        """Load a scenario from a ROS 2 params file (see module doc)."""
        plant_values, controller_values = load_params(path)
        return cls.from_params(plant_values, controller_values, name=Path(path).stem)

    @classmethod
    def from_text(cls, text, name, source):
        """A scenario from a params file's text (e.g. the one recorded in a log); ``source``
        names it in errors."""
        plant_values, controller_values = params_from_text(text, source)
        return cls.from_params(plant_values, controller_values, name=name)

    @property
    def steps(self):
        """Number of RK4 steps: duration / dt, which must be a whole number (to 1e-9)."""
        if not (self.duration > 0 and math.isfinite(self.duration)):
            raise ParameterError("duration", self.duration, "must be > 0 and finite for an offline run")
        n = self.duration / self.dt
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise ParameterError("duration", self.duration, f"must be a whole number of steps of dt={self.dt}")
        return int(round(n))

    def plant_params(self):
        """Flat plant-node parameters reproducing this scenario."""
        return {"inertia": self.plant.inertia, "damping": self.plant.damping,
                "stiffness": self.plant.stiffness, "allow_unstable": self.plant.allow_unstable,
                "dt": self.dt, "theta0": self.theta0, "q0": self.q0, "duration": self.duration,
                "control_period": self.control_period,
                **input_to_params(self.inputs), **self.flight,
                **({} if self.controller is not None else {"command_publishers": int(self.external_controller)})}

    def controller_params(self):
        """Flat controller-node parameters, or None for open loop."""
        c = self.controller
        if c is None:
            return None
        return {"kp": c.kp, "kd": c.kd, "theta_ref": c.theta_ref, "moment_limit": c.moment_limit,
                "feedforward_stiffness": c.feedforward_stiffness, "ki": c.ki,
                "integral_limit": c.integral_limit}

    def to_yaml(self):
        """This scenario as a ROS 2 params file (text)."""
        return yaml.safe_dump(params_document(self.plant_params(), self.controller_params()),
                              sort_keys=False)
