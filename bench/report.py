"""What the ROS benchmarks share: their common options (``--repeat``, ``--domain``, ``--write``),
the environment of the processes they start (localhost discovery, the venv's ament prefix), and
how a benchmark writes its result: a markdown page that starts with its title, what it measures
(the first paragraph of its docstring) and the command that made it, printed and, with an output
path, written (bench/results/NAME.md)."""

import argparse
import os
import sys
import time
from pathlib import Path


def arguments(doc, repeat, domain):
    """An ArgumentParser with --repeat, --domain and --write (add a bench's own, then parse)."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=repeat)
    parser.add_argument("--domain", type=int, default=domain)
    parser.add_argument("--write", type=Path, default=None)
    return parser


def ros_environment(**values):
    """This environment for ROS processes on this host only, with ``values`` set."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", **values)
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    return env


def stamped(command):
    """The command line with the UTC time it ran."""
    return f"{command} ({time.strftime('%Y-%m-%d %H:%M')} UTC)"


def header(title, doc, command):
    """The first lines of a result page."""
    return [f"# {title}", "", doc.split("\n\n")[0].replace("\n", " "), "", f"    {command}", ""]


def publish(lines, out=None):
    """Print the page and write it to ``out`` when given."""
    text = "\n".join(lines)
    print(text)
    if out:
        Path(out).write_text(text + "\n")
