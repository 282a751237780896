"""The common main of the pitch_sim node executables: ``--help``, signals, start errors, exit codes.

* ``--help`` / ``-h`` (before ``--ros-args``): the node's parameters with default, unit, rule
  and whether they are live are printed, and nothing else happens (no rclpy, no file); exit 0.
* SIGINT / SIGTERM (one or several, to the process or its group): ``stop.StopRequest`` (why
  rclpy's handlers are not installed is said there); the spin loop ends within ``POLL`` s, the
  node's ``close(interrupted)`` runs (the plant and controller wait briefly for their
  subscribers' acknowledgements), then the node is destroyed and rclpy shut down; exit 0.
* A node whose ``done()`` becomes true (the plant after a finite ``duration``) ends the same
  way with ``close(False)``.
* An invalid start value (``ParameterError``; rclpy's own refusals are converted by
  ``ros_params``) is one line ``NAME: error: …`` on stderr (as every pitch_sim executable
  says it) and exit 2.
* The Fast DDS profile (``dds.apply``: config/fastdds.xml unless FASTRTPS_DEFAULT_PROFILES_FILE
  or PITCH_SIM_DDS_PROFILE names another) is set before rclpy starts; a missing file is exit 2.
"""

import os
import sys

from .stop import ignore_from_now
from .stop import install as install_stop

#: Longest time [s] the spin loop blocks before it looks at the stop request.
POLL = 0.1
HELP = ("-h", "--help")


def help_requested(argv):
    """True when ``-h``/``--help`` is among the arguments before ``--ros-args``."""
    args = list(argv[1:])
    if "--ros-args" in args:
        args = args[:args.index("--ros-args")]
    return any(a in HELP for a in args)


def help_text(executable, summary, tables):
    """``--help`` text: usage and summary (when ``executable``), and every table's parameters
    ({title: table})."""
    lines = []
    if executable:
        lines = [f"usage: ros2 run pitch_sim {executable} [--ros-args [-p NAME:=VALUE]... [--params-file FILE] "
                 f"[-r __ns:=/NAMESPACE]]", "", summary.strip(), ""]
    for title, table in tables.items():
        lines.append(f"{title} (NAME:=DEFAULT, description [unit], rule; live = ros2 param set applies it "
                     f"while running):")
        lines += [p.help_line() for p in table]
        lines.append("")
    return "\n".join(lines)


def print_help(text):
    """Print ``text``; a reader that closed the pipe early (``| head``) is not an error."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


def begin(argv, name, summary, table):
    """Common start of a node's main: prints ``--help`` and returns None, or installs the stop
    handlers, initialises rclpy without its signal handlers and returns the StopRequest."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from ..base import dds
    from ..base.validation import ParameterError

    if help_requested(argv):
        print_help(help_text(name, summary, {"parameters": table}))
        return None
    try:
        dds.apply()
    except ParameterError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    stop = install_stop()
    import tempfile

    with tempfile.TemporaryFile() as said:  # rcl's own log line of a refusal: not a second line
        saved = os.dup(2)
        sys.stderr.flush()
        os.dup2(said.fileno(), 2)
        try:
            rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
            failed = None
        except Exception as exc:  # rclpy's RCLError: an argument rcl cannot parse (``-p path:=``)
            failed = exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        if failed is None or "failed to initialize rcl" not in str(failed):
            said.seek(0)
            sys.stderr.write(said.read().decode(errors="replace"))
            sys.stderr.flush()
    if failed is not None:
        exc = failed
        if "failed to initialize rcl" not in str(exc):
            raise exc
        print(f"{name}: error: {rcl_argument_error(str(exc))}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    return stop


def rcl_argument_error(text):
    """One line for rcl's refusal of an argument ('failed to initialize rcl: Couldn't parse
    parameter override rule: '-p path:='. Error: ..., at .../arguments.c:352'): what, and the rule."""
    import re

    what = text.split("failed to initialize rcl:", 1)[-1]
    what = re.split(r"\. Error:|, at /", what, maxsplit=1)[0].strip().rstrip(".")
    rule = re.search(r"'(-p [^']*)'", what)
    if rule:
        return (f"--ros-args {rule.group(1)} is invalid: rcl cannot parse it; a parameter is -p NAME:=VALUE "
                f"with a value (an empty string is -p NAME:=\"''\")")
    return f"--ros-args is invalid: rcl cannot parse it: {what}"


def spin_until(executor, stop, done=None):
    """Spin ``executor`` until a stop request, shutdown, or ``done()``."""
    while not stop.requested and executor.context.ok() and not (done is not None and done()):
        executor.spin_once(timeout_sec=POLL)


def spin_node(node_class, name, args=None, table=(), summary="", spin=None):
    """``main`` of a node executable (module doc); returns the exit code. ``spin(node, executor,
    stop)`` replaces the plain executor loop (``spin_until``)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from ..base.validation import ParameterError

    stop = begin(list(sys.argv if args is None else args), name, summary, table)
    if stop is None:
        return 0
    node = executor = None
    code = 0
    try:
        if not stop.requested:
            node = node_class()
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            if spin is None:
                spin_until(executor, stop, getattr(node, "done", None))
            else:
                spin(node, executor, stop)
            if hasattr(node, "close"):
                node.close(interrupted=stop.requested)
    except ParameterError as exc:  # (the same line as the recorder's, replay's and pitch-sim's)
        print(f"{name}: error: {exc}", file=sys.stderr, flush=True)
        code = 2
    finally:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        ignore_from_now()
    return code
