"""Shared fixtures. Tests that start ROS processes isolate themselves: one ROS_DOMAIN_ID per
test session (1–100, from the PID unless PITCH_SIM_TEST_DOMAIN is set) and localhost-only
discovery. Only processes started here are ended, by PID."""

import os
import subprocess
import sys
import time

import pytest

from pitch_sim.runs import plan as run_plan
from pitch_sim.runs.loop import run_loop
from pitch_sim.runs.processes import stop_process

DOMAIN_ID = int(os.environ.get("PITCH_SIM_TEST_DOMAIN", os.getpid() % 100 + 1))


def ros_environment():
    """Environment for ROS processes of this test session (runs.plan's, on DOMAIN_ID)."""
    return run_plan.ros_environment(DOMAIN_ID)


# In-process rclpy nodes (test probes) must use the same isolation as the child processes.
os.environ.update({k: v for k, v in ros_environment().items()
                   if k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "AMENT_PREFIX_PATH")})
os.environ.pop("ROS_LOCALHOST_ONLY", None)


class Processes:
    """Start child processes with the session's ROS environment; stop them by PID."""

    def __init__(self, tmp_path):
        self.tmp_path = tmp_path
        self.children = []

    def start(self, args, name=None, env=None):
        """Popen ``args`` (a list); stdout+stderr go to tmp_path/<name>.log."""
        name = name or os.path.basename(str(args[-1]))
        log = open(self.tmp_path / f"{name}.log", "wb")
        proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT,
                                env={**ros_environment(), **(env or {})})
        proc.log_path = self.tmp_path / f"{name}.log"
        self.children.append(proc)
        return proc

    def node(self, module, *ros_args, name=None, params_file=None, params=None):
        """Start ``python -m pitch_sim.nodes.<module>`` with --ros-args."""
        args = [sys.executable, "-m", f"pitch_sim.nodes.{module}", "--ros-args"]
        if params_file:
            args += ["--params-file", str(params_file)]
        for key, value in (params or {}).items():
            args += ["-p", f"{key}:={value}"]
        args += list(ros_args)
        return self.start(args, name=name or module)

    stop = staticmethod(stop_process)

    def stop_all(self):
        for proc in reversed(self.children):
            self.stop(proc)


@pytest.fixture
def processes(tmp_path):
    """Start ROS node processes for one test; all are stopped at teardown."""
    procs = Processes(tmp_path)
    yield procs
    procs.stop_all()


@pytest.fixture(scope="module")
def ros():
    """An rclpy context of this test module for in-process probes (the session's domain)."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


def wait_for(predicate, timeout=20.0, period=0.02):
    """Poll ``predicate`` until true or ``timeout`` s pass; return its last value."""
    deadline = time.monotonic() + timeout
    value = predicate()
    while not value and time.monotonic() < deadline:
        time.sleep(period)
        value = predicate()
    return value


@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """{scenario name: log path} of the ``pd`` and ``step_c0.5`` lockstep runs recorded
    through real plant, controller and recorder processes (as ``pitch-sim run`` does), once
    per session."""
    from pitch_sim.base.resources import config_path
    folder = tmp_path_factory.mktemp("runs")
    logs = {}
    for name in ("pd", "step_c0.5"):
        logs[name] = folder / f"{name}.mcap"
        result = run_loop(config_path(name), record=logs[name], domain_id=DOMAIN_ID)
        assert result.complete and all(code == 0 for code in result.returncodes.values()), result.logs
    return logs
