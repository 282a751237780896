"""The plan of one run of a scenario through the ROS nodes: what to start, with which
arguments, and how to judge what came back (ROS-free).

``plan_run`` reads the scenario file and makes a ``RunPlan``: the nodes (plant, pd_controller
when the file has its section, the recorder when a log is wanted), their ROS arguments, the
number of states the run must deliver, the keep-last depth that lets every state reach the
collector and when to give up (``Watch``: --timeout, or STALL seconds without a new state). A
layout executes it — ``runs.processes`` (one process per node) or ``runs.in_process`` (the
nodes composed in this process) — and returns a ``LoopResult``; ``RunPlan.complete`` says
whether that result holds the whole run.

Isolation: discovery is localhost-only unless ``discovery="subnet"`` (other hosts; their
nodes, named in ``external``, are waited for but not started here); the domain is
``domain_id``, else ROS_DOMAIN_ID from the environment, else one picked from the process id
(never 0). Every process loads the Fast DDS profile ``dds.resolve`` picks (by default the
shipped config/fastdds.xml: lost samples repaired within milliseconds).
"""

import math
import os
import sys
import time
from dataclasses import dataclass, field

from ..base import dds
from ..base.validation import ParameterError
from ..core import flight
from ..core.scenario import load_params
from ..core.sensor import Sensor
from ..sim.trajectory import Trajectory

#: pitch-sim run --discovery: ROS_AUTOMATIC_DISCOVERY_RANGE of the run's processes.
DISCOVERY = {"localhost": "LOCALHOST", "subnet": "SUBNET"}
#: Nodes of a run that may run on another host (``external``).
EXTERNAL_NODES = ("pd_controller", "recorder")


@dataclass
class LoopResult:
    """What a ROS run produced.

    trajectory: engine.Trajectory from the received states (t from header.stamp; moment[n]
    = effort of state n+1, i.e. the moment applied from t_n; NaN for the last sample).
    diagnostics: the plant's last /diagnostics key/values (strings).
    returncodes: {process name: exit code}. logs: {process name: captured output}.
    """

    trajectory: Trajectory
    diagnostics: dict
    returncodes: dict
    domain_id: int
    complete: bool
    logs: dict = field(default_factory=dict)
    stopped_by: int | None = None  # the signal that stopped the run early (SIGINT, SIGTERM, SIGHUP)
    others: list = field(default_factory=list)  # nodes already on the domain when the run began
    state_publishers: list = field(default_factory=list)  # pitch/state publishers, when more than one was seen
    gave_up: str | None = None  # why the layout stopped waiting (Watch.gave_up), None when it did not

    def problem(self, expected):
        """Why the run does not hold ``expected`` states, in one line naming the cause, or None."""
        got = self.trajectory.t.size
        if got == expected and not self.stopped_by:
            return None
        if self.stopped_by:
            import signal
            return f"stopped by {signal.Signals(self.stopped_by).name} after {got} of {expected} states"
        if len(self.state_publishers) > 1 or got > expected:
            who = ", ".join(self.state_publishers) or ", ".join(self.others) or "unknown nodes"
            return (f"received {got} of {expected} states: another loop runs on ROS_DOMAIN_ID={self.domain_id} "
                    f"(pitch/state publishers: {who}); run with --domain N for a free domain")
        return f"received {got} of {expected} states" + (f": {self.gave_up}" if self.gave_up else "")


#: Wall seconds without a new state after which a run is given up (a stalled loop); a loop that
#: progresses, however slowly (a loaded machine), runs to its end unless --timeout is given.
STALL = 30.0


class Watch:
    """When a layout stops waiting for states: ``timeout`` wall seconds in all (None: no limit)
    or STALL seconds in which the received count did not grow; ``gave_up`` says which, or None.
    ``clock``: wall seconds (time.monotonic)."""

    def __init__(self, timeout=None, stall=STALL, clock=time.monotonic):
        self.timeout, self.stall, self.clock = timeout, stall, clock
        self.start = self.since = clock()
        self.count, self.gave_up = -1, None

    def expired(self, count):
        """True (and ``gave_up`` set) when the run should stop waiting, with ``count`` received."""
        now = self.clock()
        if count != self.count:
            self.count, self.since = count, now
        if self.timeout is not None and now - self.start > self.timeout:
            self.gave_up = f"the run's --timeout of {self.timeout:g} s passed"
        elif now - self.since > self.stall:
            self.gave_up = f"no new state for {self.stall:g} s: the loop stalled (the run gives up after that long)"
        return self.gave_up is not None


