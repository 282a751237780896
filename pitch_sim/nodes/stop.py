"""Stop requests from SIGINT and SIGTERM, handled by the process itself (ROS-free).

rclpy's own handlers are not used by the pitch_sim executables: they shut every context down
from a second thread (``rclpy::shutdown_contexts`` in rclpy's deferred signal thread) while the
main thread may be publishing, taking or waiting on that context (``RCLError: publisher's
context is invalid``; the plant and controller use private wait sets outside rclpy's handle
guards, where such a race can crash the process), and they chain to Python's
KeyboardInterrupt, which a second SIGINT raises anywhere, e.g. inside ``destroy_node`` (a
terminal's Ctrl-C reaches every process of the group, and ``ros2 launch`` forwards another).
Here a signal only sets ``requested``; the main thread sees it within a poll period, finishes
its work (acknowledgements, the recorder's drain), destroys its nodes and shuts rclpy down
in order. Signals after the first are counted and otherwise ignored. A node started by ``pitch-sim run``
begins with the stop signals blocked (``held_in_children``) and unblocks them once its
StopRequest is installed, so a stop during its start-up ends it cleanly, not with a
KeyboardInterrupt traceback from an import. A process that has not ended
STUCK_AFTER s after the first signal is stuck somewhere (a DDS teardown that never returns, say):
faulthandler then prints every thread's stack to stderr and ends it with exit code 1, so a
stopped node never hangs (``ros2 launch`` would SIGKILL it after 10 s without a word). When the main function
returns, ``ignore_from_now`` sets SIGINT and SIGTERM to SIG_IGN: at interpreter exit CPython puts
SIG_DFL back for signals with a Python handler, and a signal during the DDS teardown that
follows (participants are destroyed then) would kill the process with -2 after a clean run.
"""

import faulthandler
import signal
from contextlib import contextmanager

_installed = None
#: Seconds after the first stop signal at which a process still alive dumps its stacks and exits.
STUCK_AFTER = 15.0


#: The signals that stop a pitch_sim process cleanly.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: Environment variable with the PID of the ``pitch-sim run`` that started a node process.
PARENT_ENV = "PITCH_SIM_PARENT_PID"


class StopRequest:
    """SIGINT/SIGTERM/SIGHUP handler: ``requested`` becomes True at the first signal, ``signal``
    is the first signal's number."""

    def __init__(self, stuck_after=None):
        self.requested = False
        self.signals = 0
        self.signal = None
        self.stuck_after = STUCK_AFTER if stuck_after is None else stuck_after
        for sig in STOP_SIGNALS:
            signal.signal(sig, self)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)  # (held since the start: held_in_children)

    def __call__(self, signum, frame):
        self.signals += 1
        if not self.requested:
            self.signal = signum
            faulthandler.dump_traceback_later(self.stuck_after, exit=True)
        self.requested = True


@contextmanager
def held_in_children():
    """Child processes started inside the block begin with the stop signals blocked (a blocked
    signal stays pending across exec): one that arrives while the child is still importing —
    ``pitch-sim run --timeout 0.01`` stops its nodes within milliseconds — waits until the child's
    StopRequest handles it, instead of raising KeyboardInterrupt (a traceback) in the middle of an
    import. This process's own mask is restored at the end of the block (its signals pending
    meanwhile are then delivered)."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def die_with_parent(environ=None):
    """A node started by ``pitch-sim run`` (PARENT_ENV set) gets SIGTERM when that process dies,
    however it dies (SIGKILL included: Linux's parent-death signal), and stops cleanly then; if the
    parent is already gone, it ends at once. No effect elsewhere or without PARENT_ENV."""
    import ctypes
    import os
    import sys

    parent = (os.environ if environ is None else environ).get(PARENT_ENV, "")
    if not parent.isdigit() or not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != int(parent):  # the parent died before the death signal was armed
        os._exit(0)


def install(stuck_after=None):
    """The process's StopRequest (installed at the first call; module doc); ``stuck_after``
    replaces STUCK_AFTER (``pitch-sim run`` waits for its children's clean stop)."""
    global _installed
    if _installed is None:
        _installed = StopRequest(stuck_after)
        die_with_parent()
    return _installed


def ignore_from_now():
    """The process is ending: the stop signals are ignored from here on (module doc)."""
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_IGN)
