"""pitch-sim analyze on a synthetic one-hour 1 kHz log (3.6 M pitch/state + 3.6 M
pitch/moment = 7.2 M messages, zstd chunks of 1 MiB with CRCs and a data-section CRC as the
recorder writes them, the PD scenario's trajectory), timed
end to end (read + decode + metrics + metrics.json + series.csv, figures optional), next to
decoding the same file's messages with mcap_ros2's DecoderFactory in the same run.

    .venv/bin/python bench/analyze.py [--hours 1] [--baseline-messages 500000] [--plots]
                                      [--log /tmp/pitch_sim_bench_1h.mcap]

The log is generated once and reused (delete it or pass --regenerate). The mcap_ros2
baseline decodes the first --baseline-messages messages (0 = all) and reports messages/s.
Target: the one-hour log analyzed in ≤ 10 s.
"""

import argparse
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def joint_state_records(stamp_ns, theta, q, effort):
    """CDR payloads (n, 84) uint8 of one-joint JointStates (name 'pitch', frame_id '')."""
    dtype = np.dtype({"names": ["head", "sec", "nanosec", "frame", "names", "name", "pos_n", "pos",
                                "vel_n", "vel", "eff_n", "eff"],
                      "formats": ["<u4", "<i4", "<u4", "V8", "<u4", "V12", "<u4", "<f8", "<u4", "<f8", "<u4", "<f8"],
                      "offsets": [0, 4, 8, 12, 20, 24, 36, 44, 52, 60, 68, 76], "itemsize": 84})
    rec = np.zeros(stamp_ns.size, dtype)
    rec["head"] = 0x00000100
    rec["sec"], rec["nanosec"] = np.divmod(stamp_ns, 1_000_000_000)
    rec["frame"] = np.void(struct.pack("<I", 1) + b"\0" * 4)
    rec["names"] = 1
    rec["name"] = np.void(struct.pack("<I", 6) + b"pitch\0\0\0")
    rec["pos_n"] = rec["vel_n"] = rec["eff_n"] = 1
    rec["pos"], rec["vel"], rec["eff"] = theta, q, effort
    return rec.view(np.uint8).reshape(-1, 84)


def generate(path, hours):
    """Write the synthetic log; returns the number of messages."""
    from mcap.writer import CompressionType, Writer

    from pitch_sim.base.resources import config_path
    from pitch_sim.core.scenario import Scenario
    from pitch_sim.logs import rosbag_schema
    from pitch_sim.sim.engine import simulate_scenario

    scenario = Scenario.from_yaml(config_path("pd"))
    scenario.duration = 3600.0 * hours
    tr = simulate_scenario(scenario)
    n = tr.t.size
    stamp = np.arange(n, dtype=np.int64) * 1_000_000
    effort = np.concatenate([[0.0], tr.moment[:-1]])
    states = joint_state_records(stamp, tr.theta, tr.q, effort)
    command = tr.moment - np.asarray(scenario.inputs(tr.t), float)
    moments = np.zeros((n, 12), np.uint8)
    moments[:, 1] = 1
    moments[:, 4:] = command.astype("<f8").view(np.uint8).reshape(-1, 8)
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=1 << 20, compression=CompressionType.ZSTD, enable_data_crcs=True)  # as the recorder
        w.start(profile="ros2", library="bench")
        w.add_metadata("pitch_sim", {"scenario_yaml": scenario.to_yaml(), "scenario_file": "pd_1h.yaml"})
        ids = []
        for topic, type_name in (("/pitch/state", "sensor_msgs/msg/JointState"), ("/pitch/moment", "std_msgs/msg/Float64")):
            sid = w.register_schema(type_name, "ros2msg", rosbag_schema.full_definition(type_name).encode())
            ids.append(w.register_channel(topic, "cdr", sid, rosbag_schema.channel_metadata([rosbag_schema.qos_dict()])))
        add, t0 = w.add_message, 1_800_000_000 * 10**9
        state_bytes, moment_bytes = states.tobytes(), moments.tobytes()
        for k in range(n):
            t = t0 + k * 1_000_000
            add(ids[0], t, state_bytes[84 * k:84 * k + 84], t - 20_000, k + 1)
            add(ids[1], t + 50_000, moment_bytes[12 * k:12 * k + 12], t + 40_000, k + 1)
        w.finish()
    return 2 * n


def baseline(path, limit):
    """(messages, seconds) decoding with mcap_ros2's DecoderFactory (iter_decoded_messages)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    count = 0
    start = time.perf_counter()
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _ in reader.iter_decoded_messages(log_time_order=False):
            count += 1
            if limit and count >= limit:
                break
    return count, time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--log", default=None, help="synthetic log path (default /tmp/pitch_sim_bench_<h>h.mcap)")
    parser.add_argument("--regenerate", action="store_true")
    parser.add_argument("--baseline-messages", type=int, default=500_000)
    parser.add_argument("--plots", action="store_true", help="include the figures in the timing")
    args = parser.parse_args()

    from pitch_sim.cli import main as cli

    path = Path(args.log or f"/tmp/pitch_sim_bench_{args.hours:g}h.mcap")
    if args.regenerate or not path.exists():
        start = time.perf_counter()
        n = generate(path, args.hours)
        print(f"generated {path}: {n} messages, {path.stat().st_size / 1e6:.1f} MB in {time.perf_counter() - start:.1f} s")
    out = Path(tempfile.mkdtemp(prefix="bench_analyze_"))
    argv = ["analyze", str(path), "--out", str(out)] + ([] if args.plots else ["--no-plots"])
    start = time.perf_counter()
    code = cli(argv)
    elapsed = time.perf_counter() - start
    from pitch_sim.logs.reader import read_log
    start = time.perf_counter()
    log = read_log(path)
    read_only = time.perf_counter() - start
    n = log.message_count()
    print(f"pitch-sim analyze (exit {code}, {'with' if args.plots else 'without'} figures): {elapsed:.2f} s for "
          f"{n} messages = {n / elapsed:,.0f} messages/s; read + decode alone {read_only:.2f} s = "
          f"{n / read_only:,.0f} messages/s")
    count, seconds = baseline(path, args.baseline_messages)
    rate = count / seconds
    print(f"mcap_ros2 DecoderFactory: {count} messages in {seconds:.2f} s = {rate:,.0f} messages/s "
          f"(all {n}: ≈ {n / rate:.0f} s); fast decoder is {n / read_only / rate:.0f}× faster")


if __name__ == "__main__":
    main()
