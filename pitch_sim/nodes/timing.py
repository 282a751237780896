"""The plant's timing policies: when a step happens and which command it uses.

Both policies drive the plant node through four calls: ``node.step(moment)`` (integrate one
step, publish the new state; False when the run's duration is reached), ``node.publish_state()``,
``node.gate`` (the CommandGate) and ``node.sim`` (the PlantSimulation).

* ``Lockstep``: publish state n; at a control instant wait for the command that answers it,
  then step with it held until the next control instant (``control_period`` steps); open loop
  (``command_publishers: 0``) it steps with the held command without waiting. Paced by
  ``real_time_factor`` > 0 (step k not before k·Δt/factor of wall time), else as fast as the
  loop allows. A missing command is replaced by the timeout policy's moment after
  ``command_timeout`` (wall time). For speed it waits on a private wait set holding only the
  command subscription (topics.FastWait) for at most FAST_TURN s per executor turn; in the
  composed layout it first lets the in-process peers (controller, recorder, collector) take
  what was just published (``peers``), so a step costs no executor turn and no process hop.
* ``RealTime``: step k is due at t_0 + k·Δt/factor on the monotonic clock; a late wakeup
  integrates every due step (an overrun) instead of stretching time; the latest accepted
  command is held (zero-order hold), the policy's moment after ``command_timeout``.
"""

import collections
import time

from rclpy.clock import Clock, ClockType

#: Longest time [s] a fast path keeps the executor waiting (services stay responsive).
FAST_TURN = 0.02
#: Open-loop lockstep steps per executor turn at most.
OPEN_LOOP_BURST = 200
#: Composed layout: observers (recorder, collector) take what was delivered every this many steps.
OBSERVE_EVERY = 64


class _Policy:
    """Shared pieces: the node, its parameters, the wall-clock schedule t_0 + k·Δt/factor."""

    def __init__(self, node):
        self.node = node
        self.sim = node.sim
        self.gate = node.gate
        self.params = node.params
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.paused = False
        self.wall0_ns = 0
        self.k = 0
        self.n0 = 0

    def factor(self):
        rtf = self.params.values["real_time_factor"]
        return rtf if rtf > 0 else 1.0

    def period(self):
        """Wall seconds per step on the schedule."""
        return self.sim.dt / self.factor()

    def rebase(self):
        """Restart the wall-clock schedule at now and the current step."""
        self.wall0_ns = time.monotonic_ns()
        self.k = 0
        self.n0 = self.sim.n

    def timer(self, period, callback, autostart=True):
        return self.node.create_timer(period, callback, clock=self._steady, autostart=autostart)

    def retimed(self, timer, callback):
        """A schedule timer recreated with the current period (same running state)."""
        if timer is None:
            return None
        running = not timer.is_canceled()
        self.node.destroy_timer(timer)
        return self.timer(self.period(), callback, autostart=running)

    def warn_timeout(self):
        self.node.get_logger().warning(
            f"no command within {self.params['command_timeout']} s at t={self.sim.t:.6g} s; "
            f"applying policy '{self.params['timeout_policy']}'", throttle_duration_sec=5.0)

    def log_problem(self, problem):
        if problem:
            self.node.get_logger().warning(problem, throttle_duration_sec=5.0)


