"""A scenario: plant, input profile, optional PD controller, initial state, Δt, duration.

Scenario files are ROS 2 parameter files (``--params-file`` layout), so the same file runs
the nodes and the offline engine::

    plant:
      ros__parameters: {inertia: 1.0, damping: 0.5, stiffness: 2.0, dt: 0.001,
                        duration: 6.0, input: {type: step, time: 2.0, magnitude: 1.0}}
    pd_controller:              # omit for an open-loop run (then command_publishers: 0)
      ros__parameters: {kp: 4.0, kd: 1.0}

Without a pd_controller section the plant still waits for ``command_publishers`` (default 1)
command publishers: such a file describes a loop closed by an external controller that
pitch_sim does not know (``Scenario.external_controller``); with ``command_publishers: 0``
it is open loop.

Nested mappings flatten to dotted names (``input.type``), as ROS does; a ``/**`` section
applies to every node.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from . import parameters
from .closed_loop import control_period_steps
from .control import PDController
from .inputs import Zero, describe_input, make_input
from .model import PitchPlant
from .validation import ParameterError, positive

PLANT_NODE = "plant"
CONTROLLER_NODE = "pd_controller"


def flatten(mapping, prefix=""):
    """{'input': {'type': 'step'}} -> {'input.type': 'step'} (ROS params-file semantics)."""
    out = {}
    for key, value in (mapping or {}).items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def _check_names(node, values, table):
    known = {p.name for p in table} | {"use_sim_time"}
    for name in values:
        if name not in known:
            raise ParameterError(f"{node}.{name}", values[name],
                                 f"is not a parameter of the {node} node (known: {', '.join(sorted(known))})")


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


def load_params(path):
    """(plant values, controller values or None) as flat dicts from a ROS 2 params file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise ParameterError("scenario", str(path), "file does not exist") from None
    except yaml.YAMLError as exc:
        raise ParameterError("scenario", str(path), f"is not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ParameterError("scenario", str(path), "must be a mapping of node names")
    common = flatten((data.get("/**") or {}).get("ros__parameters"))

    def section(node):
        for key in (node, f"/{node}"):
            if key in data:
                values = {**common, **flatten((data[key] or {}).get("ros__parameters"))}
                values.pop("use_sim_time", None)
                return values
        return None

    plant_values = section(PLANT_NODE)
    if plant_values is None:
        raise ParameterError("scenario", str(path), f"has no '{PLANT_NODE}: ros__parameters:' section")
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

    @classmethod
    def from_params(cls, plant_values, controller_values=None, name="scenario"):
        """Build from flat parameter mappings (plant node, controller node or None)."""
        table = parameters.defaults(parameters.PLANT)
        _check_names(PLANT_NODE, plant_values, parameters.PLANT)
        v = {**table, **plant_values}
        plant = PitchPlant(v["inertia"], v["damping"], v["stiffness"], bool(v["allow_unstable"]))
        controller = None
        if controller_values is not None:
            _check_names(CONTROLLER_NODE, controller_values, parameters.CONTROLLER)
            cv = {**parameters.defaults(parameters.CONTROLLER), **controller_values}
            cv.pop("qos_depth")
            controller = PDController(**cv)
        duration = float(v["duration"])
        return cls(plant=plant, inputs=input_from_params(v), controller=controller,
                   theta0=float(v["theta0"]), q0=float(v["q0"]), dt=positive("dt", v["dt"]),
                   duration=duration, name=name, control_period=control_period_steps(v["control_period"]),
                   external_controller=controller is None and int(v["command_publishers"]) >= 1)

    @classmethod
    def from_yaml(cls, path):
        """Load a scenario from a ROS 2 params file (see module doc)."""
        plant_values, controller_values = load_params(path)
        return cls.from_params(plant_values, controller_values, name=Path(path).stem)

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
                **input_to_params(self.inputs),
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
        def clean(values):
            return {k: v for k, v in values.items() if not (isinstance(v, float) and math.isinf(v))}
        data = {PLANT_NODE: {"ros__parameters": clean(self.plant_params())}}
        if self.controller is not None:
            data[CONTROLLER_NODE] = {"ros__parameters": clean(self.controller_params())}
        return yaml.safe_dump(data, sort_keys=False)
