"""Run a scenario through real ROS processes (plant, controller, optional recorder).

``run_loop(scenario_path)`` starts each node as its own process (``python -m
pitch_sim.nodes.<node> --ros-args --params-file <scenario>``), collects every
``pitch/state`` in this process, stops the children cleanly (SIGINT, wait, then SIGKILL)
and returns a ``LoopResult`` with the trajectory in the engine's convention.

Isolation: discovery is always localhost-only; the domain is ``domain_id``, else
ROS_DOMAIN_ID from the environment, else one picked from the process id (never 0).
"""

import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field

import numpy as np

from .engine import Trajectory
from .scenario import load_params
from .validation import ParameterError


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


def ros_environment(domain_id):
    """Environment of the child processes: the domain and localhost-only discovery."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def node_command(module, params_file, params=None):
    """argv of one node process with a params file and ``-p name:=value`` overrides."""
    args = [sys.executable, "-m", f"pitch_sim.nodes.{module}", "--ros-args", "--params-file", str(params_file)]
    for name, value in (params or {}).items():
        if isinstance(value, bool):
            value = str(value).lower()
        elif isinstance(value, (list, tuple)):
            value = "[" + ",".join(str(v) for v in value) + "]"
        args += ["-p", f"{name}:={value}"]
    return args


def recorder_processes(record, params_file, closed_loop=True):
    """[(name, argv, subscribes to pitch/state)] of the recorder writing the log ``record``
    (a .mcap path; the scenario file goes into its 'pitch_sim' metadata). It subscribes to
    pitch/state (which starts the plant) only once /clock and pitch/moment are matched."""
    wait = ["/clock", "pitch/moment"] if closed_loop else ["/clock"]
    params = {"output": str(record), "scenario": str(params_file), "wait_for_publishers": wait}
    return [("recorder", node_command("recorder", params_file, params), True)]


class _Collector:
    """In-process subscriber of pitch/state and /diagnostics on its own rclpy context."""

    def __init__(self, domain_id, depth):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState

        from .nodes import topics

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("pitch_sim_collector", context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.stamps, self.theta, self.q, self.effort = [], [], [], []
        self.diagnostics = {}
        self.node.create_subscription(JointState, topics.STATE, self._on_state, topics.qos(depth))
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 10)
        self.node.create_timer(0.1, lambda: None)

    def _on_state(self, msg):
        s = msg.header.stamp
        self.stamps.append(s.sec * 1_000_000_000 + s.nanosec)
        self.theta.append(msg.position[0])
        self.q.append(msg.velocity[0])
        self.effort.append(msg.effort[0] if len(msg.effort) else math.nan)

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.hardware_id == "pitch_sim":
                self.diagnostics = {kv.key: kv.value for kv in status.values}

    def spin_once(self):
        """Handle one event; the 0.1 s timer bounds the wait without a timer per call."""
        self.executor.spin_once()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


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


def run_loop(scenario_path, *, domain_id=None, extra_plant_params=None, timeout=None, record=None,
             controller=True, verbose=False):
    """Run ``scenario_path`` (a ROS params file) through plant + controller processes.

    extra_plant_params: {name: value} passed to the plant with ``-p``. timeout: wall seconds
    before giving up (default: generous for the scenario's mode). controller: False runs
    open loop even if the file has a pd_controller section. Returns a LoopResult.
    """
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
        print(f"pitch_sim: ROS_DOMAIN_ID={domain} (picked; localhost discovery)", file=sys.stderr)
    env = ros_environment(domain)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_LOCALHOST_ONLY", None)

    processes = []
    if closed_loop:
        processes.append(("pd_controller", node_command("pd_controller", scenario_path), True))
    if record is not None:
        processes.extend(recorder_processes(record, scenario_path, closed_loop))
    plant_params = dict(extra_plant_params or {})
    plant_params["state_subscribers"] = 1 + sum(1 for _, _, subscribes in processes if subscribes)
    if not closed_loop:
        plant_params["command_publishers"] = 0
    # Every state must reach the collector (and recorder) even when they lag: depth = run length.
    depth = max(10, min(n_steps + 1, 1_000_000))
    plant_params.setdefault("qos_depth", depth)
    processes.insert(0, ("plant", node_command("plant", scenario_path, plant_params), False))
    if timeout is None:
        rtf = float(plant_values.get("real_time_factor", 0.0))
        if plant_values.get("mode") == "realtime":
            timeout = 30.0 + duration / (rtf if rtf > 0 else 1.0)
        else:
            timeout = 30.0 + n_steps * 2e-3 + (duration / rtf if rtf > 0 else 0.0)

    collector = _Collector(domain, depth)
    children, outputs, logs = {}, {}, {}
    try:
        for name, argv, _ in processes:
            outputs[name] = tempfile.TemporaryFile()
            children[name] = subprocess.Popen(argv, env=env, stdout=outputs[name],
                                              stderr=subprocess.STDOUT)
            if verbose:
                print(f"started {name} (pid {children[name].pid})", file=sys.stderr)
        deadline = time.monotonic() + timeout
        last = None
        while time.monotonic() < deadline:
            collector.spin_once()
            if collector.stamps and round(collector.stamps[-1] * 1e-9 / dt) >= n_steps:
                last = last or time.monotonic()
                if collector.diagnostics.get("mode") == "finished" or time.monotonic() - last > 2.0:
                    break
            if any(p.poll() is not None for p in children.values()):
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
        collector.close()

    theta = np.array(collector.theta)
    effort = np.array(collector.effort)
    moment = np.append(effort[1:], math.nan) if effort.size else effort
    trajectory = Trajectory(np.array(collector.stamps, dtype=float) / 1e9, theta,
                            np.array(collector.q), moment)
    complete = len(collector.stamps) == n_steps + 1
    return LoopResult(trajectory, collector.diagnostics, returncodes, domain, complete, logs)
