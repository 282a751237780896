"""Shared fixtures. Tests that start ROS processes isolate themselves: one ROS_DOMAIN_ID per
test process — each pytest-xdist worker has its own, base + worker number, the base from
PITCH_SIM_TEST_DOMAIN or else from the test run — and localhost-only discovery. Only
processes started here are ended, by PID.

What many tests read and is costly to make (the recorded runs, the quick study) is made once
per test run, by the first worker that needs it (``shared``: a file lock, the others wait and
load it)."""

import fcntl
import hashlib
import os
import pickle
import shutil
import subprocess
import sys
import time

import pytest

from pitch_sim.base.message_codegen import skip_message_codegen
from pitch_sim.base.threads import single_blas_thread

single_blas_thread()  # (as the node executables and pitch-sim do; before numpy, inherited by the workers)
skip_message_codegen()  # (as they do; before rclpy's first message type)

from pitch_sim.runs import plan as run_plan  # noqa: E402
from pitch_sim.runs.processes import stop_process



def _domain():
    """This test process's ROS_DOMAIN_ID (module doc); at most 1 + 150 + workers ≤ 232."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    index = int(worker[2:]) if worker.startswith("gw") else 0
    if os.environ.get("PITCH_SIM_TEST_DOMAIN"):
        return int(os.environ["PITCH_SIM_TEST_DOMAIN"]) + index
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or str(os.getpid())
    return 1 + int(hashlib.sha1(run.encode()).hexdigest(), 16) % 150 + index


DOMAIN_ID = _domain()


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


class Streams:
    """How an in-process probe takes a high-rate stream (1 kHz states): from a private wait set
    over ``subscriptions``, every delivered message at once to its subscription's callback
    (topics.FastWait and topics.serve, as the recorder does), not one executor turn (≈ 0.2–0.5 ms of
    Python) per message; the executor still runs each round for the rest (diagnostics, service
    answers). ``gather`` [s]: how long an observer lets messages gather after a wake-up (0 for a
    probe in the loop, or one that notes when each message arrived)."""

    def __init__(self, node, subscriptions, gather=None):
        from pitch_sim.nodes import topics

        self.topics = topics
        self.gather = topics.BATCH if gather is None else gather
        self.takers = [(sub, lambda msg, info, cb=sub.callback: cb(msg)) for sub in subscriptions]
        self.fast = topics.FastWait(node, subscriptions)

    def turn(self, executor, deadline):
        """One round, ending within 20 ms or at ``deadline`` (time.monotonic)."""
        executor.spin_once(timeout_sec=0.0)
        if self.fast.wait(min(0.02, deadline - time.monotonic())):
            if self.gather:
                time.sleep(self.gather)
            for sub, take in self.takers:
                self.topics.serve(sub, take)

    def spin_until(self, executor, predicate, timeout):
        """Rounds until ``predicate()`` or ``timeout`` s; returns ``predicate()``."""
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            self.turn(executor, deadline)
        return predicate()


def shared(tmp_path_factory, key, build):
    """``build(folder)``'s value (picklable), made once per test run in ``folder``: the first
    worker that asks builds it under a lock, the others wait and load it. A build that failed
    is tried again by the next one to ask (and fails there the same way)."""
    return shared_all(tmp_path_factory, {key: build})[key]


def shared_all(tmp_path_factory, builds):
    """{key: value} of ``shared`` for every key of ``builds`` {key: build}: this worker builds
    each one no other worker is building, and waits only for the rest (two workers asking for
    the same set build it in parallel instead of one waiting for both)."""
    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "shared"
    root.mkdir(exist_ok=True)
    values = {}
    while len(values) < len(builds):
        waiting = [key for key in builds if key not in values]
        for key in waiting:
            with open(root / f"{key}.lock", "w") as lock:
                try:  # the last one left is waited for; the others only when free
                    fcntl.flock(lock, fcntl.LOCK_EX | (0 if key == waiting[-1] else fcntl.LOCK_NB))
                except BlockingIOError:
                    continue
                folder, done = root / key, root / key / "value.pickle"
                if done.exists():
                    values[key] = pickle.loads(done.read_bytes())
                    continue
                shutil.rmtree(folder, ignore_errors=True)
                folder.mkdir()
                values[key] = builds[key](folder)
                done.write_bytes(pickle.dumps(values[key]))
    return values


class CliRun:
    """What ``pitch-sim run NAME --record LOG --out DIR --no-plots`` gave: its exit code, output
    and files (``log``: the recording, ``out``: trajectory.csv and metrics.json)."""

    def __init__(self, folder, name, done):
        self.log, self.out = folder / f"{name}.mcap", folder / "out"
        self.returncode, self.stdout, self.stderr = done.returncode, done.stdout, done.stderr

    def trajectory(self):
        """The states pitch-sim run's collector received (its trajectory.csv: every float exact)."""
        import numpy as np

        from pitch_sim.sim.trajectory import Trajectory

        data = np.loadtxt(self.out / "trajectory.csv", delimiter=",", skiprows=1)
        return Trajectory(*data.T)


