"""Lockstep speed with live_view attached: ``pitch-sim run pd`` (both layouts) alone, with a
live_view process on the domain that no client watches, with a plain rclpy subscriber of the
same topics, with live_view whose Foxglove WebSocket client (this process) subscribes to
every channel, and with that viewer serving the plant's display copy (``max_rate`` 60, what
``pitch-sim run --live`` does in lockstep), alternated, same run; and the same for pd_noisy (pitch/truth too). Reads each
run's own self-check line (steps/s of the plant, and max |θ_ros − θ_offline|, which must stay 0).

    .venv/bin/python bench/live_view.py [--duration 20] [--repeat 3] [--domain 63] [--out FILE]
"""

import argparse
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path
from statistics import median

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))

from report import header, publish  # noqa: E402  (bench/report.py)
CHECK = re.compile(r"max \|θ_ros − θ_offline\| = (\S+) rad over (\d+) states; (\d+) steps in (\S+) s wall \(([\d,]+) steps/s\)")


def run(scenario, duration, domain, composed):
    argv = [sys.executable, "-m", "pitch_sim.cli", "run", scenario, "--duration", str(duration), "--no-record",
            "--domain", str(domain)] + (["--composed"] if composed else [])
    out = subprocess.run(argv, capture_output=True, text=True, timeout=600, cwd="/tmp")
    m = CHECK.search(out.stdout)
    if out.returncode != 0 or not m:
        raise SystemExit(f"run failed: {out.stdout[-2000:]}\n{out.stderr[-2000:]}")
    return float(m.group(5).replace(",", "")), m.group(1)


class Viewer:
    """live_view on the domain plus a client subscribed to every channel, pumped in a thread."""

    def __init__(self, domain, reliability="reliable", subscribe=True, max_rate=0.0):
        from live_client import LiveClient
        from pitch_sim.runs.plan import node_module, ros_environment
        self.log = open("/tmp/bench_live_view.log", "w+")
        self.proc = subprocess.Popen([*node_module("live_view"), "-p", "port:=0", "-p", f"reliability:={reliability}",
                                      "-p", f"max_rate:={max_rate!r}"], env=ros_environment(domain),
                                     stdout=self.log, stderr=subprocess.STDOUT, process_group=0)
        for _ in range(600):
            self.log.seek(0)
            found = re.search(r"ws://127\.0\.0\.1:(\d+)", self.log.read())
            if found:
                break
            time.sleep(0.05)
        self.client = LiveClient(f"ws://127.0.0.1:{found.group(1)}")
        self.client.pump(10.0, until=lambda: len(self.client.channels) >= 7)
        if subscribe:
            self.client.subscribe(sorted(self.client.channels))
        self.stop, self.thread = False, threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self):
        while not self.stop:
            self.client.pump(0.2)

    def received(self):
        return sum(len(v) for v in self.client.messages.values())

    def close(self):
        self.stop = True
        self.thread.join(5)
        self.client.close()
        self.proc.send_signal(2)
        self.proc.wait(20)


class PlainSubscriber:
    """The baseline: a plain rclpy process subscribing raw and reliable to the same topics (what
    ``ros2 topic echo`` or any other DDS reader of the loop costs its writers)."""

    CODE = (
        "import rclpy\n"
        "from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy\n"
        "from sensor_msgs.msg import JointState\nfrom std_msgs.msg import Float64\n"
        "from rosgraph_msgs.msg import Clock\n"
        "rclpy.init(); n = rclpy.create_node('plain_subscriber')\n"
        "q = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10000)\n"
        "count = [0]\n"
        "for t, m in (('pitch/state', JointState), ('pitch/truth', JointState), ('pitch/moment', Float64), "
        "('/clock', Clock)):\n"
        "    n.create_subscription(m, t, lambda d: count.__setitem__(0, count[0] + 1), q, raw=True)\n"
        "print('ready', flush=True)\nrclpy.spin(n)\n")

    def __init__(self, domain):
        from pitch_sim.runs.plan import ros_environment
        self.proc = subprocess.Popen([sys.executable, "-c", self.CODE], env=ros_environment(domain),
                                     stdout=subprocess.PIPE, text=True, process_group=0)
        self.proc.stdout.readline()
        time.sleep(1.0)

    def close(self):
        self.proc.kill()
        self.proc.wait(20)


def write(rows, args):
    """The result page of ``rows`` (see main)."""
    lines = header("Lockstep with live_view attached", __doc__,
                   f".venv/bin/python bench/live_view.py --duration {args.duration:g} --repeat {args.repeat}")
    lines += ["| scenario | layout | steps/s alone | with live_view, no client | with a plain rclpy subscriber process | "
              "with live_view + client | live_view + client / plain subscriber | live_view at 60 Hz + client | "
              "60 Hz / alone | max \\|θ_ros − θ_offline\\| | messages the client received per run (every / 60 Hz) |",
              "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {s} | {lay} | {a:,.0f} | {i:,.0f} | {o:,.0f} | {b:,.0f} | {r:.2f} | {m:,.0f} | {mr:.2f} | {d} | "
              f"{n:,} / {k:,} |" for s, lay, a, i, o, b, r, m, mr, d, n, k in rows]
    lines += ["", f"Medians of {args.repeat} alternated runs of {args.duration:g} s simulated each, 2-core machine."]
    publish(lines, args.out)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--domain", type=int, default=63)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    rows = []
    for scenario in ("pd", "pd_noisy"):
        for composed in (False, True):
            rates = {"alone": [], "idle": [], "plain": [], "watched": [], "sampled": []}
            deviations, received, shown = set(), 0, 0
            attach = {"alone": lambda: None, "idle": lambda: Viewer(args.domain, subscribe=False),
                      "plain": lambda: PlainSubscriber(args.domain), "watched": lambda: Viewer(args.domain),
                      "sampled": lambda: Viewer(args.domain, max_rate=60.0)}
            for _ in range(args.repeat):
                for kind, make in attach.items():  # alternated, in one run
                    beside = make()
                    try:
                        rate, dev = run(scenario, args.duration, args.domain, composed)
                        if kind == "watched":
                            time.sleep(1.0)
                            received += beside.received()
                        if kind == "sampled":
                            time.sleep(0.5)
                            shown += beside.received()
                    finally:
                        if beside is not None:
                            beside.close()
                    rates[kind].append(rate)
                    deviations.add(dev)
            plain, idle, other, watched, sampled = (rates[k] for k in ("alone", "idle", "plain", "watched", "sampled"))
            layout = "composed" if composed else "processes"
            rows.append((scenario, layout, median(plain), median(idle), median(other), median(watched),
                         median(watched) / median(other), median(sampled), median(sampled) / median(plain),
                         ", ".join(sorted(deviations)), received // args.repeat, shown // args.repeat))
            print(rows[-1], flush=True)
    write(rows, args)


if __name__ == "__main__":
    main()
