"""Real-time mode at 1 kHz: plant (mode realtime) + pd_controller processes for a fixed wall time.

    .venv/bin/python bench/realtime.py [--duration 60] [--dt 0.001] [--domain 11]

Reports, from the plant's final /diagnostics: sim − wall drift at the end, overruns (late
wakeups that integrated missed steps), and state→command latency p50/p99 (plant publish of
state n to receipt of its command). Targets: drift ≤ 1 ms, p99 ≤ 1 ms on an idle machine.
"""

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--dt", type=float, default=0.001)
    parser.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "11") or 11))
    args = parser.parse_args()

    os.environ.update(ROS_DOMAIN_ID=str(args.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray

    from pitch_sim.nodes.plant_diagnostics import plant_values
    from pitch_sim.runs.plan import node_command

    scenario = ROOT / "config" / "pd.yaml"
    plant = node_command("plant", scenario, {"mode": "realtime", "dt": args.dt,
                                             "duration": args.duration, "state_subscribers": 1})
    controller = node_command("pd_controller", scenario)
    rclpy.init()
    node = rclpy.create_node("bench_realtime")
    last = {}

    def on_diagnostics(msg):
        last.update(plant_values(msg) or {})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 10)
    procs = [subprocess.Popen(controller, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
             subprocess.Popen(plant, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.monotonic() + args.duration + 60
        while last.get("mode") != "finished" and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.2)
    finally:
        for p in reversed(procs):
            p.send_signal(2)
            p.wait(10)
        rclpy.try_shutdown()
    if last.get("mode") != "finished":
        print("run did not finish", last)
        return 1
    drift = float(last["sim_minus_wall"])
    p50, p99 = float(last["latency_p50"]), float(last["latency_p99"])
    print(f"| measure | value | target |\n|---|---|---|\n"
          f"| steps | {last['steps']} in {float(last['wall_time']):.3f} s wall | {round(args.duration / args.dt)} |\n"
          f"| sim − wall at the end | {drift * 1e3:+.3f} ms | ≤ 1 ms |\n"
          f"| overruns (late wakeups) | {last['overruns']} ({last['late_steps']} steps caught up) | — |\n"
          f"| state→command latency p50 | {p50 * 1e3:.3f} ms | — |\n"
          f"| state→command latency p99 | {p99 * 1e3:.3f} ms | ≤ 1 ms |\n"
          f"| command timeouts | {last['command_timeouts']} | 0 |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