#: The scenarios recorded through one process per node; the others of the final-value matrix run
#: composed (the same nodes over DDS in one process: a third of the CPU).
PROCESS_LAYOUT = ("pd", "step_c0.5")


def recorded_run(tmp_path_factory, name, *args):
    """``pitch-sim run NAME [ARGS]`` (real plant, controller and recorder nodes in lockstep, over
    DDS: one process each for PROCESS_LAYOUT, ``--composed`` for the others) with its recording,
    as a CliRun, once per test run."""

    key = "_".join([f"recorded-{name}", *(a.strip("-") for a in args)])
    return shared(tmp_path_factory, key, recorded_build(name, args))


def recorded_build(name, args=()):
    """The build (for ``shared``) of ``recorded_run``'s CliRun of scenario NAME."""

    def build(folder):
        layout = ([] if name in PROCESS_LAYOUT else ["--composed"]) + list(args)
        done = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "run", name, "--record",
                               str(folder / f"{name}.mcap"), "--out", str(folder / "out"), "--no-plots",
                               "--domain", str(DOMAIN_ID), *layout], capture_output=True, text=True, timeout=240,
                              env=ros_environment(), cwd=folder)
        assert done.returncode == 0, done.stdout + done.stderr
        return CliRun(folder, name, done)

    return build


@pytest.fixture(scope="session")
def quick_study(tmp_path_factory):
    """(out folder, {name: StudyResult}, metrics.json) of every study in quick mode, once per test
    run: each study a ``shared`` build of its own (workers that ask at once build different
    studies instead of waiting for one), then their figures and results in one folder with the
    report, as ``pitch-sim study --quick`` writes it."""
    import json

    from pitch_sim.commands.study import run_studies
    from pitch_sim.studies import STUDIES, report

    def one(name):
        return lambda folder: (folder, run_studies([name], folder, quick=True, echo=lambda *a: None)[0])

    pieces = shared_all(tmp_path_factory, {f"quick-study-{name}": one(name) for name in STUDIES})

    def build(out):
        results = []
        for name in STUDIES:
            folder, result = pieces[f"quick-study-{name}"]
            for path in folder.iterdir():
                if path.name != "value.pickle":
                    shutil.copy2(path, out / path.name)
            results.append(result)
        report.write(out, results, runtime=1.0, quick=True)
        return out, {r.name: r for r in results}, json.loads((out / "metrics.json").read_text())

    return shared(tmp_path_factory, "quick-study", build)


@pytest.fixture(scope="session")
def recorded(tmp_path_factory):
    """{scenario name: log path} of the ``pd`` and ``step_c0.5`` lockstep runs recorded
    through real plant, controller and recorder processes (``recorded_run``)."""
    runs = shared_all(tmp_path_factory, {f"recorded-{name}": recorded_build(name) for name in PROCESS_LAYOUT})
    return {name: runs[f"recorded-{name}"].log for name in PROCESS_LAYOUT}


def pytest_configure(config):
    config.addinivalue_line("markers", "long(seconds): a test of about that many wall seconds on a busy "
                            "box; started first (pytest_collection_modifyitems)")


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist, the tests marked ``long`` go first, spread over the workers: the
    scheduler hands each worker a contiguous block of the collection (``worksteal``: sizes
    N//w, then the rest evenly) and steals from the ends of the blocks, so a long test at the
    end of one ran alone while the others idled (40 s of a 5 min suite). Each long test goes to
    the block with the fewest long seconds so far (longest first), at its front; the other
    tests keep their order. Every worker computes the same order."""
    workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "0") or 0)
    if workers < 2 or len(items) < workers:
        return
    sizes, left = [], len(items)
    for i in range(workers):
        sizes.append(left // (workers - i))
        left -= sizes[-1]
    long = sorted((item for item in items if item.get_closest_marker("long")),
                  key=lambda item: -item.get_closest_marker("long").args[0])
    blocks, seconds = [[] for _ in range(workers)], [0.0] * workers
    for item in long:
        i = min((i for i in range(workers) if len(blocks[i]) < sizes[i]), key=lambda i: seconds[i])
        blocks[i].append(item)
        seconds[i] += item.get_closest_marker("long").args[0]
    chosen = set(map(id, long))
    rest = iter(item for item in items if id(item) not in chosen)
    for block, size in zip(blocks, sizes):
        while len(block) < size:
            block.append(next(rest))
    items[:] = [item for block in blocks for item in block]