def pick_domain_id(domain_id=None):
    """The domain to use: argument, else ROS_DOMAIN_ID, else 21–99 from the PID (not 0)."""
    if domain_id is None and os.environ.get("ROS_DOMAIN_ID", "").strip():
        domain_id = int(os.environ["ROS_DOMAIN_ID"])
    if domain_id is None:
        domain_id = 21 + os.getpid() % 79
    if not 0 <= int(domain_id) <= 232:
        raise ParameterError("domain_id", domain_id, "must be in [0, 232]")
    return int(domain_id)


def set_network(env, discovery="localhost", profile=None):
    """Put the discovery range (a key of ``DISCOVERY``) and the Fast DDS profile (a path; ''
    for Fast DDS's defaults; None leaves it as it is) into the environment mapping ``env``."""
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = DISCOVERY[discovery]
    env.pop("ROS_LOCALHOST_ONLY", None)
    if profile is not None:
        dds.apply(env, profile)
    return env


def ros_environment(domain_id, discovery="localhost", profile=None):
    """Environment of the child processes: the domain, the discovery range and the Fast DDS
    profile (``set_network``)."""
    env = set_network(dict(os.environ), discovery, profile)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def ros_args(params_file=None, params=None, remaps=None):
    """ROS arguments: ``--params-file`` then ``-p name:=value`` overrides and ``-r from:=to``."""
    args = ["--params-file", str(params_file)] if params_file else []
    for name, value in (params or {}).items():
        if isinstance(value, bool):
            value = str(value).lower()
        elif isinstance(value, (list, tuple)):
            value = "[" + ",".join(str(v) for v in value) + "]"
        args += ["-p", f"{name}:={value}"]
    for src, dst in (remaps or {}).items():
        args += ["-r", f"{src}:={dst}"]
    return args


def node_module(module):
    """argv start of a node executable run as ``python -m pitch_sim.nodes.<module> --ros-args``."""
    return [sys.executable, "-m", f"pitch_sim.nodes.{module}", "--ros-args"]


def node_command(module, params_file, params=None, remaps=None):
    """argv of one node process with a params file, ``-p`` overrides and ``-r`` remaps."""
    return [*node_module(module), *ros_args(params_file, params, remaps)]


def recorder_params(record, params_file, closed_loop=True):
    """Parameters of the recorder writing the log ``record`` (a .mcap path; empty or None: the
    recorder's default name; the scenario file goes into its 'pitch_sim' metadata). It
    subscribes to pitch/state (which starts the plant) only once /clock and pitch/moment are
    matched."""
    wait = ["/clock", "pitch/moment"] if closed_loop else ["/clock"]
    return {**({"output": str(record)} if record else {}), "scenario": str(params_file), "wait_for_publishers": wait}


def controller_remaps(control_period):
    """The controller's remaps: at ``control_period`` > 1 it answers pitch/sample (the state at
    each control instant), not every pitch/state."""
    return {"pitch/state": "pitch/sample"} if int(control_period) > 1 else {}


