"""Console entry points of the nodes (``ros2 run pitch_sim <name>``).

The stop handlers (``stop.install``) go in before the node module, rclpy and numpy are
imported, so a Ctrl-C at any moment of the start ends the process cleanly (exit 0).
"""

import importlib
import sys

from .stop import install


def _run(module):
    install()
    code = importlib.import_module(f"pitch_sim.nodes.{module}").main()
    sys.exit(code or 0)


def plant():
    _run("plant")


def pd_controller():
    _run("pd_controller")


def recorder():
    _run("recorder")


def replay():
    _run("replay")


def composed():
    _run("composed")


def live_view():
    _run("live_view")
