"""The separate-process layout: each node of a ``RunPlan`` as its own process, every
``pitch/state`` collected in this process (``nodes.collector``), the children stopped cleanly
(SIGINT, wait, then SIGKILL) in reverse order of their start."""

import signal
import subprocess
import sys
import tempfile
import time

from .plan import LoopResult, Watch, ros_environment


def stop_process(proc, sig=signal.SIGINT, timeout=10.0):
    """Send ``sig`` to one child, wait ``timeout`` s, then SIGKILL it if still alive; its code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


def _drain(observer, executor, collector, count, idle=0.5):
    """Take queued states until ``count`` arrived or none came for ``idle`` s."""
    seen, since = collector.received(), time.monotonic()
    while collector.received() < count and time.monotonic() - since < idle:
        observer.spin(executor, 0.05)
        if collector.received() != seen:
            seen, since = collector.received(), time.monotonic()


#: Time [s] this process looks at the graph before it starts the nodes (another loop on the domain?).
LOOK = 0.3


def run(plan, verbose=False, stop=None):
    """Execute ``plan`` (a runs.plan.RunPlan) as processes; returns a LoopResult.

    The run owns its processes: each child is in its own process group (a terminal's Ctrl-C
    reaches only this process, which stops them in order) and dies with this process however it
    dies (``nodes.stop.die_with_parent``: SIGTERM at its parent's death, SIGKILL included).
    ``stop`` (a nodes.stop.StopRequest) ends the run early: the children are stopped cleanly,
    the recorder first, and the result says which signal stopped it."""
    import os

    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from ..nodes import topics
    from ..nodes.collector import Collector
    from ..nodes.stop import PARENT_ENV, held_in_children

    env = ros_environment(plan.domain, plan.discovery, plan.profile)
    env[PARENT_ENV] = str(os.getpid())
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=plan.domain)
    collector = Collector(plan.depth, plan.collected_topic, plan.commands, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(collector)
    observer = topics.Observer(collector, lambda: (collector.state_sub,), collector.serve)
    children, outputs, logs = {}, {}, {}
    stopped = lambda: stop is not None and stop.requested  # noqa: E731
    others = []
    try:
        look = time.monotonic() + LOOK
        while time.monotonic() < look and not stopped():
            executor.spin_once(timeout_sec=0.05)
        others = collector.others()
        if others:
            print(f"pitch_sim: ROS_DOMAIN_ID={plan.domain} already has node(s) {', '.join(others[:6])} (another loop, or "
                  "one that ended in the last seconds); if this run's counts go wrong, use --domain N", file=sys.stderr)
        for name, argv in plan.processes():
            if stopped():
                break
            outputs[name] = tempfile.TemporaryFile()
            with held_in_children():  # (a stop during its imports waits for its handler: nodes.stop)
                children[name] = subprocess.Popen(argv, env=env, stdout=outputs[name], stderr=subprocess.STDOUT,
                                                  process_group=0)
            if verbose:
                print(f"started {name} (pid {children[name].pid})", file=sys.stderr)
        watch = Watch(plan.timeout)
        last = None
        while not (stopped() or watch.expired(collector.received())):
            observer.spin(executor, 0.05)
            collector.watch_publishers()
            n = collector.last_step(plan.dt)
            if n is not None and n >= plan.n_steps:
                last = last or time.monotonic()
                if collector.diagnostics.get("mode") == "finished" or time.monotonic() - last > 2.0:
                    break
            if any(p.poll() is not None for p in children.values()):
                # The plant exits once every subscriber acknowledged its states: they are queued
                # here, not necessarily taken yet.
                _drain(observer, executor, collector, plan.expected_states)
                break
    finally:
        collector.watch_publishers()  # once more: a publisher matched late is named by now
        returncodes = {}
        # The recorder (started last) stops first: it drains its queues while the publishers
        # are still alive, so nothing they sent is lost with them.
        for name in reversed(list(children)):
            returncodes[name] = stop_process(children[name])
            outputs[name].seek(0)
            logs[name] = outputs[name].read().decode(errors="replace")
            outputs[name].close()
        executor.shutdown()
        collector.destroy_node()
        rclpy.try_shutdown(context=context)
    return LoopResult(collector.trajectory(), collector.diagnostics, returncodes, plan.domain,
                      collector.received() == plan.expected_states, logs,
                      stop.signal if stopped() else None, others,
                      collector.publisher_names if collector.most_publishers > 1 else [],
                      watch.gave_up)
