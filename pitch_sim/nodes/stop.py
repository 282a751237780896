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
in order. Signals after the first are counted and otherwise ignored. When the main function
returns, ``ignore_from_now`` sets SIGINT and SIGTERM to SIG_IGN: at interpreter exit CPython puts
SIG_DFL back for signals with a Python handler, and a signal during the DDS teardown that
follows (participants are destroyed then) would kill the process with -2 after a clean run.
"""

import signal

_installed = None


class StopRequest:
    """SIGINT/SIGTERM handler: ``requested`` becomes True at the first signal."""

    def __init__(self):
        self.requested = False
        self.signals = 0
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self)

    def __call__(self, signum, frame):
        self.signals += 1
        self.requested = True


def install():
    """The process's StopRequest (installed at the first call)."""
    global _installed
    if _installed is None:
        _installed = StopRequest()
    return _installed


def ignore_from_now():
    """The process is ending: SIGINT and SIGTERM are ignored from here on (module doc)."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
