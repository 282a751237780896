"""The ROS way with the real CLI: ``colcon build``, ``ros2 launch`` with each argument, ``ros2 run``
in a namespace, ``ros2 param get``, recording by hand in both start orders, Ctrl-C of the
process group, and a launch_testing test. Skipped (with the reason) where ``ros2``, ``colcon``
or launch_testing are not installed: CI has no ros2 CLI; a ROS 2 Jazzy install or the
ros2-cli test tool (ros2cli, launch, launch_ros built from source) has them."""

import importlib.util
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import DOMAIN_ID, wait_for

from pitch_sim.logs.reader import read_log

ROOT = Path(__file__).resolve().parent.parent
MISSING = [name for name, ok in (("ros2", shutil.which("ros2")), ("colcon", shutil.which("colcon")),
                                 ("launch_testing", importlib.util.find_spec("launch_testing")),
                                 ("launch_ros", importlib.util.find_spec("launch_ros"))) if not ok]
pytestmark = pytest.mark.skipif(bool(MISSING), reason=f"needs the ros2 CLI and launch_testing; not installed: "
                                                      f"{', '.join(MISSING)} (CI has none)")


@pytest.fixture(scope="module")
def ws(tmp_path_factory):
    """A colcon workspace with this checkout in src/, built as the README says."""
    ws = tmp_path_factory.mktemp("ws")
    (ws / "src").mkdir()
    (ws / "src" / "pitch_sim").symlink_to(ROOT)
    subprocess.run(["colcon", "build", "--packages-select", "pitch_sim"], cwd=ws, check=True,
                   capture_output=True, text=True)
    return ws


def shell(ws, command):
    """argv running ``command`` in bash after sourcing the workspace (what a user types)."""
    return ["bash", "-c", f". install/local_setup.bash && exec {command}"]


