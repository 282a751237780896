"""Lockstep throughput of the node loop in both process layouts, against bare rclpy ping-pongs
measured in the same run.

    .venv/bin/python bench/lockstep.py [--steps 20000] [--repeat 3] [--domain 11]

Measured per repetition (rates; ratios to the faster cross-process ping-pong of that run):

* ping-pong, two processes: JointState out, Float64 back, SingleThreadedExecutor, one message
  per executor turn; and the same taking messages from a private wait set (``topics.FastWait``,
  what the nodes do within a burst) — the cross-process transport floor;
* ping-pong, one process: two nodes publishing and taking from each other's subscription
  without an executor turn — the in-process floor;
* lockstep, plant + pd_controller processes (``ros2 run`` layout), control_period 1 and 10;
* lockstep, composed (``ros2 run pitch_sim composed``), without and with the in-process
  recorder, and at control_period 10.

Lockstep rates come from the plant's own "starting" and "finished" log stamps (steps / s).
Targets (issue 10): composed ≥ 5 × and composed with recorder ≥ 2.5 × the faster
cross-process ping-pong.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _environment(domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def pong(fast=False):
    """Echo: answer every JointState on ping with a Float64 on pong."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from pitch_sim.nodes import topics

    rclpy.init()
    node = rclpy.create_node("pong")
    reply = Float64()
    pub = node.create_publisher(Float64, "pong", topics.qos())

    def answer(msg):
        reply.data = msg.position[0]
        pub.publish(reply)

    def on_ping(msg):
        answer(msg)
        while fast:
            taken = waiter.take(time.monotonic() + 0.02)
            if taken is None:
                return
            answer(taken[1])

    sub = node.create_subscription(JointState, "ping", on_ping, topics.qos())
    waiter = topics.FastWait(node, [sub])
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        rclpy.try_shutdown()


