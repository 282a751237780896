"""The plant's timing policies: when a step happens and which command it uses.

Both policies (``lockstep.Lockstep``, ``realtime.RealTime``) drive the plant node through
``node.step(moment)`` (integrate one step, publish the new state; False when the run's
duration is reached), ``node.publish_state()``, ``node.gate`` (the CommandGate), ``node.mux``
(the CommandMux of the inputs), ``node.inputs`` (their subscriptions and wait set) and
``node.sim`` (the PlantSimulation). This module holds what they share: the node, its
parameters and the wall-clock schedule t_0 + k·Δt/factor.
"""

import time

from rclpy.clock import Clock, ClockType

from .log_rate import RateLimited

#: Longest time [s] a fast path keeps the executor waiting (services stay responsive).
FAST_TURN = 0.02


class Policy:
    """Shared pieces: the node, its parameters, the wall-clock schedule t_0 + k·Δt/factor."""

    def __init__(self, node):
        self.node = node
        self.sim = node.sim
        self.gate = node.gate
        self.mux = node.mux
        self.params = node.params
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.paused = False
        self._timeout_log = RateLimited(node.get_logger(), 5.0)
        self._problem_log = RateLimited(node.get_logger(), 5.0)
        self.wall0_ns = 0
        self.k = 0
        self.n0 = 0
        self.peers = ()  # in-process nodes with serve() that answer states (composed layout)
        self.observers = ()  # in-process nodes with serve() that only listen

    def factor(self):
        rtf = self.params.values["real_time_factor"]
        return rtf if rtf > 0 else 1.0

    def period(self):
        """Wall seconds per step on the schedule."""
        return self.sim.dt / self.factor()

    def closed_loop(self):
        return self.params.values["command_publishers"] > 0

    def rebase(self):
        """Restart the wall-clock schedule at now and the current step."""
        self.wall0_ns = time.monotonic_ns()
        self.k = 0
        self.n0 = self.sim.n

    def timer(self, period, callback, autostart=True):
        return self.node.create_timer(period, callback, clock=self._steady, autostart=autostart)

    def retimed(self, timer, callback, period=None):
        """A schedule timer recreated with ``period`` (default: the current step period), same
        running state."""
        if timer is None:
            return None
        running = not timer.is_canceled()
        self.node.destroy_timer(timer)
        return self.timer(self.period() if period is None else period, callback, autostart=running)

    def warn_timeout(self, source, timeout):
        where = f" on {source.topic}" if source is not None else " (no command input has a publisher)"
        self._timeout_log.warning(f"no command{where} within {timeout} s at t={self.sim.t:.6g} s; "
                                  f"applying policy '{self.params['timeout_policy']}'")

    def log_problem(self, problem):
        if problem:
            self._problem_log.warning(problem)

    def serve_peers(self):
        """Composed layout: let the in-process peers, then the observers, take what was
        delivered to them (no executor turn)."""
        for node in self.peers:
            node.serve()
        for node in self.observers:
            node.serve()

    def diagnostics(self):
        """Policy-specific /diagnostics values."""
        return {}

    def input_topic(self):
        """The input whose commands are used now ('' when none)."""
        source = self.current_input()
        return source.topic if source is not None else ""
