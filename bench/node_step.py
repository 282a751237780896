"""CPU a lockstep step costs the plant and pd_controller processes, against the same run of
another revision (the baseline) measured in the same run, alternated.

    .venv/bin/python bench/node_step.py [--baseline 962f295] [--repeat 3] [--domain 13] [--write FILE]

The path a user runs: ``pitch-sim run pd --no-record`` (plant and pd_controller processes over
DDS, lockstep), once with ``--duration 1`` and once with the scenario's 6 s; CPU seconds (user
+ system) of each node process are sampled from /proc every 20 ms until it exits, and a step
costs (CPU at 6 s − CPU at 1 s) / 5000 steps, so start-up and shutdown cancel out. The
baseline is ``git archive REV`` in a temporary folder, imported instead of this tree
(PYTHONPATH; every run starts in another temporary folder, so no current directory shadows
either tree). Default baseline: the commit before the
nodes published and read states as bytes (pitch_sim/nodes/wire.py). Beside it, the cost of one
state written and read by rclpy's serialization and by nodes.wire, in this process.
"""

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from report import arguments, header, publish, ros_environment, stamped

ROOT = Path(__file__).resolve().parent.parent
NODES = ("plant", "pd_controller")


def node_cpu(argv, env, cwd):
    """{node: CPU s} of the node processes started by ``argv``, sampled until the run ends."""
    tick = os.sysconf("SC_CLK_TCK")
    proc = subprocess.Popen(argv, env=env, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seen = {}
    while proc.poll() is None:
        for pid in os.listdir("/proc"):
            if not pid.isdigit():
                continue
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                stat = Path(f"/proc/{pid}/stat").read_text()
            except OSError:
                continue
            node = next((n for n in NODES if f"pitch_sim.nodes.{n}".encode() in cmd), None)
            if node is None:
                continue
            fields = stat[stat.rfind(")") + 2:].split()
            if int(fields[1]) != proc.pid:  # a child of this run only
                continue
            seen[node, pid] = (int(fields[11]) + int(fields[12])) / tick
        time.sleep(0.02)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)}: exit {proc.returncode}")
    return {n: sum(v for (k, _), v in seen.items() if k == n) for n in NODES}


def per_message():
    """[(what, µs per message by rclpy's serialization, µs by nodes.wire)] for a state written
    and a state read, in this process (timeit, best of 5 × 20,000)."""
    import timeit

    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    from pitch_sim.nodes import topics, wire

    msg, writer, reader = topics.state_message(), wire.StateWriter(topics.state_message()), wire.StateReader()
    data = writer.state(2_000_000_000, 0.5, -0.25, 1.0)

    def best(f):
        return min(timeit.repeat(f, number=20000, repeat=5)) / 20000 * 1e6
    return [("write a state", best(lambda: (topics.fill_state(msg, 2_000_000_000, 0.5, -0.25, 1.0),
                                            serialize_message(msg))),
             best(lambda: writer.state(2_000_000_000, 0.5, -0.25, 1.0))),
            ("read a state", best(lambda: deserialize_message(data, JointState)), best(lambda: reader.read(data)))]


def main():
    parser = arguments(__doc__, repeat=3, domain=13)
    parser.add_argument("--baseline", default="962f295")
    args = parser.parse_args()
    env = ros_environment()
    with tempfile.TemporaryDirectory() as tmp:
        tree, out = Path(tmp) / "baseline", Path(tmp) / "out"
        tree.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.baseline], capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive.stdout, check=True)
        cases = {"baseline": {**env, "PYTHONPATH": str(tree)}, "product": env}
        for case, where in (("baseline", tree), ("product", ROOT)):
            check = subprocess.run([sys.executable, "-c", "import pitch_sim; print(pitch_sim.__file__)"],
                                   env=cases[case], cwd=tmp, capture_output=True, text=True, check=True)
            assert check.stdout.startswith(str(where)), (case, check.stdout)
        per_step = {(n, c): [] for n in NODES for c in cases}
        for _ in range(args.repeat):
            for case, case_env in cases.items():  # alternated: the box's speed drifts
                cpu = {}
                for duration in ("1", "6"):
                    cpu[duration] = node_cpu([sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--no-record",
                                              "--no-plots", "--out", str(out), "--domain", str(args.domain),
                                              "--duration", duration], case_env, tmp)
                for n in NODES:
                    per_step[n, case].append((cpu["6"][n] - cpu["1"][n]) / 5000 * 1e3)
    lines = [f"{os.cpu_count()} cores, {args.repeat} alternated repetitions; CPU ms per lockstep step "
             f"(median; each repetition: [run of 6 s] − [run of 1 s], / 5000 steps):", "",
             f"| node | baseline {args.baseline} | this tree | ratio |", "|---|---|---|---|"]
    for n in NODES:
        b, p = statistics.median(per_step[n, "baseline"]), statistics.median(per_step[n, "product"])
        lines.append(f"| {n} | {b:.3f} | {p:.3f} | {p / b:.2f}× |")
    lines += ["", "| per message (timeit, best of 5 × 20,000) | rclpy.serialization [µs] | nodes.wire [µs] | ratio |",
              "|---|---|---|---|"]
    lines += [f"| {what} | {a:.1f} | {b:.1f} | {b / a:.2f}× |" for what, a, b in per_message()]
    lines += ["", "each repetition (baseline / this tree): " + "; ".join(
        f"{n} " + ", ".join(f"{b:.3f}/{p:.3f}" for b, p in zip(per_step[n, 'baseline'], per_step[n, 'product']))
        for n in NODES)]
    command = stamped(f".venv/bin/python bench/node_step.py --baseline {args.baseline} --repeat {args.repeat} "
                      f"--domain {args.domain}")
    publish(header("CPU per lockstep step of the node processes (bench/node_step.py)", __doc__, command) + lines, args.write)


if __name__ == "__main__":
    main()