class Lockstep(_Policy):
    """Lockstep timing (module doc)."""

    mode = "lockstep"

    def __init__(self, node):
        super().__init__(node)
        self.open_loop = self.params["command_publishers"] == 0
        self.awaiting = False  # a control-instant state is out and its command not in yet
        self.command = None  # moment held over the current control period (None: awaiting)
        self.peers = ()  # in-process nodes with serve() that answer states (composed layout)
        self.observers = ()  # in-process nodes with serve() that only listen (served in batches)
        self._unobserved = 0
        self._published_mono = 0.0
        self._pace = None
        self._watchdog = self.timer(self.params["command_timeout"], self.on_timeout, autostart=False)
        self._burst = node.create_guard_condition(self._continue)

    # life cycle -----------------------------------------------------------------------------
    def start(self):
        self.rebase()
        self._set_pacing(self.params["real_time_factor"] > 0)
        self.begin()

    def begin(self):
        """Publish the current state and wait for its command (or go on, open loop)."""
        self.node.publish_state()
        self._after_state()
        if self.awaiting:
            self._watchdog.reset()
        if self.command is not None or self.peers:
            self._burst.trigger()

    def _after_state(self):
        """Decide what the newest state needs: its command (control instant) or the held one."""
        self._published_mono = time.monotonic()
        if self.open_loop:
            self.command = self.gate.last_command
        elif self.sim.control_instant():
            self.command = None
            self.awaiting = True

    def finish(self):
        self.awaiting = False
        self._watchdog.cancel()

    def reset(self):
        self.awaiting = False
        self.command = None
        self.rebase()
        self.begin()

    def pause(self, paused):
        self.paused = paused
        if paused:
            self._watchdog.cancel()
            return
        self.rebase()
        if self.command is not None:
            self.run()
        elif self.awaiting:
            self._watchdog.reset()

    def configure(self, changed):
        """Parameters changed while running: timers and schedule follow."""
        if "command_timeout" in changed:
            running = not self._watchdog.is_canceled()
            self.node.destroy_timer(self._watchdog)
            self._watchdog = self.timer(self.params.values["command_timeout"], self.on_timeout, autostart=running)
        if changed & {"dt", "real_time_factor"}:
            self.rebase()
            self._pace = self.retimed(self._pace, self._on_pace)
            if self.node.started:
                self._set_pacing(self.params.values["real_time_factor"] > 0)

    # stepping -------------------------------------------------------------------------------
    def _paced(self):
        return self.params.values["real_time_factor"] > 0

    def _due(self):
        """True when the wall clock allows the next step (always when not paced)."""
        if not self._paced():
            return True
        target = (self.sim.n - self.n0 + 1) * self.period()
        return (time.monotonic_ns() - self.wall0_ns) * 1e-9 >= target

    def run(self, turn_end=None):
        """Step while a command is at hand and the schedule allows, for one executor turn."""
        turn_end = time.monotonic() + FAST_TURN if turn_end is None else turn_end
        burst = 0
        while not (self.paused or self.node.finished):
            if self.command is None:
                self.command = self._take(turn_end)
                if self.command is None:
                    if self.awaiting:
                        self._watchdog.reset()
                    return
            if not self._due():
                return  # the pacing timer continues
            if not self.node.step(self.command):
                return
            self._after_state()
            burst += 1
            if (self.open_loop and burst >= OPEN_LOOP_BURST) or (self.peers and time.monotonic() > turn_end):
                self.serve_observers()
                # let services and timers run between bursts; the guard condition resumes
                if self.awaiting:
                    self._watchdog.reset()
                self._burst.trigger()
                return

    def _continue(self):
        if self.node.started:
            self.run()

    def _on_pace(self):
        if not (self.paused or self.node.finished) and self.command is not None:
            self.run()

    def _set_pacing(self, paced):
        if paced and self._pace is None:
            self._pace = self.timer(self.period(), self._on_pace)
        elif not paced and self._pace is not None:
            self.node.destroy_timer(self._pace)
            self._pace = None
            if self.command is not None and not self.paused:
                self.run()

    # commands -------------------------------------------------------------------------------
    def _take(self, turn_end):
        """The awaited command from the fast path, or None to hand back to the executor."""
        if self._paced():
            return None
        for peer in self.peers:
            peer.serve()
        self._unobserved += 1
        if self._unobserved >= OBSERVE_EVERY:
            self.serve_observers()
        timeout = self.params.values["command_timeout"]
        fast = self.node.fast
        while True:
            expires = self._published_mono + timeout
            if time.monotonic() >= expires:
                return self._timed_out()
            taken = fast.take_now() if self.peers else None
            if taken is None:
                taken = fast.take(min(turn_end, expires))
            if taken is None:
                if time.monotonic() >= expires and self.node.context.ok():
                    continue
                return None
            moment = self.admit(taken[1].data, taken[2])
            if moment is not None:
                return moment
            if not self.awaiting:
                return None

    def serve_observers(self):
        """Let the in-process observers take what was delivered to them."""
        self._unobserved = 0
        for observer in self.observers:
            observer.serve()

    def admit(self, value, info):
        """A command from the fast path or the executor: the moment for the awaited state or None."""
        now = time.monotonic()
        moment, problem = self.gate.admit(value, info["source_timestamp"], now)
        self.log_problem(problem)
        if moment is None:
            return None
        if not self.awaiting:
            if not self.open_loop:
                self.gate.counts["unexpected"] += 1
            return None
        self.awaiting = False
        self.node.latency.record(now - self._published_mono)
        return moment

    def on_command(self, msg, info):
        """Executor callback of pitch/moment."""
        moment = self.admit(msg.data, info)
        if moment is not None:
            self._watchdog.cancel()
            self.command = moment
            self.run()

    def _timed_out(self):
        self.awaiting = False
        self.warn_timeout()
        return self.gate.timeout()

    def on_timeout(self):
        self._watchdog.cancel()
        if not self.awaiting or self.paused:
            return
        self.command = self._timed_out()
        self.run()

    def diagnostics(self):
        return {}


