"""How the node executables start and end, as real processes (no ros2 CLI needed): ``--help``
without side effects, one error line and exit 2 for bad start values, a clear error without the
mcap module, clean exit 0 on SIGINT to the process group (twice, as a terminal's Ctrl-C plus
ros2 launch's forwarding do) and on SIGTERM, the plant ending a finite run by itself, and
recording by hand in both start orders with every state in the log."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import ros_environment, wait_for

from pitch_sim.logs.reader import read_log

ROOT = Path(__file__).resolve().parent.parent
PD = ROOT / "config" / "pd.yaml"
EXECUTABLES = ("plant", "pd_controller", "recorder", "replay", "composed")


def node_argv(module, *ros_args):
    return [sys.executable, "-m", f"pitch_sim.nodes.{module}", *(["--ros-args", *ros_args] if ros_args else [])]


def run(argv, cwd, env=None, timeout=60):
    return subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout,
                          env={**ros_environment(), **(env or {})})


@pytest.mark.parametrize("module", EXECUTABLES)
def test_help_prints_parameters_with_units_and_ranges_and_does_nothing_else(module, tmp_path):
    out = run([*node_argv(module), "--help"], tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stderr == "" and list(tmp_path.iterdir()) == []  # no log file, no recording
    text = out.stdout
    expected = {"plant": ["inertia:=1.0", "[kg·m²]", "Range [1e-09, 1e+09]", "stay_up:=false", "(live)"],
                "pd_controller": ["ki:=0.0", "[N·m/(rad·s)]", "Range [0, 1e+09]"],
                "recorder": ["output:=''", "One of: zstd, lz4, none", "One of: error, suffix", "[s]"],
                "replay": ["rate:=1.0", "Range [0.001, 1000]"],
                "composed": ["--record", "plant parameters", "pd_controller parameters", "recorder parameters"]}
    for piece in expected[module]:
        assert piece in text, (piece, text)


@pytest.mark.parametrize("module, args, message", [
    ("plant", ["-p", "inertia:=-1.0"], "inertia=-1.0 is invalid: must be in [1e-09, 1e+09] kg·m²"),
    ("plant", ["-p", "qos_depth:=abc"], "qos_depth='abc' is invalid: must be an integer"),
    ("plant", ["-p", "damping:=-1.0"], "set allow_unstable to true to simulate it, e.g. -p allow_unstable:=true"),
    ("plant", ["-p", "state_subscribers:=true"], "state_subscribers=true is invalid: must be an integer"),
    ("pd_controller", ["-p", "ki:=-1.0"], "ki=-1.0 is invalid: must be in [0, 1e+09] N·m/(rad·s)"),
    ("recorder", ["-p", "compression:=bogus"], "compression='bogus' is invalid: must be one of zstd, lz4, none"),
    ("replay", ["-p", "rate:=0.0"], "rate=0.0 is invalid: must be in [0.001, 1000]"),
])
def test_invalid_start_values_are_one_line_and_exit_2(module, args, message, tmp_path):
    out = run(node_argv(module, *args, "-p", f"output:={tmp_path / 'x.mcap'}") if module == "recorder"
              else node_argv(module, *args), tmp_path)
    assert out.returncode == 2, out.stdout + out.stderr
    text = (out.stdout + out.stderr).strip()
    assert message in text and "Traceback" not in text and len(text.splitlines()) == 1, text
    assert text.startswith(f"{module}: error: "), text  # (one format for every executable)
    assert not (tmp_path / "x.mcap").exists()


def test_recorder_without_the_mcap_module_says_so_and_leaves_no_file(tmp_path):
    hide = tmp_path / "hide"
    (hide / "mcap").mkdir(parents=True)
    (hide / "mcap" / "__init__.py").write_text("raise ImportError('hidden by the test')\n")
    out = run(node_argv("recorder", "-p", "output:=run.mcap"), tmp_path,
              env={"PYTHONPATH": f"{hide}{os.pathsep}{ROOT}"})
    assert out.returncode == 2
    assert "the Python module 'mcap' is not installed" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "run.mcap").exists()


class Group:
    """Processes in one process group, like the commands of one terminal."""

    def __init__(self, tmp_path):
        self.tmp_path, self.procs, self.pgid = tmp_path, {}, None

    def start(self, name, argv):
        log = open(self.tmp_path / f"{name}.log", "wb")
        kw = {"process_group": 0 if self.pgid is None else self.pgid}
        proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, env=ros_environment(), **kw)
        self.pgid = self.pgid or proc.pid
        self.procs[name] = proc
        return proc

    def log(self, name):
        return (self.tmp_path / f"{name}.log").read_text(errors="replace")

    def signal(self, sig, times=1):
        for _ in range(times):
            os.killpg(self.pgid, sig)
            time.sleep(0.05)

    def wait(self, timeout=30):
        try:
            return {name: proc.wait(timeout) for name, proc in self.procs.items()}
        except subprocess.TimeoutExpired as exc:
            logs = "\n".join(f"--- {name} ---\n{self.log(name)}" for name in self.procs)
            raise AssertionError(f"{exc}\n{logs}") from None

    def kill(self):
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)


@pytest.fixture
def group(tmp_path):
    g = Group(tmp_path)
    yield g
    g.kill()


@pytest.mark.parametrize("sig, times", [(signal.SIGINT, 2), (signal.SIGINT, 1), (signal.SIGTERM, 1)])
def test_signal_to_the_process_group_ends_every_node_cleanly(group, tmp_path, sig, times):
    out = tmp_path / "run.mcap"
    group.start("recorder", node_argv("recorder", "-p", f"output:={out}"))
    group.start("plant", node_argv("plant", "--params-file", str(PD), "-p", "duration:=0.0",
                                   "-p", "state_subscribers:=2"))
    group.start("pd_controller", node_argv("pd_controller", "--params-file", str(PD)))
    assert wait_for(lambda: "starting:" in group.log("plant"), timeout=30), group.log("plant")
    time.sleep(1.0)
    group.signal(sig, times)
    codes = group.wait()
    logs = {name: group.log(name) for name in codes}
    assert codes == {"recorder": 0, "plant": 0, "pd_controller": 0}, logs
    assert not any("Traceback" in text or "KeyboardInterrupt" in text for text in logs.values()), logs
    log = read_log(out)
    assert log.complete and len(log.columns("pitch/state")["position"]) > 100


def test_replay_and_composed_end_cleanly_on_group_sigint(group, tmp_path):
    group.start("composed", node_argv("composed", "--params-file", str(PD), "-p", "duration:=0.0"))
    assert wait_for(lambda: "starting:" in group.log("composed"), timeout=30), group.log("composed")
    time.sleep(0.5)
    group.signal(signal.SIGINT, 2)
    assert group.wait() == {"composed": 0} and "Traceback" not in group.log("composed")


def _by_hand(tmp_path, order):
    """Recording by hand with every default (README): the recorder with only ``output:=``, the
    plant and pd_controller with the scenario file, started in ``order`` with the pauses a person
    takes between terminals; returns (log path, recorder output)."""
    out = tmp_path / f"{order}.mcap"
    argv = {"recorder": node_argv("recorder", "-p", f"output:={out}"),
            "plant": node_argv("plant", "--params-file", str(PD)),
            "pd_controller": node_argv("pd_controller", "--params-file", str(PD))}
    procs = {}
    for name in order.split(","):
        procs[name] = subprocess.Popen(argv[name], stdout=open(tmp_path / f"{order}_{name}.log", "wb"),
                                       stderr=subprocess.STDOUT, env=ros_environment())
        time.sleep(1.5)
    try:
        # it exits once linger (5 s) passed and every subscriber acknowledged the run
        assert procs["plant"].wait(90) == 0
        for name in ("recorder", "pd_controller"):
            procs[name].send_signal(signal.SIGINT)
            assert procs[name].wait(30) == 0
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
    return out, (tmp_path / f"{order}_recorder.log").read_text()


@pytest.mark.long(22)
@pytest.mark.parametrize("order", ["recorder,plant,pd_controller", "plant,pd_controller,recorder"])
def test_recording_by_hand_with_defaults_equals_a_pitch_sim_run_recording(tmp_path, order, recorded, capsys):
    """Either start order, default parameters: every state, moment, clock and diagnostics message
    from the first, the scenario the nodes ran in the log, and analyze prints what it prints for
    the log ``pitch-sim run`` records of the same scenario."""
    import json

    from pitch_sim.analysis.recorded_run import load_run
    from pitch_sim.cli import main
    from pitch_sim.core.scenario import Scenario
    from pitch_sim.sim.engine import simulate_scenario


    out, report = _by_hand(tmp_path, order)
    log = read_log(out)
    ref = simulate_scenario(Scenario.from_yaml(PD))
    states = log.columns("pitch/state")
    stamps = states["sec"].astype(np.int64) * 10**9 + states["nanosec"]
    copy = np.concatenate([[False], stamps[1:] == stamps[:-1]])  # the plant's re-sent first state, if any
    assert np.all(np.flatnonzero(copy) <= 1), "only the run's first state is ever re-sent"
    np.testing.assert_array_equal(states["position"][~copy], ref.theta)  # all 6001, in order, exact
    np.testing.assert_array_equal(load_run(out).theta, ref.theta)
    commands = log.columns("pitch/moment")["data"]
    np.testing.assert_array_equal(commands[-ref.t.size:] + 1.0 * (ref.t >= 2.0), ref.moment)
    assert len(log.columns("/clock")["sec"]) == 6001
    for topic in ("/pitch/state", "/pitch/moment", "/clock", "/diagnostics", "/pitch/parameters"):
        line = next(x for x in report.splitlines() if x.startswith(f"[recorder] {topic}: received"))
        assert line.endswith("dropped 0, missing 0 (before the first 0, gaps 0)"), line
    assert "/pitch/state run 1: steps 0..6000" in report
    # plant and pd_controller both announce on /pitch/parameters: one more publisher, not a restart
    assert "/pitch/parameters: one more publisher, from its first message" in report, report
    assert "a new publisher" not in report, report
    printed = {}
    for name, path in (("by hand", out), ("pitch-sim run", recorded["pd"])):
        assert main(["analyze", str(path), "--no-plots", "--out", str(tmp_path / name)]) == 0
        lines = capsys.readouterr().out.splitlines()
        printed[name] = [line.split(None, 1)[1] for line in lines if line.startswith((out.stem, "pd "))]
        printed[name + " scenario"] = next(line for line in lines if "states, t = 0 … 6 s" in line)
        printed[name + " metrics"] = json.loads((tmp_path / name / "metrics.json").read_text())["metrics"]
    assert printed["by hand"] == printed["pitch-sim run"] and printed["by hand"]
    assert printed["by hand scenario"] == printed["pitch-sim run scenario"]
    assert "scenario pd (pd: plant announced, pd_controller announced)" in printed["by hand scenario"]
    assert printed["by hand metrics"] == printed["pitch-sim run metrics"]


@pytest.mark.long(12)
def test_a_late_recorder_says_from_which_step_it_has_data(tmp_path, ros):
    """A recorder that joins when the plant's writer history (qos_depth 500 states) no longer
    holds the start (an observer saw t ≥ 1 s, step 1000): the log says from which step it has data."""
    from std_srvs.srv import SetBool
    from test_nodes import Probe

    out = tmp_path / "late.mcap"
    env = ros_environment()
    probe = Probe(ros, name="late_observer")
    # the plant waits for the controller and this observer (state_subscribers 2), not for the
    # recorder: a lockstep plant flies its 4 s in about a second, and once, on a loaded box, it had
    # finished before the observer matched it
    outputs = {name: open(tmp_path / f"{name}.log", "wb") for name in ("plant", "pd_controller")}
    plant = subprocess.Popen(node_argv("plant", "--params-file", str(PD), "-p", "duration:=4.0",
                                       "-p", "qos_depth:=500", "-p", "linger:=0.0", "-p", "state_subscribers:=2"),
                             stdout=outputs["plant"], stderr=subprocess.STDOUT, env=env)
    controller = subprocess.Popen(node_argv("pd_controller", "--params-file", str(PD)),
                                  stdout=outputs["pd_controller"], stderr=subprocess.STDOUT, env=env)
    log = open(tmp_path / "recorder.log", "wb")
    recorder = None
    try:
        assert probe.spin_until(lambda: probe.states and probe.states[-1][0] >= 1.0, timeout=60), \
            "".join(f"--- {name}\n{(tmp_path / f'{name}.log').read_text()}" for name in outputs)
        # held at t ≥ 1 s while the recorder joins: late, but not after the plant's end (a lockstep
        # plant flies the last 3 s faster than a recorder process starts on a busy box)
        assert probe.call(probe.pause_client, SetBool.Request(data=True)).success
        recorder = subprocess.Popen(node_argv("recorder", "-p", f"output:={out}"), stdout=log,
                                    stderr=subprocess.STDOUT, env=env)
        joined = "/pitch/state: recording from the publisher's message #"
        assert probe.spin_until(lambda: joined in (tmp_path / "recorder.log").read_text(), timeout=60)
        assert probe.call(probe.pause_client, SetBool.Request(data=False)).success
        assert probe.spin_until(lambda: plant.poll() is not None, timeout=120) and plant.returncode == 0
    finally:
        probe.close()
        for proc in (recorder, controller, plant):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                proc.wait(30)
    text = (tmp_path / "recorder.log").read_text()
    first = read_log(out).columns("pitch/state")
    n0 = int(round((int(first["sec"][0]) * 10**9 + int(first["nanosec"][0])) / 1e6))
    assert n0 > 0
    assert f"recording starts at step {n0}, steps 0..{n0 - 1} were not recorded" in text
    assert f"/pitch/state: recording from the publisher's message #{n0 + 1}" in text
    # pitch-sim analyze of that log says it too (the recorder's accounting is in the file)
    report = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "analyze", str(out), "--no-plots",
                             "--t-step", f"{n0 * 1e-3 + 1.0:g}", "--out", str(tmp_path / "analysis")],
                            capture_output=True, text=True, timeout=120)
    assert report.returncode == 0, report.stderr
    assert "the recorder missed" in report.stdout
    assert f"recording starts at step {n0}, steps 0..{n0 - 1} were not recorded" in report.stdout
