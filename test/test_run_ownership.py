"""``pitch-sim run`` owns its processes and says what went wrong (issue 17 §1–2), and live
parameters cannot surprise (issue 18 §5): real processes over DDS."""

import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import DOMAIN_ID, ros_environment, wait_for
from test_nodes import PD, Probe

from pitch_sim.logs.reader import read_log

pytest.importorskip("rclpy")


def children_of(pid):
    """PIDs of the pitch_sim node processes whose parent is ``pid`` (read from /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as fh:
                ppid = int(fh.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                cmd = fh.read()
        except OSError:
            continue
        if ppid == pid and b"pitch_sim.nodes." in cmd:
            found.append(int(entry))
    return found


def alive(pids):
    out = []
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                if fh.read().rsplit(")", 1)[1].split()[0] != "Z":
                    out.append(pid)
        except OSError:
            pass
    return out


def start_run(tmp_path, *args, name="run"):
    log = open(tmp_path / f"{name}.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--duration", "60",
                             "--real-time-factor", "1", "--domain", str(DOMAIN_ID), *args], stdout=log,
                            stderr=subprocess.STDOUT,
                            env=ros_environment(), cwd=tmp_path)
    proc.log = lambda: (tmp_path / f"{name}.log").read_text()
    return proc


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL, signal.SIGHUP])
def test_a_stopped_or_killed_run_leaves_no_process_behind(tmp_path, sig):
    """SIGTERM/SIGHUP: the run stops its nodes (the recorder first, its log complete) and exits
    128 + signal saying so; SIGKILL: the nodes get SIGTERM from the kernel (parent-death
    signal) and stop the same way. Either way nothing is left running."""
    log = tmp_path / "x.mcap"
    run = start_run(tmp_path, "--record", str(log))
    assert wait_for(lambda: len(children_of(run.pid)) == 3, timeout=30), run.log()
    nodes = children_of(run.pid)
    assert wait_for(lambda: log.exists() and log.stat().st_size > 20000, timeout=30), run.log()
    os.kill(run.pid, sig)
    code = run.wait(60)
    assert wait_for(lambda: not alive(nodes), timeout=30), f"left running: {alive(nodes)}"
    assert read_log(log).complete  # the recorder finished its file either way
    if sig != signal.SIGKILL:
        assert code == 128 + sig, run.log()
        assert f"pitch-sim run: error: stopped by {signal.Signals(sig).name} after" in run.log()
        assert "Traceback" not in run.log()


def test_a_run_stopped_during_start_up_claims_no_log_it_did_not_write(tmp_path):
    """SIGTERM as soon as the run has started its nodes (the recorder has not made its file yet,
    or has just made it): the run never says 'recorded X' for a file that is not there, and says
    'incomplete' of one that is (issue 17 audit 6)."""
    log = tmp_path / "x.mcap"
    run = start_run(tmp_path, "--record", str(log))
    assert wait_for(lambda: "ROS_DOMAIN_ID=" in run.log(), timeout=60), run.log()
    os.kill(run.pid, signal.SIGTERM)
    assert run.wait(60) == 128 + signal.SIGTERM, run.log()
    text = run.log()
    assert f"recorded {log} (pitch-sim analyze" not in text, text
    if log.exists():
        assert f"recorded {log}, incomplete: the run did not finish" in text, text
    else:
        assert f"no log: {log} was not written (the run ended before the recorder created it)" in text, text
    assert "(exit codes )" not in text and "Traceback" not in text, text


@pytest.mark.long(19)
def test_another_loop_on_the_domain_is_named(tmp_path):
    """Two runs at once on one domain: the second says so before it starts, and the one that
    fails names the cause and the remedy (--domain), not only the counts."""
    first = start_run(tmp_path, "--no-record", "--real-time-factor", "0.1", name="first")  # (100 states/s is loop enough)
    assert wait_for(lambda: len(children_of(first.pid)) == 2, timeout=30)
    time.sleep(1.0)  # (discovery)
    second = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--no-record", "--duration", "2",
                             "--domain", str(DOMAIN_ID)],  # (2 s: long enough to mix with the first loop)
                            capture_output=True, text=True, env=ros_environment(), cwd=tmp_path, timeout=120)
    os.kill(first.pid, signal.SIGINT)
    first.wait(60)
    assert second.returncode != 0
    # named before it starts when discovery is quick enough (0.3 s), and always when it fails
    assert "another loop runs on ROS_DOMAIN_ID" in second.stderr and "--domain" in second.stderr, second.stderr
    assert "/plant" in second.stderr


@pytest.fixture
def tiny_disk(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("a full disk needs a small tmpfs: mount needs root")
    mount = tmp_path / "tiny"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)]).returncode:
        pytest.skip("mount -t tmpfs failed")
    yield mount
    subprocess.run(["umount", "-l", str(mount)])


@pytest.mark.parametrize("layout", [[], ["--composed"]], ids=["processes", "composed"])
def test_a_disk_that_fills_during_the_run_is_one_line_and_exit_2(tiny_disk, tmp_path, layout):
    """The disk has room for the log when the run starts; a file grows to fill it mid-run. The
    recorder says in one line what failed and how much reached the file, its counts are what
    reached the disk, and pitch-sim run reports the recording incomplete with exit 2."""
    out = tiny_disk / "x.mcap"
    run = subprocess.Popen([sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--duration", "3", "--record", str(out),
                            "--domain", str(DOMAIN_ID), *layout], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, env=ros_environment(), cwd=tmp_path)
    assert wait_for(lambda: out.exists(), timeout=30)
    filler = tiny_disk / "filler"
    with open(filler, "wb", buffering=0) as fh:
        try:
            while True:
                fh.write(bytes(4096))
        except OSError:  # ENOSPC: the disk is full now
            pass
    stdout, stderr = run.communicate(timeout=120)
    filler.unlink()
    assert run.returncode == 2, stdout + stderr
    line = stderr.strip().splitlines()[-1]
    assert "Traceback" not in stdout + stderr and "ENOSPC" in line, stderr
    if "no message was recorded" in line:  # the disk was full before the log's header was written
        assert line.startswith(f"pitch-sim run: error: cannot write {out}: "), line
        assert line.endswith("the file was removed") and not out.exists()  # (no 0-byte log left)
        return
    assert line.startswith(f"pitch-sim run: error: the recording {out} is incomplete: ") and "reached the file" in line
    # one clause once, and the counts of the recorder's summary (issue 17 audit, lesser gaps)
    assert line.count("reached the file") == 1 and line.count(" failed: ") == 1, line
    closed = next(x for x in stdout.splitlines() if x.startswith("[recorder] closed "))
    received, written_total = (int(closed.split(f"{k} ")[1].split(",")[0]) for k in ("received", "written"))
    assert f"; {written_total} of the {received} messages received reached the file" in line, (line, closed)
    assert f"recorded {out}, incomplete: the recorder failed" in stdout, stdout
    state = next(x for x in stdout.splitlines() if x.startswith("[recorder] /pitch/state: received"))
    written = int(state.split("written ")[1].split(",")[0])
    from pitch_sim.logs.reader import read_log
    assert len(read_log(out).columns("pitch/state").get("position", [])) >= written  # counted what reached it


def test_a_log_that_cannot_take_its_header_is_not_left_behind(tiny_disk):
    """The recorder on a disk with 0 bytes free said so in one line but left a 0-byte log (issue
    17 audit, lesser gaps); the file it made is removed."""
    from pitch_sim.logs.writer import LogWriter, RecorderError

    with open(tiny_disk / "filler", "wb", buffering=0) as fh:
        try:
            while True:
                fh.write(bytes(4096))
        except OSError:
            pass
    with pytest.raises(RecorderError) as refused:
        LogWriter(tiny_disk / "y.mcap")
    assert str(refused.value) == (f"cannot write {tiny_disk / 'y.mcap'}: No space left on device (ENOSPC); no message "
                                  "was recorded; the file was removed")
    assert not (tiny_disk / "y.mcap").exists()


def test_parameters_keep_their_type_and_refuse_in_one_format(processes, ros):
    """ros2 param set kd 3 (an integer) keeps kd a double; an out-of-range value and a wrong type
    are refused with the table's one format, and the node logs it; a gain change that makes the
    closed loop unstable (the controller knows the plant from pitch/parameters) is refused with the
    spectral radius unless allow_unstable."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters

    processes.node("plant", params_file=PD, params={"duration": 0.0, "state_subscribers": 2})
    controller = processes.node("pd_controller", params_file=PD)
    probe = Probe(ros, name="param_probe")
    node = probe.node
    try:
        set_client = node.create_client(SetParameters, "/pd_controller/set_parameters")
        get_client = node.create_client(GetParameters, "/pd_controller/get_parameters")
        describe = node.create_client(DescribeParameters, "/pd_controller/describe_parameters")
        plant_set = node.create_client(SetParameters, "/plant/set_parameters")
        assert probe.spin_until(lambda: set_client.service_is_ready() and plant_set.service_is_ready(), timeout=30)
        assert probe.spin_until(lambda: len(probe.states) > 100, timeout=30)

        def call(client, request):
            future = client.call_async(request)
            assert probe.spin_until(future.done, timeout=10)
            return future.result()

        def set_(client, name, kind, **value):
            msg = Parameter(name=name, value=ParameterValue(type=kind, **value))
            return call(client, SetParameters.Request(parameters=[msg])).results[0]

        assert set_(set_client, "kd", ParameterType.PARAMETER_INTEGER, integer_value=3).successful
        got = call(get_client, GetParameters.Request(names=["kd"])).values[0]
        assert got.type == ParameterType.PARAMETER_DOUBLE and got.double_value == 3.0
        kind = call(describe, DescribeParameters.Request(names=["kd"])).descriptors[0].type
        assert kind == ParameterType.PARAMETER_DOUBLE
        refused = set_(set_client, "ki", ParameterType.PARAMETER_DOUBLE, double_value=-1.0)
        assert not refused.successful and refused.reason == "ki=-1.0 is invalid: must be in [0, 1e+09] N·m/(rad·s)"
        refused = set_(set_client, "kd", ParameterType.PARAMETER_STRING, string_value="abc")
        assert not refused.successful and refused.reason == "kd='abc' is invalid: must be a number"
        refused = set_(plant_set, "inertia", ParameterType.PARAMETER_DOUBLE, double_value=-1.0)
        assert refused.reason == "inertia=-1.0 is invalid: must be in [1e-09, 1e+09] kg·m²"
        unstable = set_(set_client, "kp", ParameterType.PARAMETER_DOUBLE, double_value=-10.0)
        assert not unstable.successful and unstable.reason.startswith(
            "kp=-10.0 is invalid: the closed loop would be unstable: spectral radius of the sampled loop")
        assert "set allow_unstable:=true to allow it" in unstable.reason
        unstable = set_(plant_set, "damping", ParameterType.PARAMETER_DOUBLE, double_value=-9.0)
        assert not unstable.successful  # (c < 0 without allow_unstable: refused by the plant's own rule)
        assert set_(set_client, "allow_unstable", ParameterType.PARAMETER_BOOL, bool_value=True).successful
        assert set_(set_client, "kp", ParameterType.PARAMETER_DOUBLE, double_value=-10.0).successful
    finally:
        probe.close()
    text = controller.log_path.read_text()
    assert "parameter change refused: ki=-1.0 is invalid" in text
    assert "allow_unstable: the closed loop would be unstable" in text


