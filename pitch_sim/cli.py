"""``pitch-sim`` command line: one subcommand per module in ``pitch_sim.commands``.

Subcommand modules define ``add_arguments(parser)`` and ``main(args) -> int`` and import
heavy or ROS dependencies inside ``main`` only, so ``pitch-sim --help`` works anywhere.
"""

import argparse
import importlib
import signal
import sys

from .base.message_codegen import skip_message_codegen
from .base.threads import single_blas_thread

single_blas_thread()  # (before numpy is imported: base.threads)
skip_message_codegen()  # (before rclpy's first message type: base.message_codegen)

from .base.budget import human, memory_budget
from .base.outputs import OutputError, reason
from .base.validation import LogError, ParameterError, advice, scenario_setting

COMMANDS = {
    "simulate": "Run a scenario offline (no ROS): metrics table, CSV, JSON, figures",
    "run": "Run a scenario through real ROS processes (plant, controller): metrics and self-check",
    "study": "Reproduce the study: every figure, table, report.md and metrics.json",
    "identify": "Estimate I, c, k and a moment bias from a recorded log (MCAP or CSV)",
    "analyze": "Analyze recorded MCAP logs (no ROS): metrics, series CSV, figures, --compare",
    "sweep": "Sweep a scenario over grids and distributions of its parameters: table, summary, best member, maps",
    "layouts": "Write the Foxglove and PlotJuggler layouts for the loop of a namespace",
}


class _NegativeNumber:
    """argparse's test of whether an argument that starts with '-' is a value, not an option
    (``ArgumentParser._negative_number_matcher``): argparse's own takes -1 and -.5 but not -1e-3,
    -1E+2, -inf or a sweep's -0.5:0.5:11, which it then reads as an unknown option (a usage error,
    though ``--theta0=-1e-3`` works). Here a value is any argument whose first number (before a
    ',' or ':') is a spelling ``float`` reads, -inf and -nan included: the option's own check then
    takes or refuses it in one line, whatever its spelling. No pitch-sim option is '-' and a
    digit or a word float reads (every option is --name), so none is taken for a value."""

    @staticmethod
    def match(text):
        if not text.startswith("-") or text.startswith("--"):
            return False
        try:
            float(text.replace(":", ",").split(",", 1)[0])
        except ValueError:
            return False
        return True


class _Parser(argparse.ArgumentParser):
    """ArgumentParser that takes any negative number as an option's value (``_NegativeNumber``);
    the subcommands' parsers are of this class too (``add_subparsers`` makes its own type)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NegativeNumber


def build_parser(command=None):
    """The argparse parser with every subcommand registered; only ``command``'s arguments (all
    of them when None) are added, the one subcommand a command line parses."""
    parser = _Parser(prog="pitch-sim", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, summary in COMMANDS.items():
        p = sub.add_parser(name, help=summary, description=summary)
        if command in (None, name):
            module = importlib.import_module(f"pitch_sim.commands.{name.replace('-', '_')}")
            module.add_arguments(p)
            p.set_defaults(_main=module.main)
    return parser


def main(argv=None):
    """Entry point; returns the process exit code (2 for bad input: a parameter or a log)."""
    if hasattr(signal, "SIGPIPE"):  # `pitch-sim ... | head` ends quietly, as other Unix tools do
        signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(argv[0] if argv and argv[0] in COMMANDS else None).parse_args(argv)
    previous = _stop_on_signals()
    try:
        # advice in messages names this command's option (--allow-unstable), else the file's key
        with advice(getattr(args, "_setting", scenario_setting)):
            return int(args._main(args) or 0)
    except (KeyboardInterrupt, Stopped) as exc:
        number = getattr(exc, "signum", signal.SIGINT)
        _error(args.command, f"stopped by {signal.Signals(number).name}; no output was left half-written")
        return 128 + number
    except (ParameterError, LogError, OutputError) as exc:
        return _error(args.command, exc)
    except OSError as exc:  # the one place an I/O error becomes a line (a path in a message, ENOSPC, …)
        where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
        return _error(args.command, f"{where}{reason(exc)}")
    except MemoryError:
        budget, source = memory_budget()
        return _error(args.command, f"out of memory (MemoryError) before the request was done: it needed more "
                                    f"than this machine could give; the memory budget is {human(budget)} ({source})")
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)


class Stopped(BaseException):
    """SIGTERM or SIGHUP during a command: unwinds it like Ctrl-C, so every output being written
    is removed from its temporary name (``base.outputs``) before the exit status 128 + signal."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


def _raise_stopped(signum, frame):
    raise Stopped(signum)


def _stop_on_signals():
    """SIGTERM and SIGHUP raise ``Stopped`` while a command runs (``pitch-sim run`` installs its own
    stop on top: runs.processes); returns the handlers to restore. Only in the main thread."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {}
    for number in (signal.SIGTERM, signal.SIGHUP):
        previous[number] = signal.signal(number, _raise_stopped)
    return previous


def _error(command, text):
    """One line ``pitch-sim COMMAND: error: …`` on stderr; exit status 2. With
    PITCH_SIM_TRACEBACK=1 in the environment (for developers) the traceback comes first."""
    import os
    import traceback

    if os.environ.get("PITCH_SIM_TRACEBACK") == "1":
        traceback.print_exc()
    try:
        print(f"pitch-sim {command}: error: {text}", file=sys.stderr, flush=True)
    except OSError:
        pass
    return 2


if __name__ == "__main__":
    sys.exit(main())
