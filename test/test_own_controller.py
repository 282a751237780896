"""doc/nodes.md "Your own controller", verbatim: the example is copied from the page and run as a
real process against a real plant in real time, with the recorder (defaults) started first. It
answers every state, once and in order (on a loaded box it may still be answering the states
that wait in its reader when the plant ends: the test waits until it has answered the last);
the recorder misses nothing of any topic, its commands included (the writer is transient local
with the run's depth); Ctrl-C ends it with exit 0 and no traceback."""

import math
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
from conftest import Streams, ros_environment, wait_for

from pitch_sim.logs.reader import read_log

ROOT = Path(__file__).resolve().parent.parent
PD = ROOT / "config" / "pd.yaml"


def doc_example():
    """The python block of doc/nodes.md's "Your own controller" section."""
    text = (ROOT / "doc" / "nodes.md").read_text()
    section = text[text.index("## Your own controller"):]
    section = section[:section.index("\n## ", 1)]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 1, "the section holds one python example"
    return blocks[0]


def node(module, *args):
    return [sys.executable, "-m", f"pitch_sim.nodes.{module}", "--ros-args", *args]


class Commands:
    """Counts pitch/moment in this test process (transient local: every command from the first)."""

    def __init__(self, context):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import Float64

        from pitch_sim.nodes import topics

        self.count = 0
        self.node = rclpy.create_node("command_counter", context=context, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        sub = self.node.create_subscription(Float64, topics.MOMENT, self._on, topics.observer_qos(100000), raw=True)
        self.streams = Streams(self.node, [sub])

    def _on(self, data):
        self.count += 1

    def wait_for(self, count, timeout):
        return self.streams.spin_until(self.executor, lambda: self.count >= count, timeout)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


def test_the_documented_controller_answers_every_realtime_state_and_the_recorder_misses_nothing(tmp_path, ros):
    script = tmp_path / "my_controller.py"
    script.write_text(doc_example())
    out = tmp_path / "own.mcap"
    env = ros_environment()
    logs = {name: tmp_path / f"{name}.log" for name in ("recorder", "plant", "my_controller")}
    procs = {}
    commands = Commands(ros)
    try:
        procs["recorder"] = subprocess.Popen(node("recorder", "-p", f"output:={out}"), env=env,
                                             stdout=open(logs["recorder"], "wb"), stderr=subprocess.STDOUT)
        assert wait_for(lambda: "recording" in logs["recorder"].read_text(), timeout=60)
        procs["plant"] = subprocess.Popen(node("plant", "--params-file", str(PD), "-p", "mode:=realtime",
                                               "-p", "linger:=0.0"), env=env,
                                          stdout=open(logs["plant"], "wb"), stderr=subprocess.STDOUT)
        procs["my_controller"] = subprocess.Popen([sys.executable, str(script)], env=env,
                                                  stdout=open(logs["my_controller"], "wb"), stderr=subprocess.STDOUT)
        assert procs["plant"].wait(120) == 0, logs["plant"].read_text()
        assert commands.wait_for(6001, timeout=120), f"{commands.count} of 6001 states answered"
        for name in ("my_controller", "recorder"):  # Ctrl-C
            procs[name].send_signal(signal.SIGINT)
            assert procs[name].wait(30) == 0, logs[name].read_text()
    finally:
        commands.close()
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    controller = logs["my_controller"].read_text()
    assert "Traceback" not in controller and "Exception" not in controller, controller
    report = logs["recorder"].read_text()
    for topic in ("/pitch/state", "/pitch/moment", "/clock", "/diagnostics", "/pitch/parameters"):
        line = next(x for x in report.splitlines() if x.startswith(f"[recorder] {topic}: received"))
        assert line.endswith("dropped 0, missing 0 (before the first 0, gaps 0)"), line
    log = read_log(out)
    states, sent = log.columns("/pitch/state"), log.columns("/pitch/moment")["data"]
    assert states["position"].size == 6001
    law = [-6.0 * math.tanh(3.0 * theta) - 2.0 * q for theta, q in zip(states["position"], states["velocity"])]
    np.testing.assert_array_equal(sent, law)  # every state answered, once, in order