@dataclass
class RunPlan:
    """One run of a scenario file through the nodes: what each layout needs."""

    scenario_path: object
    dt: float
    n_steps: int
    closed_loop: bool
    domain: int
    plant_params: dict  # -p overrides of the plant
    controller_remaps: dict  # pitch/state -> pitch/sample when control_period > 1
    depth: int  # keep-last depth of pitch/state for the collector (the run length)
    timeout: float | None  # wall seconds before giving up (--timeout; None: no limit but STALL)
    discovery: str = "localhost"  # a key of DISCOVERY
    profile: str = ""  # Fast DDS XML profile path ('': Fast DDS defaults)
    external: tuple = ()  # nodes of EXTERNAL_NODES started elsewhere (waited for, not started)
    record: object = None  # MCAP log of the recorder (None: no recorder; '': its default name)
    truth: bool = False  # the sensor model is on: pitch/truth is the true state (the collector's topic)
    commands: bool = False  # the collector also takes pitch/moment (asked for, and a flight-like model on)

    @property
    def expected_states(self):
        """States a complete run delivers: n_steps + 1 (t_0 … t_N)."""
        return self.n_steps + 1

    def recorder_here(self):
        """True when this machine starts the recorder."""
        return self.record is not None and "recorder" not in self.external

    def controller_here(self):
        """True when this machine starts pd_controller."""
        return self.closed_loop and "pd_controller" not in self.external

    def state_subscribers(self, observers=1):
        """pitch/state subscribers the plant waits for: the controller and the recorder wherever
        they run, plus ``observers`` (pitch-sim run's collector)."""
        return observers + int(self.closed_loop) + int(self.record is not None)

    @property
    def collected_topic(self):
        """The topic of the true state: pitch/truth with the sensor model on, else pitch/state."""
        return "pitch/truth" if self.truth else "pitch/state"

    def controller_args(self):
        """ROS arguments of pd_controller."""
        return ros_args(self.scenario_path, remaps=self.controller_remaps)

    def recorder_args(self):
        """ROS arguments of the recorder."""
        return ros_args(params=recorder_params(self.record, self.scenario_path, self.closed_loop))

    def plant_args(self, observers=1):
        """ROS arguments of the plant (the scenario file, the overrides, the subscribers to wait for)."""
        return ros_args(self.scenario_path, {**self.plant_params, "state_subscribers": self.state_subscribers(observers)})

    def processes(self):
        """[(name, argv)] of the node processes this machine starts, the plant first."""
        out = [("plant", [*node_module("plant"), *self.plant_args()])]
        if self.controller_here():
            out.append(("pd_controller", [*node_module("pd_controller"), *self.controller_args()]))
        if self.recorder_here():
            out.append(("recorder", [*node_module("recorder"), *self.recorder_args()]))
        return out

    def complete(self, result):
        """True when ``result`` (a LoopResult) holds every state of the run."""
        return result.trajectory.t.size == self.expected_states


def check_network(discovery, external, composed=False):
    """The ``external`` node names as a tuple; ParameterError for an unknown discovery range or
    node, or external nodes with the composed layout."""
    if discovery not in DISCOVERY:
        raise ParameterError("discovery", discovery, f"must be one of {', '.join(DISCOVERY)}")
    external = tuple(external)
    for name in external:
        if name not in EXTERNAL_NODES:
            raise ParameterError("external", name, f"must be one of {', '.join(EXTERNAL_NODES)}")
    if composed and external:
        raise ParameterError("external", ",".join(external), "cannot be used with composed (every node runs "
                             "in this process)")
    return external


def plan_run(scenario_path, domain_id=None, extra_plant_params=None, timeout=None, controller=True,
             discovery="localhost", profile=None, external=(), composed=False, record=None, commands=False):
    """The RunPlan of ``runs.loop.run_loop``'s arguments; this process gets the same discovery
    range and Fast DDS profile (for the in-process collector)."""
    external = check_network(discovery, external, composed)
    profile = dds.resolve(profile)
    plant_values, controller_values = load_params(scenario_path)
    plant_values = {**plant_values, **(extra_plant_params or {})}
    dt = float(plant_values.get("dt", 0.001))
    duration = float(plant_values.get("duration", 0.0))
    if not (duration > 0 and math.isfinite(duration)):
        raise ParameterError("duration", duration, "must be > 0 for a run through ROS processes")
    n_steps = int(round(duration / dt))
    closed_loop = controller and controller_values is not None
    domain = pick_domain_id(domain_id)
    if domain_id is None and not os.environ.get("ROS_DOMAIN_ID", "").strip():
        print(f"pitch_sim: ROS_DOMAIN_ID={domain} (picked; {discovery} discovery)", file=sys.stderr)
    set_network(os.environ, discovery, profile)
    plant_params = dict(extra_plant_params or {})
    if not closed_loop:
        plant_params["command_publishers"] = 0
    # Every state must reach the collector (and recorder) even when they lag: depth = run length.
    depth = max(10, min(n_steps + 1, 1_000_000))
    plant_params.setdefault("qos_depth", depth)
    plant_params.setdefault("linger", 0.0)  # every subscriber is known: end when the run does
    remaps = controller_remaps(plant_values.get("control_period", 1))
    truth = Sensor.wanted({**flight.defaults(), **plant_values})
    commands = commands and closed_loop and flight.FlightModels.from_params(plant_values, dt, probe=True) is not None
    return RunPlan(scenario_path, dt, n_steps, closed_loop, domain, plant_params, remaps, depth, timeout,
                   discovery, profile, external, record, truth, commands)
