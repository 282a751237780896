"""CPU a node process costs to start and stop, and the share of it that OpenBLAS's thread pool
took (base.threads). The path a user runs: ``python -m pitch_sim.nodes.<node>`` with the pd
scenario file, until it logs that it is up, then SIGINT, as pitch-sim run and ros2 launch end
it. Baseline in the same run, alternated: ``OPENBLAS_NUM_THREADS`` set to the number of cores
(numpy's default, what every process paid before base.threads); product: the variable unset
(the node sets 1). Reported: median CPU seconds (user + system) per process start.

    .venv/bin/python bench/node_start.py [--repeat 8] [--domain 12] [--write bench/results/node_start.md]
"""

import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from report import arguments, ros_environment

ROOT = Path(__file__).resolve().parent.parent
PD = ROOT / "config" / "pd.yaml"
#: What each node logs once it is up.
READY = {"pd_controller": "pd_controller", "plant": "waiting for", "recorder": "recording"}


def start_stop(node, env, folder):
    """CPU seconds of one start of ``node`` until it says it is up, then SIGINT and exit."""
    args = [sys.executable, "-m", f"pitch_sim.nodes.{node}", "--ros-args", "--params-file", str(PD)]
    if node == "recorder":
        args = [sys.executable, "-m", "pitch_sim.nodes.recorder", "--ros-args", "-p",
                f"output:={folder / f'{time.monotonic_ns()}.mcap'}"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryFile() as out:
        proc = subprocess.Popen(args, env=env, stdout=out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            out.seek(0)
            if READY[node] in out.read().decode(errors="replace"):
                break
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        proc.wait(60)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def main():
    args = arguments(__doc__, repeat=8, domain=12).parse_args()
    base = ros_environment(ROS_DOMAIN_ID=str(args.domain), PYTHONUNBUFFERED="1")
    base.pop("OPENBLAS_NUM_THREADS", None)
    cases = {"baseline": {**base, "OPENBLAS_NUM_THREADS": str(os.cpu_count())}, "product": base}
    cpu = {(node, case): [] for node in READY for case in cases}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeat):
            for node in READY:
                for case, env in cases.items():  # alternated: the box's speed drifts
                    cpu[node, case].append(start_stop(node, env, Path(tmp)))
    lines = [f"{os.cpu_count()} cores, {args.repeat} alternated starts per case; CPU s per process start (median):", ""]
    lines.append("| node | OPENBLAS_NUM_THREADS=%d (before) | unset, the node sets 1 | ratio |" % os.cpu_count())
    lines.append("|---|---|---|---|")
    for node in READY:
        b, p = statistics.median(cpu[node, "baseline"]), statistics.median(cpu[node, "product"])
        lines.append(f"| {node} | {b:.3f} | {p:.3f} | {p / b:.2f}× |")
    text = "\n".join(lines)
    print(text)
    if args.write:
        args.write.write_text(f"# Node process start (bench/node_start.py)\n\nCommand: `.venv/bin/python bench/node_start.py "
                              f"--repeat {args.repeat} --domain {args.domain}` ({time.strftime('%Y-%m-%d %H:%M')} UTC)\n\n"
                              + text + "\n")


if __name__ == "__main__":
    main()
