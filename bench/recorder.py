"""Recorder at 1 kHz: plant (realtime, real_time_factor 1, dt = 1 ms) + pd_controller +
recorder processes for --duration s; reports per topic (state, moment, clock) the messages
received/written (recorder's count), in the file, and lost (gaps in the publishers'
sequence numbers recorded with each message), the recorder's CPU (user+system over wall)
and the file size. (In realtime mode the controller answers only the states it gets in
time, so pitch/moment has fewer messages than pitch/state; that is not a recorder loss.)

    .venv/bin/python bench/recorder.py [--duration 600] [--domain 27] [--compression zstd]

Target: no pitch/state or pitch/moment message lost at 1 kHz.
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def cpu_seconds(pid):
    """user + system CPU seconds of a process (from /proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def publication_sequences(path):
    """{topic: (first, last) publication sequence number} from the MCAP message records."""
    from mcap.reader import make_reader
    out = {}
    with open(path, "rb") as fh:
        for _, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            first, last = out.get(channel.topic, (message.sequence, message.sequence))
            out[channel.topic] = (min(first, message.sequence), max(last, message.sequence))
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="simulated = wall seconds")
    parser.add_argument("--domain", type=int, default=27)
    parser.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    args = parser.parse_args()

    from pitch_sim.base.resources import config_path
    from pitch_sim.logs.reader import read_log
    from pitch_sim.runs.plan import node_command, ros_environment

    env = ros_environment(args.domain)
    tmp = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    log_path = tmp / "bench.mcap"
    scenario = config_path("pd")
    steps = int(round(args.duration / 0.001))
    plant = node_command("plant", scenario, {"mode": "realtime", "real_time_factor": 1.0,
                                             "duration": args.duration, "state_subscribers": 2,
                                             "qos_depth": 1000})
    controller = node_command("pd_controller", scenario)
    recorder = node_command("recorder", scenario, {
        "output": str(log_path), "compression": args.compression, "scenario": str(scenario),
        "wait_for_publishers": ["/clock", "pitch/moment"]})
    outs = {name: open(tmp / f"{name}.log", "wb") for name in ("plant", "controller", "recorder")}
    procs = {}
    try:
        procs["recorder"] = subprocess.Popen(recorder, env=env, stdout=outs["recorder"], stderr=subprocess.STDOUT)
        procs["controller"] = subprocess.Popen(controller, env=env, stdout=outs["controller"], stderr=subprocess.STDOUT)
        procs["plant"] = subprocess.Popen(plant, env=env, stdout=outs["plant"], stderr=subprocess.STDOUT)
        start = time.monotonic()
        cpu0 = cpu_seconds(procs["recorder"].pid)
        plant_log = tmp / "plant.log"
        while time.monotonic() - start < args.duration + 60:
            if b"finished" in plant_log.read_bytes():
                break
            time.sleep(0.5)
        time.sleep(1.0)
        wall = time.monotonic() - start
        cpu = cpu_seconds(procs["recorder"].pid) - cpu0
    finally:
        for name in ("recorder", "controller", "plant"):  # recorder first: it drains while they are alive
            p = procs.get(name)
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(30)
                except subprocess.TimeoutExpired:
                    p.kill()
        for fh in outs.values():
            fh.close()
    report = [line for line in (tmp / "recorder.log").read_text().splitlines() if line.startswith("[recorder]")]
    log = read_log(log_path)
    counts = log.topics()
    size = log_path.stat().st_size
    print(f"duration {args.duration:g} s at 1 kHz ({steps + 1} states expected), compression {args.compression}")
    for line in report:
        print("  " + line)
    sequences = publication_sequences(log_path)
    for topic in ("/pitch/state", "/pitch/moment", "/clock"):
        n = counts.get(topic, ("", 0))[1]
        seq = sequences.get(topic)
        if seq is None:
            print(f"  {topic}: none in the file")
            continue
        span = seq[1] - seq[0] + 1
        print(f"  {topic}: {n} in the file; publisher sequence {seq[0]}…{seq[1]} ({span} published "
              f"while recording) → lost {span - n}; published before the recorder matched: {seq[0] - 1}")
    print(f"  recorder CPU {cpu:.1f} s over {wall:.1f} s wall = {100 * cpu / wall:.1f} % of one core")
    print(f"  file {size / 1e6:.2f} MB ({size / max(1, log.message_count()):.1f} B/message), "
          f"complete={log.complete}; logs in {tmp}")


if __name__ == "__main__":
    main()
