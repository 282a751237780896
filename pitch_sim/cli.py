"""``pitch-sim`` command line: one subcommand per module in ``pitch_sim.commands``.

Subcommand modules define ``add_arguments(parser)`` and ``main(args) -> int`` and import
heavy or ROS dependencies inside ``main`` only, so ``pitch-sim --help`` works anywhere.
"""

import argparse
import importlib
import signal
import sys

from .base.validation import LogError, ParameterError

COMMANDS = {
    "simulate": "Run a scenario offline (no ROS): metrics table, CSV, JSON, figures",
    "run": "Run a scenario through real ROS processes (plant, controller): metrics and self-check",
    "study": "Reproduce the study: every figure, table, report.md and metrics.json",
    "identify": "Estimate I, c, k and a moment bias from a recorded log (MCAP or CSV)",
    "analyze": "Analyze recorded MCAP logs (no ROS): metrics, series CSV, figures, --compare",
    "sweep": "Sweep a scenario over grids and distributions of its parameters: table, summary, best member, maps",
}


def build_parser():
    """The argparse parser with every subcommand registered."""
    parser = argparse.ArgumentParser(prog="pitch-sim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, summary in COMMANDS.items():
        module = importlib.import_module(f"pitch_sim.commands.{name.replace('-', '_')}")
        p = sub.add_parser(name, help=summary, description=summary)
        module.add_arguments(p)
        p.set_defaults(_main=module.main)
    return parser


def main(argv=None):
    """Entry point; returns the process exit code (2 for bad input: a parameter or a log)."""
    if hasattr(signal, "SIGPIPE"):  # `pitch-sim ... | head` ends quietly, as other Unix tools do
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    args = build_parser().parse_args(argv)
    try:
        return int(args._main(args) or 0)
    except (ParameterError, LogError) as exc:
        print(f"pitch-sim {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