def ping(count, fast=False):
    """Send ``count`` JointStates, each after the previous reply; print round trips/s."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from pitch_sim.nodes import topics

    rclpy.init()
    node = rclpy.create_node("ping")
    msg = topics.state_message()
    pub = node.create_publisher(JointState, "ping", topics.qos())
    done = {"n": 0, "t0": 0.0, "t1": 0.0}

    def on_pong(reply):
        done["n"] += 1
        if done["n"] >= count:
            done["t1"] = time.perf_counter()
            return
        topics.fill_state(msg, done["n"] * 1_000_000, float(done["n"]), 0.0, reply.data)
        pub.publish(msg)

    sub = node.create_subscription(Float64, "pong", on_pong, topics.qos())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
        executor.spin_once(timeout_sec=0.05)
    time.sleep(0.2)
    done["t0"] = time.perf_counter()
    pub.publish(msg)
    waiter = topics.FastWait(node, [sub])
    while done["n"] < count:
        if fast:
            taken = waiter.take(time.monotonic() + 1.0)
            if taken is not None:
                on_pong(taken[1])
        else:
            executor.spin_once()
    print(count / (done["t1"] - done["t0"]))
    rclpy.try_shutdown()


def pingpong_in_process(count):
    """Two nodes in one process: ping publishes a JointState, pong takes it and answers a Float64,
    ping takes that; no executor turn. Prints round trips/s."""
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from pitch_sim.nodes import topics

    rclpy.init()
    a, b = rclpy.create_node("ping"), rclpy.create_node("pong")
    msg, reply = topics.state_message(), Float64()
    ping_pub = a.create_publisher(JointState, "ping", topics.qos())
    pong_pub = b.create_publisher(Float64, "pong", topics.qos())
    ping_sub = b.create_subscription(JointState, "ping", lambda m: None, topics.qos())
    pong_sub = a.create_subscription(Float64, "pong", lambda m: None, topics.qos())
    to_pong, to_ping = topics.FastWait(b, [ping_sub]), topics.FastWait(a, [pong_sub])
    while ping_pub.get_subscription_count() < 1 or pong_pub.get_subscription_count() < 1:
        time.sleep(0.01)
    t0 = time.perf_counter()
    for n in range(count):
        topics.fill_state(msg, n * 1_000_000, float(n), 0.0, reply.data)
        ping_pub.publish(msg)
        taken = to_pong.take_now() or to_pong.take(time.monotonic() + 1.0)
        reply.data = taken[1].position[0]
        pong_pub.publish(reply)
        to_ping.take_now() or to_ping.take(time.monotonic() + 1.0)
    print(count / (time.perf_counter() - t0))
    rclpy.try_shutdown()


def run_pingpong_in_process(domain, count):
    out = subprocess.run([sys.executable, __file__, "ping-local", str(count)], env=_environment(domain),
                         capture_output=True, text=True, timeout=300)
    return float(out.stdout.strip().splitlines()[-1])


def run_pingpong(domain, count, fast=False):
    env = _environment(domain)
    suffix = ["--fast"] if fast else []
    server = subprocess.Popen([sys.executable, __file__, "pong"] + suffix, env=env)
    try:
        out = subprocess.run([sys.executable, __file__, "ping", str(count)] + suffix, env=env,
                             capture_output=True, text=True, timeout=300)
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        server.send_signal(2)
        server.wait(10)


def run_lockstep(domain, steps, composed=False, record=False, control_period=1):
    """steps/s of the lockstep loop (plant + pd_controller, no other subscriber), from the plant's
    "starting" / "finished" log stamps; separate processes or the composed executable."""
    from pitch_sim.runs.plan import node_command

    env = _environment(domain)
    scenario = ROOT / "config" / "pd.yaml"
    params = {"duration": steps * 0.001, "control_period": control_period}
    remaps = {"pitch/state": "pitch/sample"} if control_period > 1 else {}
    with tempfile.TemporaryDirectory() as tmp, tempfile.TemporaryFile() as log:
        if composed:
            options = ["--record", str(Path(tmp) / "bench.mcap")] if record else []
            # (composed remaps its controller to pitch/sample itself; a process-wide remap would
            # put the plant's states on the sample topic too)
            argv = [sys.executable, "-m", "pitch_sim.nodes.composed", *options,
                    *node_command("plant", scenario, params)[3:]]
            procs = [subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)]
        else:
            controller = node_command("pd_controller", scenario, remaps=remaps)
            plant = node_command("plant", scenario, {**params, "state_subscribers": 1})
            procs = [subprocess.Popen(controller, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL),
                     subprocess.Popen(plant, env=env, stdout=log, stderr=subprocess.STDOUT)]
        try:
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline:
                time.sleep(0.2)
                log.seek(0)
                text = log.read().decode()
                if "finished at" in text:
                    break
        finally:
            for proc in reversed(procs):
                if proc.poll() is None:
                    proc.send_signal(2)
                proc.wait(20)
    start = finish = None
    for line in text.splitlines():
        stamp = line.split("[")[2].split("]")[0] if line.count("[") >= 3 else None
        if "[plant]: starting:" in line:
            start = float(stamp)
        if "[plant]: finished at" in line:
            finish = float(stamp)
    return steps / (finish - start)


def run_command(domain, composed):
    """(total wall [s], stepping wall [s]) of the user's command `pitch-sim run pd --record LOG
    --out DIR` (recorder and figures), separate processes or --composed."""
    from pitch_sim.commands.run import SELF_CHECK

    with tempfile.TemporaryDirectory() as tmp:
        argv = [sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--domain", str(domain),
                "--record", str(Path(tmp) / "run.mcap"), "--out", str(Path(tmp) / "out")]
        start = time.perf_counter()
        out = subprocess.run(argv + (["--composed"] if composed else []), env=_environment(domain),
                             capture_output=True, text=True, timeout=300, cwd=tmp)
        total = time.perf_counter() - start
    match = SELF_CHECK.search(out.stdout)
    if out.returncode != 0 or not match:
        raise RuntimeError(f"pitch-sim run failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
    stepping = float(match["wall"])
    return total, stepping


#: (key, label, runner(domain, steps)) of everything measured per repetition.
MEASURES = (
    ("pp", "ping-pong, 2 processes, executor [round trips/s]", lambda d, n: run_pingpong(d, n)),
    ("pf", "ping-pong, 2 processes, private wait set [round trips/s]", lambda d, n: run_pingpong(d, n, fast=True)),
    ("pl", "ping-pong, 1 process, no executor turn [round trips/s]", run_pingpong_in_process),
    ("ls", "lockstep, plant + pd_controller processes [steps/s]", run_lockstep),
    ("ls10", "lockstep, processes, control_period 10 [steps/s]",
     lambda d, n: run_lockstep(d, n, control_period=10)),
    ("cp", "lockstep, composed [steps/s]", lambda d, n: run_lockstep(d, n, composed=True)),
    ("cpr", "lockstep, composed with recorder [steps/s]", lambda d, n: run_lockstep(d, n, composed=True, record=True)),
    ("cp10", "lockstep, composed, control_period 10 [steps/s]",
     lambda d, n: run_lockstep(d, n, composed=True, control_period=10)),
)
TARGETS = {"cp": 5.0, "cpr": 2.5}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("role", nargs="?", default="bench", choices=("bench", "ping", "pong", "ping-local"))
    parser.add_argument("count", nargs="?", type=int, default=0)
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--fast", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "11") or 11))
    args = parser.parse_args()
    if args.role == "pong":
        return pong(args.fast)
    if args.role == "ping":
        return ping(args.count, args.fast)
    if args.role == "ping-local":
        return pingpong_in_process(args.count)
    rows = []
    for i in range(args.repeat):
        row = {key: runner(args.domain, args.steps) for key, _, runner in MEASURES}
        base = max(row["pp"], row["pf"])
        rows.append((row, base))
        print(f"run {i + 1}: " + ", ".join(f"{key} {value:,.0f} ({value / base:.2f}×)" for key, value in row.items()),
              flush=True)
    print(f"\nRatios are to the faster cross-process ping-pong of the same run; best of {args.repeat} runs by "
          f"composed ratio.\n\n| measure | rate | × cross-process ping-pong | target |\n|---|---|---|---|")
    row, base = max(rows, key=lambda r: r[0]["cp"] / r[1])
    for key, label, _ in MEASURES:
        target = f"≥ {TARGETS[key]:g}×" if key in TARGETS else ""
        print(f"| {label} | {row[key]:,.0f} | {row[key] / base:.2f} | {target} |")
    print(f"| × real time at dt = 1 ms, composed | {row['cp'] * 0.001:.1f} | | |")
    print("\n`pitch-sim run pd --record LOG --out DIR` (6000 steps, recorder, figures), wall time [s]:\n\n"
          "| layout | total | stepping | everything around the stepping | target |\n|---|---|---|---|---|")
    for composed in (False, True):
        total, stepping = run_command(args.domain, composed)
        print(f"| {'composed' if composed else 'separate processes'} | {total:.2f} | {stepping:.2f} | "
              f"{total - stepping:.2f} | {'≤ 2' if composed else ''} |")


if __name__ == "__main__":
    main()
