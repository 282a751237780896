"""live_view (issue 20): a Foxglove WebSocket client connects, subscribes per the protocol and
receives every message of a short realtime run, equal to the log of the same run; the loop's
live parameters and its pause service work through the viewer with the nodes' own validation; a
lockstep run with the viewer attached still equals the offline engine."""

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import DOMAIN_ID, wait_for

pytest.importorskip("foxglove")
pytest.importorskip("websockets")
from live_client import LiveClient  # noqa: E402
from rclpy.serialization import deserialize_message  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from pitch_sim.logs.reader import read_log  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "pd.yaml"


def start_view(processes, *params):
    proc = processes.node("live_view", *params, name="live_view", params={"port": 0})
    log = processes.tmp_path / "live_view.log"
    assert wait_for(lambda: any(w in log.read_text(errors="replace") for w in ("serving", "Traceback", "error")),
                    timeout=30) and "serving" in log.read_text(), log.read_text()
    port = int(re.search(r"ws://127\.0\.0\.1:(\d+)", log.read_text()).group(1))
    return proc, port, log


def connect(port, topics):
    client = LiveClient(f"ws://127.0.0.1:{port}")
    client.pump(10.0, until=lambda: all(t in client.channels for t in topics))
    assert all(t in client.channels for t in topics), client.channels
    client.subscribe(topics)
    client.pump(0.3)
    return client