def test_watch_gives_up_on_a_stall_or_the_timeout_and_not_on_slow_progress():
    """runs.plan.Watch: a count that keeps growing is never given up without --timeout; one that
    stops for STALL seconds is, and --timeout ends a run that progresses."""
    from pitch_sim.runs import plan

    now = [0.0]
    clock = lambda: now[0]  # noqa: E731
    slow = plan.Watch(stall=30.0, clock=clock)
    for count in range(1000):  # one state every 20 s for 20,000 s
        now[0] += 20.0
        assert not slow.expired(count)
    stalled = plan.Watch(stall=30.0, clock=clock)
    assert not stalled.expired(7)
    now[0] += 30.5
    assert stalled.expired(7) and stalled.gave_up.startswith("no new state for 30 s: the loop stalled")
    limited = plan.Watch(timeout=5.0, clock=clock)
    now[0] += 5.5
    assert limited.expired(8) and limited.gave_up == "the run's --timeout of 5 s passed"


def test_nodes_stopped_during_their_start_up_stop_cleanly(tmp_path):
    """--timeout 0.01: the run stops its nodes while they still import; they printed
    KeyboardInterrupt tracebacks and exited -2 (issue 17 audit, lesser gaps). Started with the
    stop signals held (nodes.stop.held_in_children), they stop cleanly once they can."""
    done = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--timeout", "0.01", "--no-record",
                           "--domain", str(DOMAIN_ID)], capture_output=True, text=True, env=ros_environment(),
                          cwd=tmp_path, timeout=120)
    text = done.stdout + done.stderr
    assert done.returncode == 1 and "the run's --timeout of 0.01 s passed" in text, text
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text
    assert "pd_controller=-2" not in text and "plant=-2" not in text, text


@pytest.mark.parametrize("layout", [[], ["--composed"]])
def test_a_run_given_up_says_why(tmp_path, layout):
    """--timeout 2 on a 6 s run at real time (it cannot finish; how far it got depends on how fast
    the nodes start): exit 1 and the one line names the cause."""
    done = subprocess.run([sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--real-time-factor", "1",
                           "--timeout", "2", "--no-record", "--domain", str(DOMAIN_ID), *layout],
                          capture_output=True, text=True, env=ros_environment(), cwd=tmp_path, timeout=120)
    assert done.returncode == 1, done.stdout + done.stderr
    line = next(x for x in done.stderr.splitlines() if x.startswith("pitch-sim run: error: received "))
    got = int(line.split("received ")[1].split()[0])
    assert got < 6001 and f"received {got} of 6001 states: the run's --timeout of 2 s passed" in line, line
    assert "Traceback" not in done.stdout + done.stderr
