"""Run a scenario through the real ROS nodes (plant, controller, optional recorder).

``run_loop(scenario_path)`` starts each node as its own process (``python -m
pitch_sim.nodes.<node> --ros-args --params-file <scenario>``), collects every
``pitch/state`` in this process (``nodes.collector``), stops the children cleanly (SIGINT,
wait, then SIGKILL) and returns a ``LoopResult`` with the trajectory in the engine's
convention. ``run_loop(..., composed=True)`` composes the same nodes in this process instead
(``nodes.composed``).

Isolation: discovery is localhost-only unless ``discovery="subnet"`` (other hosts; their
nodes, named in ``external``, are waited for but not started here); the domain is
``domain_id``, else ROS_DOMAIN_ID from the environment, else one picked from the process id
(never 0). Every process loads the Fast DDS profile ``dds.resolve`` picks (by default the
shipped config/fastdds.xml: lost samples repaired within milliseconds).
"""

import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field

from . import dds
from .engine import Trajectory
from .scenario import load_params
from .validation import ParameterError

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


def node_command(module, params_file, params=None, remaps=None):
    """argv of one node process with a params file, ``-p`` overrides and ``-r`` remaps."""
    return [sys.executable, "-m", f"pitch_sim.nodes.{module}", "--ros-args",
            *ros_args(params_file, params, remaps)]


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


def stop_process(proc, sig=signal.SIGINT, timeout=10.0):
    """Send ``sig`` to one child, wait ``timeout`` s, then SIGKILL it if still alive; its code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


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
    timeout: float  # wall seconds before giving up
    discovery: str = "localhost"  # a key of DISCOVERY
    profile: str = ""  # Fast DDS XML profile path ('': Fast DDS defaults)
    external: tuple = ()  # nodes of EXTERNAL_NODES started elsewhere (waited for, not started)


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
             discovery="localhost", profile=None, external=(), composed=False):
    """The RunPlan of ``run_loop``'s arguments; this process gets the same discovery range and
    Fast DDS profile (for the in-process collector)."""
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
    remaps = controller_remaps(plant_values.get("control_period", 1))
    if timeout is None:
        rtf = float(plant_values.get("real_time_factor", 0.0))
        if plant_values.get("mode") == "realtime":
            timeout = 30.0 + duration / (rtf if rtf > 0 else 1.0)
        else:
            timeout = 30.0 + n_steps * 2e-3 + (duration / rtf if rtf > 0 else 0.0)
    return RunPlan(scenario_path, dt, n_steps, closed_loop, domain, plant_params, remaps, depth, timeout,
                   discovery, profile, external)


def run_loop(scenario_path, *, domain_id=None, extra_plant_params=None, timeout=None, record=None,
             controller=True, verbose=False, composed=False, discovery="localhost", profile=None,
             external=()):
    """Run ``scenario_path`` (a ROS params file) through the plant and controller nodes.

    Separate processes (default) or, with ``composed``, the nodes composed in this process.
    extra_plant_params: {name: value} passed to the plant with ``-p``. timeout: wall seconds
    before giving up (default: generous for the scenario's mode). controller: False runs
    open loop even if the file has a pd_controller section. record: MCAP path of a recorder.
    discovery: 'localhost' or 'subnet'; profile: Fast DDS XML (``dds.resolve``); external:
    nodes started on other hosts (``EXTERNAL_NODES``), waited for by the plant.
    Returns a LoopResult.
    """
    plan = plan_run(scenario_path, domain_id, extra_plant_params, timeout, controller, discovery, profile,
                    external, composed)
    if composed:
        from .nodes.composed import run_in_process
        return run_in_process(plan, record)
    return _run_processes(plan, record, verbose)


def _drain(executor, collector, count, idle=0.5):
    """Take queued states until ``count`` arrived or none came for ``idle`` s."""
    seen, since = collector.received(), time.monotonic()
    while collector.received() < count and time.monotonic() - since < idle:
        executor.spin_once(timeout_sec=0.05)
        if collector.received() != seen:
            seen, since = collector.received(), time.monotonic()


def _run_processes(plan, record, verbose):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from .nodes.collector import Collector

    processes = []
    if plan.closed_loop and "pd_controller" not in plan.external:
        processes.append(("pd_controller", node_command("pd_controller", plan.scenario_path,
                                                        remaps=plan.controller_remaps)))
    if record is not None and "recorder" not in plan.external:
        processes.append(("recorder", node_command(
            "recorder", plan.scenario_path, recorder_params(record, plan.scenario_path, plan.closed_loop))))
    outside = sum(1 for name in plan.external if name == "recorder" or plan.closed_loop)
    plant_params = {**plan.plant_params, "state_subscribers": 1 + len(processes) + outside}
    processes.insert(0, ("plant", node_command("plant", plan.scenario_path, plant_params)))
    env = ros_environment(plan.domain, plan.discovery, plan.profile)

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=plan.domain)
    collector = Collector(plan.depth, context=context)
    collector.create_timer(0.1, lambda: None)  # bounds spin_once() without a timer per call
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(collector)
    children, outputs, logs = {}, {}, {}
    try:
        for name, argv in processes:
            outputs[name] = tempfile.TemporaryFile()
            children[name] = subprocess.Popen(argv, env=env, stdout=outputs[name], stderr=subprocess.STDOUT)
            if verbose:
                print(f"started {name} (pid {children[name].pid})", file=sys.stderr)
        deadline = time.monotonic() + plan.timeout
        last = None
        while time.monotonic() < deadline:
            executor.spin_once()
            n = collector.last_step(plan.dt)
            if n is not None and n >= plan.n_steps:
                last = last or time.monotonic()
                if collector.diagnostics.get("mode") == "finished" or time.monotonic() - last > 2.0:
                    break
            if any(p.poll() is not None for p in children.values()):
                # The plant exits once every subscriber acknowledged its states: they are queued
                # here, not necessarily taken yet.
                _drain(executor, collector, plan.n_steps + 1)
                break
    finally:
        returncodes = {}
        # The recorder (started last) stops first: it drains its queues while the publishers
        # are still alive, so nothing they sent is lost with them.
        for name in reversed(list(children)):
            returncodes[name] = stop_process(children[name])
            outputs[name].seek(0)
            logs[name] = outputs[name].read().decode(errors="replace")
            outputs[name].close()
        executor.shutdown()
        collector.destroy_node()
        rclpy.try_shutdown(context=context)
    return LoopResult(collector.trajectory(), collector.diagnostics, returncodes, plan.domain,
                      collector.received() == plan.n_steps + 1, logs)
