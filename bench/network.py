"""Lockstep across a lossy link: steps/s, timeouts and exactness of ``pitch-sim run`` with the
controller on another host, under 0/1/5 % loss each way at 2 ms and 20 ms one-way delay, with
Fast DDS's default reliability timing ("before") and config/fastdds.xml ("after"), side by
side in one run; plus both on one host (shared memory, no relay) for the profile's cost there.

    sudo .venv/bin/python bench/network.py [--steps 400 --steps-slow 100] [--domain 66]
                                           [--write bench/results/network.md]

Hosts are network namespaces on one bridge (pitch_sim.netlab); the plant's link goes through
the user-space relay (delay, seeded loss). Each run is what a user types: on the plant's host
``pitch-sim run pd --discovery subnet --external pd_controller --no-record`` (plant +
collector + offline self-check), on the controller's host ``python -m
pitch_sim.nodes.pd_controller``. steps/s = steps / the plant's wall time from start to finish.
Needs root.
"""

import argparse
import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pitch_sim import launcher  # noqa: E402
from pitch_sim.netlab import hosts  # noqa: E402
from pitch_sim.resources import config_path  # noqa: E402

LINE = re.compile(r"max \|θ_ros − θ_offline\| = (\S+) rad over (\d+) states; (\d+) steps in (\S+) s wall "
                  r"\(\S+ steps/s\); timeouts (\d+)")
PROFILES = {"before": "none", "after": str(ROOT / "config" / "fastdds.xml")}


def scenario_args(steps):
    return ["pd", "--duration", f"{steps * 0.001:g}", "--theta0", "0.2", "--input-time", "0.01"]


def run_once(plant_host, control_host, domain, steps, profile):
    """One pitch-sim run with the controller on ``control_host``: (steps/s, timeouts, max dev)."""
    env = launcher.ros_environment(domain, "subnet" if plant_host else "localhost", PROFILES[profile])
    run_argv = [sys.executable, "-m", "pitch_sim.cli", "run", *scenario_args(steps), "--domain", str(domain),
                "--no-record", "--timeout", "900"]
    controller = None  # on one host pitch-sim run starts the controller itself
    if plant_host is not None:
        run_argv = plant_host.command(run_argv + ["--discovery", "subnet", "--external", "pd_controller"])
        controller = subprocess.Popen(control_host.command(launcher.node_command("pd_controller", config_path("pd"))),
                                      env=env, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        out = subprocess.run(run_argv, env=env, capture_output=True, text=True, timeout=1200)
    finally:
        if controller is not None:
            launcher.stop_process(controller)
    match = LINE.search(out.stdout)
    if out.returncode != 0 or not match:
        raise RuntimeError(f"pitch-sim run failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
    deviation, _, done, wall, timeouts = match.groups()
    return int(done) / float(wall), int(timeouts), float(deviation)


def frames(before, after):
    """Frames forwarded and dropped per direction between two relay stats."""
    return {d: {k: after[d][k] - before[d][k] for k in ("forwarded", "dropped")} for d in ("a>b", "b>a")}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400, help="lockstep steps per run at 2 ms delay")
    parser.add_argument("--steps-slow", type=int, default=100, help="lockstep steps per run at 20 ms delay")
    parser.add_argument("--domain", type=int, default=66)
    parser.add_argument("--seed", type=int, default=1, help="relay RNG seed")
    parser.add_argument("--write", default=None, help="also write the table (markdown) to this file")
    args = parser.parse_args()
    reason = hosts.unavailable()
    if reason:
        print(f"bench/network.py: error: {reason}", file=sys.stderr)
        return 2
    load_start = os.getloadavg()
    rows = []

    def measure(label, steps, plant_host=None, control_host=None, link=None):
        row = {"link": label, "steps": steps}
        for profile in PROFILES:
            stats = link.stats() if link else None
            rate, timeouts, deviation = run_once(plant_host, control_host, args.domain, steps, profile)
            row[profile] = (rate, timeouts, deviation, frames(stats, link.stats()) if link else None)
            print(f"{label:>22} {profile:>6}: {rate:8.1f} steps/s, timeouts {timeouts:3d}, "
                  f"max |Δθ| {deviation:.3g} rad", flush=True)
        rows.append(row)

    measure("one host, no relay", args.steps * 10)
    for delay, steps in ((0.002, args.steps), (0.020, args.steps_slow)):
        with hosts.Lab(prefix=f"bn{os.getpid() % 10000}") as lab:
            plant = lab.add_host("plant", delay=delay, impaired=True, seed=args.seed)
            control = lab.add_host("control")
            for loss in (0.0, 0.01, 0.05):
                plant.link.set(loss=loss)
                measure(f"{delay * 1e3:g} ms, {loss:.0%} loss", steps, plant, control, plant.link)
    load_end = os.getloadavg()

    lines = ["| link (one-way delay, loss each way) | steps | before: steps/s | before: timeouts | "
             "before: max \\|Δθ\\| rad | after: steps/s | after: timeouts | after: max \\|Δθ\\| rad | "
             "after / before | frames/step after (out, in) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        b, a = row["before"], row["after"]
        per_step = (f"{a[3]['a>b']['forwarded'] / row['steps']:.1f}, {a[3]['b>a']['forwarded'] / row['steps']:.1f}"
                    if a[3] else "—")
        lines.append(f"| {row['link']} | {row['steps']} | {b[0]:,.1f} | {b[1]} | {b[2]:.3g} | {a[0]:,.1f} | {a[1]} | "
                     f"{a[2]:.3g} | {a[0] / b[0]:.2f} | {per_step} |")
    table = "\n".join(lines)
    print()
    print(table)
    print(f"\nload average (1, 5, 15 min) at start {load_start}, at end {load_end}")
    if args.write:
        Path(args.write).write_text(table + f"\n\nload average (1, 5, 15 min) at start "
                                    f"{tuple(round(x, 2) for x in load_start)}, at end "
                                    f"{tuple(round(x, 2) for x in load_end)}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