class RealTime(_Policy):
    """Real-time timing (module doc)."""

    mode = "realtime"

    def __init__(self, node):
        super().__init__(node)
        self._tick = None
        self.sim_minus_wall = 0.0
        self._sent = collections.deque(maxlen=64)  # publish times [ns] of recent states

    def start(self):
        self.gate.last_accepted_mono = time.monotonic()
        self.rebase()
        self.node.publish_state()
        self._sent.append(self.gate.published_ns)
        self._tick = self.timer(self.period(), self._on_tick)

    def finish(self):
        if self._tick is not None:
            self._tick.cancel()

    def reset(self):
        self._sent.clear()
        self.rebase()
        self.node.publish_state()
        if self._tick is not None and self._tick.is_canceled():
            self._tick.reset()

    def pause(self, paused):
        self.paused = paused
        if not paused:
            self.rebase()
            self.gate.last_accepted_mono = time.monotonic()

    def configure(self, changed):
        if changed & {"dt", "real_time_factor"}:
            self.rebase()
            self._tick = self.retimed(self._tick, self._on_tick)

    def _on_tick(self):
        """Integrate every step that is due, then take commands until the next one, for at most
        FAST_TURN s per executor turn."""
        turn_end = time.monotonic() + FAST_TURN
        period_ns = self.period() * 1e9
        while not (self.paused or self.node.finished):
            if not self._due_steps(period_ns):
                return
            next_due = (self.wall0_ns + (self.k + 1) * period_ns) * 1e-9
            if next_due > turn_end:
                return
            while True:
                taken = self.node.fast.take(next_due)
                if taken is None:
                    break
                self.admit(taken[1].data, taken[2])

    def _due_steps(self, period_ns):
        """Integrate the steps due by now with the held command; False when finished."""
        missed = int((time.monotonic_ns() - self.wall0_ns) / period_ns) - self.k
        if missed <= 0:
            return True
        if missed > 1:
            self.gate.counts["overruns"] += 1
            self.gate.counts["late_steps"] += missed - 1
        if self.params.values["command_publishers"] > 0 and self.gate.check_timeout(
                time.monotonic(), self.params.values["command_timeout"]):
            self._sent.clear()
            self.node.get_logger().warning(f"no command for {self.params['command_timeout']} s; "
                                           f"applying policy '{self.params['timeout_policy']}'")
        command = self.gate.held_moment()
        for _ in range(missed):
            self.k += 1
            if not self.node.step(command):
                return False
            self._sent.append(self.gate.published_ns)
        self.sim_minus_wall = (self.k * period_ns - (time.monotonic_ns() - self.wall0_ns)) * 1e-9 * self.factor()
        return True

    def admit(self, value, info):
        """Store a command (zero-order hold) and measure its latency."""
        moment, problem = self.gate.admit(value, info["source_timestamp"], time.monotonic())
        self.log_problem(problem)
        if moment is not None:
            self._record_latency(info["source_timestamp"])

    def on_command(self, msg, info):
        self.admit(msg.data, info)

    def _record_latency(self, sent_ns):
        """Receipt time minus the publish time of the newest state published before the
        command was sent (system clock): exact while the controller keeps up, a lower bound
        when it answers a backlog (commands carry no stamp)."""
        sent = self._sent
        for i in range(len(sent) - 1, -1, -1):
            if sent[i] <= sent_ns:
                self.node.latency.record((time.time_ns() - sent[i]) * 1e-9)
                return

    def diagnostics(self):
        return {"sim_minus_wall": self.sim_minus_wall}