def environment():
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHONPATH")}
    if os.environ.get("PYTHONPATH"):  # keep the CLI tool's paths, drop this checkout's source tree
        env["PYTHONPATH"] = os.pathsep.join(p for p in os.environ["PYTHONPATH"].split(os.pathsep)
                                            if p and Path(p).resolve() != ROOT)
    env.update(ROS_DOMAIN_ID=str(DOMAIN_ID), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    return env


class Terminal:
    """A command in its own process group, as in a terminal; Ctrl-C = SIGINT to the group."""

    def __init__(self, ws, command, name, tmp_path):
        self.path = tmp_path / f"{name}.log"
        self.proc = subprocess.Popen(shell(ws, command), cwd=ws, stdout=open(self.path, "wb"),
                                     stderr=subprocess.STDOUT, env=environment(), process_group=0)

    def text(self):
        return self.path.read_text(errors="replace")

    def ctrl_c(self, timeout=30):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
        return self.wait(timeout)

    def wait(self, timeout=90):
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            raise


@pytest.fixture
def terminals(ws, tmp_path):
    opened = []

    def open_terminal(command, name):
        opened.append(Terminal(ws, command, name, tmp_path))
        return opened[-1]
    yield open_terminal
    for t in opened:
        if t.proc.poll() is None:
            os.killpg(t.proc.pid, signal.SIGKILL)
            t.proc.wait(10)


def ros2(ws, *args, timeout=60):
    out = subprocess.run(shell(ws, "ros2 " + " ".join(shlex.quote(a) for a in args)), cwd=ws, env=environment(),
                         capture_output=True, text=True, timeout=timeout)
    return out.returncode, out.stdout + out.stderr


def ros2_seen(ws, text, *args, tries=10):
    """``ros2 *args`` output once it contains ``text`` (the CLI's discovery of a new node may lag)."""
    for _ in range(tries):
        out = ros2(ws, *args)[1]
        if text in out:
            return out
        time.sleep(1.0)
    return out


def offline(name, **plant):
    from pitch_sim.core.scenario import Scenario, load_params
    from pitch_sim.sim.engine import simulate_scenario

    plant_values, controller_values = load_params(ROOT / "config" / f"{name}.yaml")
    return simulate_scenario(Scenario.from_params({**plant_values, **plant}, controller_values))


def clean(text):
    return "Traceback" not in text and "process has died" not in text and "KeyboardInterrupt" not in text


def test_launch_default_ends_by_itself_when_the_plant_finishes(ws, terminals):
    t = terminals("ros2 launch pitch_sim pitch_sim.launch.py", "default")
    assert t.wait() == 0, t.text()
    text = t.text()
    assert "controller pd" in text and "every subscriber acknowledged the 6001 states" in text
    assert "the plant finished the scenario; stopping the other nodes" in text and clean(text)


def test_launch_open_loop_scenario_in_a_namespace_with_recorder(ws, terminals, tmp_path):
    out = tmp_path / "uav1.mcap"
    t = terminals(f"ros2 launch pitch_sim pitch_sim.launch.py scenario:=step_c0.5 namespace:=uav1 "
                  f"record:=true output:={out}", "open_loop")
    assert t.wait() == 0, t.text()
    assert "controller none" in t.text() and "pd_controller" not in t.text() and clean(t.text())
    theta = read_log(out).columns("/uav1/pitch/state")["position"]
    np.testing.assert_array_equal(theta, offline("step_c0.5").theta)  # every state, the open-loop ones
    assert theta[-1] == pytest.approx(0.3828, abs=5e-5)


def test_launch_controller_none_runs_a_closed_loop_file_open_loop(ws, terminals, tmp_path):
    out = tmp_path / "none.mcap"
    t = terminals(f"ros2 launch pitch_sim pitch_sim.launch.py controller:=none record:=true output:={out}", "none")
    assert t.wait() == 0, t.text()
    np.testing.assert_array_equal(read_log(out).columns("pitch/state")["position"], offline("step_c0.5").theta)


def test_launch_external_controller_waits_for_one(ws, terminals, tmp_path):
    t = terminals("ros2 launch pitch_sim pitch_sim.launch.py controller:=external", "external")
    assert wait_for(lambda: "waiting for 1 command publisher(s)" in t.text(), timeout=30), t.text()
    time.sleep(1.0)
    assert t.proc.poll() is None and "starting:" not in t.text()  # nothing commands it yet
    ext = terminals("ros2 run pitch_sim pd_controller --ros-args --params-file "
                    "install/pitch_sim/share/pitch_sim/config/pd.yaml", "outside_pd")
    assert t.wait() == 0, t.text()
    assert "every subscriber acknowledged the 6001 states" in t.text()
    assert ext.ctrl_c() == 0 and clean(ext.text())


def test_launch_realtime_use_sim_time_stays_up_and_ctrl_c_is_clean(ws, terminals):
    for attempt in range(2):
        t = terminals("ros2 launch pitch_sim pitch_sim.launch.py mode:=realtime use_sim_time:=true stay_up:=true",
                      f"realtime_{attempt}")
        assert wait_for(lambda: "starting:" in t.text(), timeout=30), t.text()
        if attempt == 0:
            assert "Boolean value is: True" in ros2_seen(ws, "Boolean value is: True", "param", "get",
                                                         "/pd_controller", "use_sim_time")
            assert "String value is: realtime" in ros2(ws, "param", "get", "/plant", "mode")[1]
            assert "Boolean value is: True" in ros2(ws, "param", "get", "/plant", "stay_up")[1]
        assert t.ctrl_c() == 0, t.text()
        assert clean(t.text()), t.text()


def test_sigterm_of_the_launch_leaves_no_node_running(ws, terminals):
    """ros2 launch's SIGTERM handler cancels the launch without stopping its processes (launch's
    own warning: "using SIGTERM can result in orphaned processes"); the loop's nodes then stop
    themselves, by the parent-death signal the launch file arms (PITCH_SIM_PARENT_PID)."""
    t = terminals("ros2 launch pitch_sim pitch_sim.launch.py mode:=realtime stay_up:=true", "sigterm")
    assert wait_for(lambda: "starting:" in t.text(), timeout=60), t.text()
    nodes = [pid for pid in _pids() if _ppid(pid) == t.proc.pid]   # (bash execs ros2: the launch's pid)
    assert len(nodes) == 2, t.text()
    os.kill(t.proc.pid, signal.SIGTERM)
    t.wait(30)
    try:
        assert wait_for(lambda: not [pid for pid in nodes if _running(pid)], timeout=30), t.text()
    finally:
        for pid in nodes:                 # (the nodes this test started, if they outlived it)
            if _running(pid):
                os.kill(pid, signal.SIGKILL)


def _pids():
    return [int(p.name) for p in Path("/proc").iterdir() if p.name.isdigit()]


def _stat(pid):
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _ppid(pid):
    fields = _stat(pid)
    return int(fields[1]) if fields else None


def _running(pid):
    fields = _stat(pid)
    return fields is not None and fields[0] != "Z"


def test_launch_missing_scenario_fails_loudly(ws):
    code, text = ros2(ws, "launch", "pitch_sim", "pitch_sim.launch.py", "scenario:=no_such_scenario")
    assert code != 0
    assert "scenario:='no_such_scenario' is invalid: no such file, nor a shipped scenario (shipped: pd," in text


@pytest.mark.parametrize("executable, args, line", [
    ("plant", "-p inertia:=-1.0", "plant: error: inertia=-1.0 is invalid: must be in [1e-09, 1e+09] kg·m²"),
    ("plant", "-p state_subscribers:=true", "plant: error: state_subscribers=true is invalid: must be an integer"),
    ("recorder", "-p compression:=xz", "recorder: error: compression='xz' is invalid: must be one of zstd, lz4, none"),
])
def test_ros2_run_refuses_a_bad_start_value_in_the_one_format(ws, executable, args, line):
    code, text = ros2(ws, "run", "pitch_sim", executable, "--ros-args", *args.split())
    ours = [x for x in text.splitlines() if not x.startswith("[ros2run]")]  # (ros2 run's own exit line)
    assert code == 2 and ours == [line], text


def test_ros2_run_plant_in_a_namespace_gets_the_scenario(ws, terminals):
    t = terminals("ros2 run pitch_sim plant --ros-args -r __ns:=/uav1 --params-file "
                  "install/pitch_sim/share/pitch_sim/config/pd.yaml -p stay_up:=true", "ns_plant")
    assert wait_for(lambda: "plant ready" in t.text(), timeout=30), t.text()
    assert "String value is: step" in ros2_seen(ws, "value is", "param", "get", "/uav1/plant", "input.type")
    assert "Double value is: 6.0" in ros2(ws, "param", "get", "/uav1/plant", "duration")[1]
    # a start-up parameter: refused in the one format (not rclpy's "read-only"), logged, kept
    refused = ros2(ws, "param", "set", "/uav1/plant", "qos_depth", "5")[1]
    assert ("Setting parameter failed: qos_depth=5 is invalid: qos_depth is a start-up parameter (read-only while "
            "the node runs); restart the node with -p qos_depth:=5") in refused, refused
    assert "Integer value is: 100000" in ros2(ws, "param", "get", "/uav1/plant", "qos_depth")[1]
    assert "Start-up only: read-only while the node runs" in ros2(ws, "param", "describe", "/uav1/plant", "qos_depth")[1]
    assert "Set parameter successful" in ros2(ws, "param", "set", "/uav1/plant", "qos_depth", "100000")[1]
    assert t.ctrl_c() == 0 and clean(t.text())
    assert "parameter change refused: qos_depth=5 is invalid: qos_depth is a start-up parameter" in t.text()


@pytest.fixture(scope="module")
def launch_log(ws, tmp_path_factory):
    """The pd scenario recorded by the launch file (``record:=true``), as README says."""
    out = tmp_path_factory.mktemp("launch") / "pd.mcap"
    done = subprocess.run(shell(ws, f"ros2 launch pitch_sim pitch_sim.launch.py record:=true output:={out}"), cwd=ws,
                          env=environment(), capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    return out


def analyzed(log, out):
    """(the metric rows and the scenario line ``pitch-sim analyze LOG`` prints, its metrics.json metrics)."""
    import json

    done = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "analyze", str(log), "--no-plots", "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    lines = done.stdout.splitlines()
    rows = [line for line in lines if line.startswith(f"{log.stem} ")]
    scenario = [line for line in lines if "states, t = 0 … 6 s" in line]
    return rows + scenario, json.loads((out / "metrics.json").read_text())["metrics"]


@pytest.mark.parametrize("order", ["recorder first", "recorder last"])
def test_recording_by_hand_with_defaults_equals_the_launch_recording(ws, terminals, tmp_path, launch_log, order):
    """doc/recorder.md's by-hand recipe typed in three terminals with DEFAULT parameters (no
    state_subscribers or start_timeout): the recorder before the loop, or after the plant has
    finished, within its linger. Every topic has every message (missing 0), and pitch-sim analyze
    of the log prints what it prints for the launch log of the same scenario."""
    out = tmp_path / "pd.mcap"
    config = "install/pitch_sim/share/pitch_sim/config/pd.yaml"
    commands = {"recorder": f"ros2 run pitch_sim recorder --ros-args -p output:={out}",
                "plant": f"ros2 run pitch_sim plant --ros-args --params-file {config}",
                "pd_controller": f"ros2 run pitch_sim pd_controller --ros-args --params-file {config}"}
    opened = {}
    if order == "recorder first":
        opened["recorder"] = terminals(commands["recorder"], "recorder")
        assert wait_for(lambda: "recording /pitch/state" in opened["recorder"].text(), timeout=60)
    opened["plant"] = terminals(commands["plant"], "plant")
    assert wait_for(lambda: "plant ready" in opened["plant"].text(), timeout=60), opened["plant"].text()
    opened["pd_controller"] = terminals(commands["pd_controller"], "pd_controller")
    if order == "recorder last":  # after the run, while the plant lingers (5 s)
        assert wait_for(lambda: "finished at t=6 s" in opened["plant"].text(), timeout=120), opened["plant"].text()
        opened["recorder"] = terminals(commands["recorder"], "recorder")
    assert opened["plant"].wait() == 0, opened["plant"].text()
    assert opened["recorder"].ctrl_c() == 0 and opened["pd_controller"].ctrl_c() == 0
    report = opened["recorder"].text()
    assert clean(report), report
    for topic in ("/pitch/state", "/pitch/moment", "/clock", "/diagnostics", "/pitch/parameters"):
        line = next((x for x in report.splitlines() if x.startswith(f"[recorder] {topic}: received")), report)
        assert line.endswith("dropped 0, missing 0 (before the first 0, gaps 0)"), line
    assert "/pitch/state: received 6001, written 6001" in report or "re-sent" in report, report
    np.testing.assert_array_equal(read_log(out).columns("pitch/state")["position"][-6001:], offline("pd").theta)
    by_hand, launched = analyzed(out, tmp_path / "by_hand"), analyzed(launch_log, tmp_path / "launch")
    assert by_hand == launched and by_hand[0], (by_hand, launched)


def test_launch_testing_runs_the_launch_file(ws, tmp_path):
    out = tmp_path / "lt.mcap"
    argv = shell(ws, f"launch_test {ROOT / 'test' / 'launch' / 'launch_testing_loop.py'} output:={out}")
    run = subprocess.run(argv, cwd=ws, env=environment(), capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "OK" in run.stdout + run.stderr and read_log(out).complete


def test_fleet_launch_records_and_analyzes_each_vehicle(ws, terminals, tmp_path):
    """The multi-vehicle recipe of README's "Several vehicles" and doc/nodes.md: two namespaced loops,
    one clock owner, a recorder each, each log analyzed with the workspace's pitch-sim (on PATH)."""
    t = terminals(f"ros2 launch pitch_sim fleet.launch.py vehicles:=2 record:=true output:={tmp_path}/fleet_", "fleet")
    assert t.wait(timeout=120) == 0, t.text()
    assert clean(t.text()) and "every vehicle's plant finished (2); stopping the other nodes" in t.text()
    expected = offline("pd")
    which = subprocess.run(shell(ws, "sh -c 'command -v pitch-sim'"), cwd=ws, env=environment(), capture_output=True,
                           text=True)
    assert which.stdout.strip() == str(ws / "install" / "pitch_sim" / "bin" / "pitch-sim"), which
    for vehicle in ("uav1", "uav2"):
        log = read_log(tmp_path / f"fleet_{vehicle}.mcap")
        np.testing.assert_array_equal(log.columns(f"/{vehicle}/pitch/state")["position"], expected.theta)
        analyzed = subprocess.run(shell(ws, f"pitch-sim analyze {tmp_path}/fleet_{vehicle}.mcap --no-plots "
                                            f"--out {tmp_path / vehicle}"), cwd=ws, env=environment(),
                                  capture_output=True, text=True, timeout=120)
        assert analyzed.returncode == 0, analyzed.stderr
        assert f"loop /{vehicle}: 6001 states" in analyzed.stdout and "scenario pd" in analyzed.stdout
    clocks = [read_log(tmp_path / f"fleet_{v}.mcap").topics().get("/clock", (None, 0))[1] for v in ("uav1", "uav2")]
    assert clocks[0] == 6001  # uav1's plant owns /clock; each recorder records the global /clock
    assert clocks[1] in (0, 6001)


def test_flight_parameters_through_ros2_run_and_param_set(ws, terminals):
    """The flight-like models' parameters are ROS parameters like the others: read from the scenario
    file, changed live where the table says live, refused in the one format otherwise."""
    t = terminals("ros2 run pitch_sim plant --ros-args --params-file "
                  "install/pitch_sim/share/pitch_sim/config/pd_noisy.yaml -p stay_up:=true", "noisy_plant")
    assert wait_for(lambda: "plant ready" in t.text(), timeout=30), t.text()
    assert "Double value is: 0.0107" in ros2_seen(ws, "value is", "param", "get", "/plant", "sensor.q_noise")
    assert "Integer value is: 10" in ros2(ws, "param", "get", "/plant", "actuator.delay_steps")[1]
    assert "Set parameter successful" in ros2(ws, "param", "set", "/plant", "sensor.q_noise", "0.02")[1]
    assert "Double value is: 0.02" in ros2(ws, "param", "get", "/plant", "sensor.q_noise")[1]
    refused = ros2(ws, "param", "set", "/plant", "sensor.q_noise", "-1.0")[1]
    assert "Setting parameter failed" in refused and "sensor.q_noise" in refused and "[0, 1000]" in refused, refused
    fixed = ros2(ws, "param", "set", "/plant", "actuator.delay_steps", "3")[1]
    assert "Setting parameter failed" in fixed, fixed
    described = ros2(ws, "param", "describe", "/plant", "air.gust_intensity")[1]
    assert "m/s" in described and "Dryden" in described, described
    assert t.ctrl_c() == 0 and clean(t.text())


def test_launch_live_serves_the_loop_to_a_foxglove_client(ws, terminals):
    """The live-tuning recipe of doc/live_view.md: a realtime loop that stays up, watched over the
    Foxglove WebSocket protocol, tuned from the viewer."""
    pytest.importorskip("websockets")
    from live_client import LiveClient

    t = terminals("ros2 launch pitch_sim pitch_sim.launch.py mode:=realtime stay_up:=true live:=true live_port:=8791",
                  "live_launch")
    assert wait_for(lambda: "serving" in t.text(), timeout=60), t.text()
    client = LiveClient("ws://127.0.0.1:8791")
    client.pump(10.0, until=lambda: "/pitch/state" in client.channels)
    client.subscribe(["/pitch/state", "/diagnostics"])
    client.pump(3.0)
    assert len(client.messages.get("/pitch/state", [])) > 1000  # 1 kHz, live
    values = {}
    assert wait_for(lambda: values.update(client.get_parameters()) or "/pd_controller.kp" in values, timeout=20)
    assert client.set_parameters({"/pd_controller.kp": 6.0})["/pd_controller.kp"] == 6.0
    assert "Double value is: 6.0" in ros2(ws, "param", "get", "/pd_controller", "kp")[1]
    client.close()
    assert t.ctrl_c() == 0 and clean(t.text())


def test_launch_live_in_lockstep_samples_for_display(ws, terminals):
    """live:=true on a lockstep launch: live_rate:=auto serves the plant's display copy at 60 Hz
    (the loop keeps its speed), a bad live_rate stops the launch with one line naming it."""
    t = terminals("ros2 launch pitch_sim pitch_sim.launch.py live:=true live_port:=8792 stay_up:=true", "live_lockstep")
    assert wait_for(lambda: "serving" in t.text(), timeout=60), t.text()
    assert "from the plant's display copy at most 60 Hz" in t.text(), t.text()
    assert t.ctrl_c() == 0 and clean(t.text())
    code, out = ros2(ws, "launch", "pitch_sim", "pitch_sim.launch.py", "live:=true", "live_rate:=fast")
    assert code != 0 and "live_rate:='fast' is invalid: must be auto or a rate in [0, 1000] Hz" in out, out
