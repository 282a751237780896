"""CPU a node process costs to start and stop, and the shares of it that two things took before
they were cut: OpenBLAS's thread pool (base.threads) and ROS's message code generator
(base.message_codegen). The path a user runs: ``python -m pitch_sim.nodes.<node>`` with the pd
scenario file, until it logs that it is up, then SIGINT, as pitch-sim run and ros2 launch end
it. Three cases in the same run, alternated: ``OPENBLAS_NUM_THREADS`` set to the number of cores
(numpy's default, what every process paid before base.threads); the code generator loaded
(``rosidl_generator_py`` imported before the node, so the skip does not apply: what every
process paid before base.message_codegen); the product as shipped. Reported: median CPU seconds
(user + system) per process start.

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


#: How the node's module is started: as shipped, or after importing the code generator's package.
STARTS = {"module": lambda node: ["-m", f"pitch_sim.nodes.{node}"],
          "codegen": lambda node: ["-c", "import rosidl_generator_py, runpy; "
                                         f"runpy.run_module('pitch_sim.nodes.{node}', run_name='__main__', alter_sys=True)"]}


def start_stop(node, env, folder, start="module"):
    """CPU seconds of one start of ``node`` until it says it is up, then SIGINT and exit."""
    ros_args = (["--params-file", str(PD)] if node != "recorder" else
                ["-p", f"output:={folder / f'{time.monotonic_ns()}.mcap'}"])
    args = [sys.executable, *STARTS[start](node), "--ros-args", *ros_args]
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
    cases = {"blas": ({**base, "OPENBLAS_NUM_THREADS": str(os.cpu_count())}, "module"),
             "codegen": (base, "codegen"), "product": (base, "module")}
    cpu = {(node, case): [] for node in READY for case in cases}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeat):
            for node in READY:
                for case, (env, start) in cases.items():  # alternated: the box's speed drifts
                    cpu[node, case].append(start_stop(node, env, Path(tmp), start))
    lines = [f"{os.cpu_count()} cores, {args.repeat} alternated starts per case; CPU s per process start (median):", ""]
    lines.append(f"| node | OPENBLAS_NUM_THREADS={os.cpu_count()} (before base.threads) | code generator loaded "
                 "(before base.message_codegen) | as shipped | ratio to the first | ratio to the second |")
    lines.append("|---|---|---|---|---|---|")
    for node in READY:
        b, g, p = (statistics.median(cpu[node, case]) for case in cases)
        lines.append(f"| {node} | {b:.3f} | {g:.3f} | {p:.3f} | {p / b:.2f}× | {p / g:.2f}× |")
    text = "\n".join(lines)
    print(text)
    if args.write:
        args.write.write_text(f"# Node process start (bench/node_start.py)\n\nCommand: `.venv/bin/python bench/node_start.py "
                              f"--repeat {args.repeat} --domain {args.domain}` ({time.strftime('%Y-%m-%d %H:%M')} UTC)\n\n"
                              + text + "\n")


if __name__ == "__main__":
    main()
