"""Lockstep throughput: closed-loop steps/s through plant + pd_controller processes, next to a
bare rclpy ping-pong (two processes, JointState out, Float64 back, SingleThreadedExecutor,
event-driven) measured in the same run, and to the same ping-pong taking messages from a private
wait set (``topics.FastWait``, what the nodes do within a burst): the transport floor.

    .venv/bin/python bench/lockstep.py [--steps 20000] [--repeat 3] [--domain 11]

Targets: lockstep ≥ 0.9 × ping-pong round trips/s, and ≥ 3 × real time at dt = 1 ms.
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


def run_lockstep(domain, steps):
    """steps/s of plant + pd_controller (lockstep, no other subscriber), from the plant's diagnostics."""
    from pitch_sim.launcher import node_command

    env = _environment(domain)
    scenario = ROOT / "config" / "pd.yaml"
    duration = steps * 0.001
    plant = node_command("plant", scenario, {"duration": duration, "state_subscribers": 1})
    controller = node_command("pd_controller", scenario)
    with tempfile.TemporaryFile() as log:
        c = subprocess.Popen(controller, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        p = subprocess.Popen(plant, env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline:
                time.sleep(0.2)
                log.seek(0)
                text = log.read().decode()
                if "finished at" in text:
                    break
        finally:
            for proc in (p, c):
                proc.send_signal(2)
                proc.wait(10)
    start = finish = None
    for line in text.splitlines():
        stamp = line.split("[")[2].split("]")[0] if line.count("[") >= 3 else None
        if "starting:" in line:
            start = float(stamp)
        if "finished at" in line:
            finish = float(stamp)
    return steps / (finish - start)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("role", nargs="?", default="bench", choices=("bench", "ping", "pong"))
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
    rows = []
    for i in range(args.repeat):
        pp = run_pingpong(args.domain, args.steps)
        ls = run_lockstep(args.domain, args.steps)
        pf = run_pingpong(args.domain, args.steps, fast=True)
        rows.append((pp, ls, pf))
        print(f"run {i + 1}: ping-pong {pp:,.0f} round trips/s (private wait set {pf:,.0f}), "
              f"lockstep {ls:,.0f} steps/s, ratio {ls / pp:.3f} ({ls / pf:.3f}), "
              f"{ls * 0.001:.2f}× real time at dt = 1 ms", flush=True)
    pp, ls, pf = (max(r[i] for r in rows) for i in range(3))
    print(f"\n| measure | best of {args.repeat} |\n|---|---|\n"
          f"| ping-pong, executor, round trips/s | {pp:,.0f} |\n"
          f"| ping-pong, private wait set, round trips/s | {pf:,.0f} |\n"
          f"| lockstep plant + pd_controller, steps/s | {ls:,.0f} |\n"
          f"| lockstep / executor ping-pong | {ls / pp:.3f} (target ≥ 0.9) |\n"
          f"| lockstep / private-wait-set ping-pong | {ls / pf:.3f} |\n"
          f"| × real time at dt = 1 ms | {ls * 0.001:.2f} (target ≥ 3) |")


if __name__ == "__main__":
    main()
