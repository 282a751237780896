"""composed: plant, PD controller and optionally the recorder as nodes of one process.

    ros2 run pitch_sim composed --ros-args --params-file <scenario.yaml>
    ros2 run pitch_sim composed --record run.mcap --ros-args --params-file <scenario.yaml>
    ros2 run pitch_sim composed --no-controller --ros-args ...   # an outside controller closes the loop

The nodes are the separate executables' classes with their names, parameters, services and
real DDS topics — ``ros2 node list``, ``ros2 param set``, an outside recorder or controller
work as before — composed in one process the way ROS 2 composes components (ros2/demos
``manual_composition``); only the process layout changes. The plant lets its in-process peers
take what it just published (``serve``: controller, recorder, collector) before it takes the
command, in lockstep and in realtime, so a step costs neither a process hop nor an executor turn. The
trajectory is the separate layout's, bit for bit. The process ends when the plant finishes a
finite scenario (``--stay-up`` keeps it up) or on SIGINT/SIGTERM, after the recorder wrote
what was delivered and closed its file.
"""

import argparse
import sys

import rclpy
from rclpy.executors import SingleThreadedExecutor

from ..base.validation import ParameterError
from ..core import parameters
from ..logs.writer import RecorderError
from . import topics
from .pd_controller import PDController
from .plant import Plant
from .recorder import Recorder
from .spin import begin, help_text
from .stop import ignore_from_now
from .topics import SAMPLE, STATE


def node_args(ros_args):
    """cli_args of one node: ``--ros-args`` + the given ROS arguments (may be empty)."""
    return ["--ros-args", *ros_args] if ros_args else []


class Composition:
    """The loop's nodes in one context; ``peers`` of the plant are served inline (module doc).

    plant_args / controller_args / recorder_args: ROS arguments of each node (``--params-file
    f``, ``-p name:=value``, ``-r from:=to``); controller_args None = no controller in the
    process; recorder_args None = no recorder. ``collector``: a node with ``serve()`` built
    by ``collector(context)`` (pitch-sim run's). The plant waits for the in-process subscribers
    and ``outside_subscribers`` more before it steps. With control_period > 1 the controller's input
    is remapped to pitch/sample unless controller_args remap pitch/state already.
    """

    def __init__(self, context=None, plant_args=(), controller_args=(), recorder_args=None, collector=None,
                 outside_subscribers=0):
        self.context = context or rclpy.get_default_context()
        kw = {"context": self.context, "use_global_arguments": context is None}
        subscribers = outside_subscribers + sum(x is not None for x in (controller_args, recorder_args, collector))
        extra = ["-p", f"state_subscribers:={subscribers}"] if subscribers else []
        self.plant = Plant(cli_args=node_args([*plant_args, *extra]), **kw)
        self.controller = None
        if controller_args is not None:
            if self.plant.sim.control_period > 1 and not any(a.startswith(f"{STATE}:=") for a in controller_args):
                controller_args = [*controller_args, "-r", f"{STATE}:={SAMPLE}"]  # the controller's input
            self.controller = PDController(fast_wait=False, cli_args=node_args(controller_args), **kw)
        self.recorder = Recorder(cli_args=node_args(recorder_args), **kw) if recorder_args is not None else None
        self.collector = collector(self.context) if collector is not None else None
        if not outside_subscribers and (self.controller is not None or self.plant.params["command_publishers"] == 0):
            self.plant.start_settle = 0.0  # every match it waits for is in this process
        observers = tuple(n for n in (self.recorder, self.collector) if n is not None)
        self.plant.timing.peers = (self.controller,) if self.controller is not None else ()
        self.plant.timing.observers = observers
        self.peers = ((self.controller,) if self.controller is not None else ()) + observers
        self.nodes = [self.plant, *self.peers]
        self.executor = SingleThreadedExecutor(context=self.context)
        for node in self.nodes:
            self.executor.add_node(node)

    def spin(self, stop=None, stay_up=False, until=None):
        """Spin until the plant finishes (unless ``stay_up``), ``stop.requested``, shutdown or
        ``until()`` is true (pitch-sim run's Watch); then serve the peers what is still delivered."""
        while self.context.ok() and not (stop is not None and stop.requested):
            if self.plant.done() and not stay_up:
                break
            if until is not None and until():
                break
            self.executor.spin_once(timeout_sec=0.05)
        self.serve_peers()
        if self.plant.finished:
            self.deliver()

    def deliver(self, timeout=topics.ACK_TIMEOUT):
        """Before the process ends: wait until outside subscribers acknowledged what the nodes
        published (reliable QoS), so a subscriber that lags loses nothing; says what is missing."""
        publishers = [pub for node in self.nodes for pub in node.publishers]
        pending = topics.wait_acknowledged(publishers, timeout)
        if pending:
            self.plant.get_logger().warning(
                f"after {timeout:g} s a subscriber still had not acknowledged all of {', '.join(pending)}")
        return pending

    def serve_peers(self):
        """Let every peer take what was delivered to it (the controller first, so its answer to
        the last state reaches the recorder: ``timing.Policy.serve_peers``)."""
        self.plant.timing.serve_peers()

    def close(self):
        """Finish the recorder's file, destroy the nodes."""
        if self.recorder is not None:
            self.recorder.finish()
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()


def parse_args(argv):
    """Own options (before --ros-args) of the composed executable."""
    tables = {"plant parameters": parameters.PLANT, "pd_controller parameters": parameters.CONTROLLER,
              "recorder parameters (with --record)": parameters.RECORDER}
    parser = argparse.ArgumentParser(
        prog="ros2 run pitch_sim composed", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="ROS arguments after --ros-args apply to every node (-p NAME:=VALUE, --params-file FILE, "
               "-r __ns:=/NS).\n\n" + help_text("", "", tables))
    parser.add_argument("--no-controller", action="store_true",
                        help="no pd_controller in the process (an outside controller publishes pitch/moment)")
    parser.add_argument("--record", metavar="LOG.mcap", default=None,
                        help="add the recorder writing this MCAP file (never overwritten)")
    parser.add_argument("--outside-subscribers", type=int, default=0, metavar="N",
                        help="pitch/state subscribers in other processes the plant waits for before "
                             "stepping, besides its in-process peers (default 0)")
    parser.add_argument("--stay-up", action="store_true",
                        help="keep running after the plant finished a finite scenario")
    return parser.parse_args(argv)


def main(args=None):
    """``ros2 run pitch_sim composed [--record LOG.mcap] [--no-controller] [--ros-args ...]``."""
    argv = sys.argv if args is None else args
    options = parse_args(rclpy.utilities.remove_ros_args(argv)[1:])  # (argparse handles --help)
    stop = begin(argv, "composed", "", ())  # the DDS profile, the stop handlers, rclpy
    composition = None
    code = 0
    try:
        composition = Composition(controller_args=None if options.no_controller else (),
                                  recorder_args=None if options.record is None else
                                  ["-p", f"output:={options.record}"],
                                  outside_subscribers=options.outside_subscribers)
        composition.spin(stop, stay_up=options.stay_up)
    except ParameterError as exc:
        print(f"composed: error: {exc}", file=sys.stderr, flush=True)
        code = 2
    except RecorderError as exc:  # (as the recorder executable: it cannot write its file)
        print(f"composed: error: {exc}", file=sys.stderr, flush=True)
        code = 2
    finally:
        if composition is not None:
            composition.close()
        rclpy.try_shutdown()
        ignore_from_now()
    return code


if __name__ == "__main__":
    raise SystemExit(main())
