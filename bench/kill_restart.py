"""Does a running pd_controller answer a plant started after another plant was SIGKILLed? Each
round: a plant (pd scenario, 30 s) starts under the running controller and recorder, is killed
at a random instant 0.05–0.6 s after it started stepping, and a new plant runs 0.5 s; the round
is stalled when the new plant logs a command timeout or does not finish. ``--loops`` loops run
at once, each on its own domain; a robustness check, not a timing (no baseline: a stall is a
count). With ``--transport udp`` every process runs with ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``.

    .venv/bin/python bench/kill_restart.py [--repeat 8] [--loops 3] [--paced] [--transport shm|udp]
        [--domain 91] [--write FILE]

Why: doc/nodes.md "Faults" (a controller that stayed deaf to a restarted plant once).
"""

import random
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path

from report import arguments, header, publish, ros_environment, stamped

from pitch_sim.runs.plan import node_command

ROOT = Path(__file__).resolve().parent.parent
PD = ROOT / "config" / "pd.yaml"


def node(name, env, log, **params):
    with open(log, "wb") as out:
        return subprocess.Popen(node_command(name, PD, params), stdout=out, stderr=subprocess.STDOUT, env=env)


def wait_for_text(path, text, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if text in Path(path).read_text(errors="replace"):
            return True
        time.sleep(0.05)
    return False


def one_loop(domain, rounds, paced, env, folder, stalled):
    """Run ``rounds`` rounds on ``domain``; append the stalled round numbers to ``stalled``."""
    env = {**env, "ROS_DOMAIN_ID": str(domain)}
    rng = random.Random(domain)
    controller = node("pd_controller", env, folder / f"ctl.{domain}.log")
    recorder = node("recorder", env, folder / f"rec.{domain}.log", output=folder / f"rec.{domain}.mcap")
    try:
        for r in range(rounds):
            log1, log2 = folder / f"p1.{domain}.{r}.log", folder / f"p2.{domain}.{r}.log"
            first = node("plant", env, log1, duration=30.0, linger=0.0, state_subscribers=2,
                         **({"real_time_factor": 1.0} if paced else {}))
            wait_for_text(log1, "starting:", 30)
            time.sleep(rng.uniform(0.05, 0.6))
            first.send_signal(signal.SIGKILL)
            first.wait()
            second = node("plant", env, log2, duration=0.5, linger=0.0, state_subscribers=2,
                          start_timeout=5.0, command_timeout=0.5)
            try:
                second.wait(60)
            except subprocess.TimeoutExpired:
                second.kill()
            text = log2.read_text(errors="replace")
            if "finished at" not in text or "no command" in text:
                stalled.append((domain, r, [line for line in text.splitlines() if "WARN" in line][:3]))
    finally:
        for proc in (controller, recorder):
            proc.send_signal(signal.SIGINT)
            proc.wait(30)


def main():
    parser = arguments(__doc__, repeat=8, domain=91)
    parser.add_argument("--loops", type=int, default=3)
    parser.add_argument("--paced", action="store_true", help="the killed plant runs at real time")
    parser.add_argument("--transport", choices=("shm", "udp"), default="shm")
    args = parser.parse_args()
    env = ros_environment(**({"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"} if args.transport == "udp" else {}))
    stalled = []
    with tempfile.TemporaryDirectory() as tmp:
        loops = [threading.Thread(target=one_loop, args=(args.domain + k, args.repeat, args.paced, env, Path(tmp),
                                                         stalled)) for k in range(args.loops)]
        for loop in loops:
            loop.start()
        for loop in loops:
            loop.join()
    total = args.repeat * args.loops
    lines = [f"{total} rounds ({args.loops} loops at once, {args.repeat} each, killed plant "
             f"{'paced at real time' if args.paced else 'in lockstep'}, transport {args.transport}): "
             f"{len(stalled)} stalled", ""]
    for domain, r, warnings in stalled:
        lines += [f"- domain {domain}, round {r}; the new plant's first warnings:"] + [f"  - `{w}`" for w in warnings]
    command = stamped(f".venv/bin/python bench/kill_restart.py --repeat {args.repeat} --loops {args.loops}"
                      f"{' --paced' if args.paced else ''} --transport {args.transport} --domain {args.domain}")
    publish(header("A plant restarted after SIGKILL under a running controller (bench/kill_restart.py)",
                   __doc__, command) + lines, args.write)
    return 1 if stalled else 0


if __name__ == "__main__":
    raise SystemExit(main())