def test_a_client_receives_every_message_of_a_realtime_run(processes, tmp_path):
    view, port, log = start_view(processes)
    topics = ["/pitch/state", "/pitch/moment", "/clock", "/diagnostics"]
    client = connect(port, topics)
    channel = client.channels["/pitch/state"]
    assert (channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == \
        ("cdr", "sensor_msgs/msg/JointState", "ros2msg")
    assert "float64[] position" in channel["schema"]
    record = tmp_path / "rt.mcap"
    run = subprocess.Popen([sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--mode", "realtime", "--duration", "2",
                            "--record", str(record), "--domain", str(DOMAIN_ID)], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    client.pump(120.0, until=lambda: run.poll() is not None)  # a viewer reads as it goes
    assert run.wait() == 0, run.stdout.read()
    client.pump(3.0, until=lambda: len(client.messages.get("/pitch/state", [])) >= 2001)
    client.close()
    logged = read_log(record)
    states = [deserialize_message(payload, JointState) for _, payload in client.messages["/pitch/state"]]
    time.sleep(0.5)  # the client left: the viewer unsubscribes and keeps serving
    view.send_signal(2)
    assert view.wait(20) == 0
    summary = log.read_text()  # its own account: received, served, missing per topic
    assert "Traceback" not in summary, summary
    assert "/pitch/state: received 2001, served 2001, missing 0 (before the first 0, gaps 0)" in summary, summary
    np.testing.assert_array_equal([m.position[0] for m in states], logged.columns("/pitch/state")["position"])
    assert [round(m.header.stamp.sec * 1e9 + m.header.stamp.nanosec) for m in states] == \
        [n * 1_000_000 for n in range(2001)]
    assert len(client.messages["/pitch/moment"]) == logged.topics()["/pitch/moment"][1]
    assert len(client.messages["/clock"]) == logged.topics()["/clock"][1] == 2001
    assert client.messages.get("/diagnostics")


def test_parameters_and_pause_through_the_viewer(processes):
    processes.node("plant", params_file=CONFIG, params={"mode": "realtime", "duration": 0.0}, name="plant")
    processes.node("pd_controller", params_file=CONFIG, name="pd_controller")
    for name in ("plant", "pd_controller"):  # (both announce their parameters once they are up)
        assert wait_for(lambda: "ready" in (processes.tmp_path / f"{name}.log").read_text(errors="replace"), timeout=60)
    _, port, log = start_view(processes)
    client = connect(port, ["/diagnostics"])  # (1 Hz: the parameters' answers do not queue behind states)
    values = {}
    assert wait_for(lambda: values.update(client.get_parameters()) or "/pd_controller.kp" in values
                    and "/plant.damping" in values, timeout=60), values
    assert values["/plant.damping"] == 0.5 and values["/pd_controller.kp"] == 4.0
    assert client.set_parameters({"/pd_controller.kp": 5.0})["/pd_controller.kp"] == 5.0
    refused = client.set_parameters({"/plant.damping": -1.0})
    assert refused["/plant.damping"] == 0.5  # unchanged: the plant's own refusal
    client.pump(5.0, until=lambda: client.last("status"))
    status = client.last("status")
    assert status and status["message"].startswith("/plant.damping: damping=-1.0 is invalid: "), client.texts[-5:]
    answer = client.call_service("/pitch/pause", {"data": True})
    assert answer["payload"]["success"] is True and answer["payload"]["message"].startswith("paused at t ="), answer
    client.close()


@pytest.mark.long(21)
def test_a_lockstep_run_with_the_viewer_attached_equals_the_engine(processes, tmp_path):
    """With its defaults the viewer follows the plant's announced mode: lockstep, so it serves the
    plant's display copy (the loop keeps its speed: bench/live_view.py) and the run stays exact."""
    view, port, log = start_view(processes)
    client = connect(port, ["/pitch/state", "/pitch/moment"])
    run = subprocess.Popen([sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--no-record", "--duration", "2",
                            "--domain", str(DOMAIN_ID)],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    client.pump(120.0, until=lambda: run.poll() is not None)
    out = run.stdout.read()
    assert run.wait() == 0, out
    assert "max |θ_ros − θ_offline| = 0 rad over 2001 states" in out
    client.pump(1.0)
    client.close()
    assert client.messages.get("/pitch/state")  # it watched (counted, never waited for)
    for _ in range(3):  # clients come and go while the viewer runs
        again = connect(port, ["/pitch/state", "/clock"])
        again.close()
    time.sleep(0.5)
    view.send_signal(2)
    assert view.wait(20) == 0 and "Traceback" not in log.read_text(), log.read_text()
    # by default (max_rate -1) a lockstep loop is watched through the plant's display copy
    assert re.search(r"/pitch/state: (shown|received \d+, served \d+, .*; and) \d+ samples of the plant's display copy",
                     log.read_text()), log.read_text()


def test_a_port_in_use_is_one_line_and_exit_2(processes):
    import socket
    taken = socket.socket()
    taken.bind(("127.0.0.1", 0))
    taken.listen()
    port = taken.getsockname()[1]
    proc = processes.node("live_view", name="busy_view", params={"port": port})
    assert proc.wait(60) == 2
    text = (processes.tmp_path / "busy_view.log").read_text()
    assert f"port={port} is invalid: cannot serve on 127.0.0.1: Failed to bind port: Address already in use" in text
    assert "Traceback" not in text
    taken.close()


def test_run_live_in_lockstep_samples_for_display_and_says_how_much(tmp_path):
    """``pitch-sim run --live`` on a lockstep run: the viewer serves the plant's display copy
    (pitch/view/*, at most 60 Hz), the client sees states live and in order, the run stays exact,
    and the account says how many samples were shown. Paced at real time (1 kHz of states, 10 s):
    as fast as possible, 30 s of it took 2.6 s of wall time, and on a busy box the viewer matched
    the copy only after the run had ended."""
    import socket
    import threading

    import websockets

    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    run = subprocess.Popen([sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--no-record", "--composed",
                            "--duration", "10", "--real-time-factor", "1", "--live", str(port), "--domain", str(DOMAIN_ID)],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    lines = []
    threading.Thread(target=lambda: lines.extend(run.stdout), daemon=True).start()
    assert wait_for(lambda: any("live_view: Foxglove WebSocket" in line for line in lines) or run.poll() is not None,
                    timeout=60) and run.poll() is None, "".join(lines)
    assert "states and moment from the plant's display copy at 60 Hz" in "".join(lines)
    client = connect(port, ["/pitch/state", "/pitch/moment", "/clock"])
    try:
        client.pump(120.0, until=lambda: run.poll() is not None)
    except websockets.exceptions.ConnectionClosed:
        pass  # (the run stopped its viewer)
    assert run.wait(60) == 0, "".join(lines)
    time.sleep(0.2)
    out = "".join(lines)
    assert "max |θ_ros − θ_offline| = 0 rad over 10001 states" in out, out
    shown = re.search(r"live_view: /pitch/state: shown (\d+) samples of the plant's display copy \(at most 60 Hz", out)
    assert shown, out
    wall = float(re.search(r"10000 steps in ([\d.]+) s wall", out).group(1))
    seen = len(client.messages.get("/pitch/state", []))
    assert 1 <= seen <= int(shown.group(1)) <= 60 * (wall + 1), (seen, shown.group(0), wall)  # (of 10001 states)
    assert client.messages.get("/pitch/moment") and not client.messages.get("/clock")
    states = [deserialize_message(payload, JointState) for _, payload in client.messages["/pitch/state"]]
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in states]
    assert stamps == sorted(stamps) and all(0 <= s <= 10 for s in stamps)  # newest samples, in order
