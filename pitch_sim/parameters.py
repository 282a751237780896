"""The parameter tables of the plant and controller nodes: names, defaults, units, ranges.

One source of truth, ROS-free: the nodes declare their ROS parameters from these tables
(descriptors with ranges), and ``scenario`` reads the same names from YAML files written
in the ROS 2 ``--params-file`` layout, so one file drives ``ros2 run`` and the offline engine.
"""

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Param:
    """One node parameter. ``low``/``high`` bound numeric values; ``choices`` bound strings."""

    name: str
    default: object
    unit: str
    description: str
    low: float = -math.inf
    high: float = math.inf
    choices: tuple = ()
    live: bool = True

    def describe(self):
        """Human text for the ROS ParameterDescriptor: description, unit, rule."""
        rule = ""
        if self.choices:
            rule = f" One of: {', '.join(self.choices)}."
        elif self.low != -math.inf or self.high != math.inf:
            rule = f" Range [{self.low:g}, {self.high:g}]."
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.description}{unit}.{rule}"


INPUT_TYPES = ("none", "step", "pulse", "doublet", "sine", "chirp")

PLANT = (
    Param("inertia", 1.0, "kg·m²", "Moment of inertia I_yy about the pitch axis", 1e-9, 1e9),
    Param("damping", 0.5, "N·m·s/rad", "Damping coefficient c (negative only with allow_unstable)", -1e9, 1e9),
    Param("stiffness", 2.0, "N·m/rad", "Aerodynamic stiffness k (negative only with allow_unstable)", -1e9, 1e9),
    Param("allow_unstable", False, "", "Accept c < 0 or k < 0 (unstable airframe)"),
    Param("dt", 0.001, "s", "RK4 integration step", 1e-7, 1.0),
    Param("theta0", 0.0, "rad", "Initial pitch angle θ(0)", -1e3, 1e3),
    Param("q0", 0.0, "rad/s", "Initial pitch rate q(0)", -1e3, 1e3),
    Param("input.type", "none", "", "Input moment profile added to the command", choices=INPUT_TYPES),
    Param("input.time", 2.0, "s", "Input start time", 0.0, 1e9),
    Param("input.magnitude", 1.0, "N·m", "Input magnitude U0", -1e9, 1e9),
    Param("input.width", 0.5, "s", "Pulse width / doublet half-width", 1e-9, 1e9),
    Param("input.frequency", 1.0, "Hz", "Sine frequency / chirp start frequency", 0.0, 1e6),
    Param("input.frequency_end", 2.0, "Hz", "Chirp end frequency", 0.0, 1e6),
    Param("input.duration", 10.0, "s", "Chirp duration", 1e-9, 1e9),
    Param("control_period", 1, "", "Plant steps per controller update; the command is held in between "
          "(at m > 1 the control instants' states also go to pitch/sample)", 1, 1000000, live=False),
    Param("duration", 0.0, "s", "Simulated time to run, 0 = until stopped", 0.0, 1e9),
    Param("mode", "lockstep", "", "lockstep: wait for each command; realtime: fixed wall-clock schedule",
          choices=("lockstep", "realtime"), live=False),
    Param("real_time_factor", 0.0, "", "Sim seconds per wall second; 0 = as fast as possible in lockstep, 1 in realtime", 0.0, 1e6),
    Param("command_timeout", 1.0, "s", "Wall time to wait for a command before applying the timeout policy", 1e-6, 1e6),
    Param("timeout_policy", "hold", "", "Moment used when no command arrives in time", choices=("hold", "zero")),
    Param("moment_limit", math.inf, "N·m", "Largest accepted |command|", 1e-12, math.inf),
    Param("limit_policy", "refuse", "", "What to do with a command over moment_limit", choices=("refuse", "clamp")),
    Param("command_publishers", 1, "", "Command publishers to wait for before stepping (0 = open loop)", 0, 100, live=False),
    Param("state_subscribers", 1, "", "pitch/state (and pitch/sample) subscribers to wait for before stepping", 0, 100, live=False),
    Param("start_timeout", 10.0, "s", "Wall time to wait for those before starting anyway", 0.0, 1e6, live=False),
    Param("allowed_controllers", [""], "", "Node names whose commands are accepted; [''] = any"),
    Param("publish_clock", True, "", "Publish /clock (the plant owns simulation time)", live=False),
    Param("qos_depth", 10, "", "Keep-last depth of the reliable topics", 1, 1000000, live=False),
)

CONTROLLER = (
    Param("kp", 4.0, "N·m/rad", "Proportional gain Kp", -1e9, 1e9),
    Param("kd", 1.0, "N·m·s/rad", "Derivative gain Kd (on the measured rate q)", -1e9, 1e9),
    Param("theta_ref", 0.0, "rad", "Reference pitch angle θ_ref (initial; pitch/reference overrides)", -1e3, 1e3),
    Param("moment_limit", math.inf, "N·m", "Output saturation |u| ≤ limit", 1e-12, math.inf),
    Param("feedforward_stiffness", 0.0, "N·m/rad", "Feed-forward k_ff·θ_ref; set to k to remove the PD offset", -1e9, 1e9),
    Param("ki", 0.0, "N·m/(rad·s)", "Integral gain Ki (0 = plain PD)", 0.0, 1e9),
    Param("integral_limit", math.inf, "N·m", "Anti-windup bound on |Ki·∫e dt|", 1e-12, math.inf),
    Param("qos_depth", 10, "", "Keep-last depth of the reliable topics", 1, 1000000, live=False),
)


def defaults(table):
    """{name: default} of a table."""
    return {p.name: p.default for p in table}
