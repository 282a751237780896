"""Real-time timing: step k is due at t_0 + k·Δt/factor on the monotonic clock.

A late wakeup integrates every due step (an overrun) instead of stretching time, so there is
no drift. Each step holds the newest command of the selected input (``command_mux``: the
highest-priority input whose newest command is younger than its timeout; zero-order hold);
with no input live the timeout policy's moment applies (counted once per outage) until a
command comes again. Counted for /diagnostics: ``steps_without_command`` (a step that got no
new command since the previous one: its answer was late or lost; clock-free), ``commands_late``
(a command received more than one step period after the state it answers was published;
plant and controller clocks must agree, as on one host or with NTP/PTP) and the latency
percentiles: receipt of a command minus the publish time of the newest state published before
it was sent (system clock; exact while the controller keeps up, a lower bound when it answers
a backlog: commands carry no stamp). In the composed layout the in-process peers (controller,
recorder, collector) take each state as it is published, within the plant's turn (``peers``,
``observers``), as in lockstep, and the controller's answer is stored at once: the plant's turn
lasts up to FAST_TURN s, longer than the keep-last history of an observer served only by the
executor (which lost 753 of 6,001 states), and a turn that ran late left every answer untaken.
"""

import collections
import time

from .timing import FAST_TURN, Policy


class RealTime(Policy):
    """Real-time timing (module doc)."""

    mode = "realtime"

    def __init__(self, node):
        super().__init__(node)
        self._tick = None
        self.sim_minus_wall = 0.0
        self.outage = False
        self.last_source = None  # the input the newest step used
        self._sent = collections.deque(maxlen=64)  # publish times [ns] of recent states

    def _arm_inputs(self):
        """Every input's timeout counts from now (start, resume)."""
        now = time.monotonic()
        for source in self.mux:
            source.last_mono = now

    def start(self):
        self._arm_inputs()
        self.rebase()
        self.node.publish_state()
        self._sent.append(self.node.published_ns)
        self._tick = self.timer(self.period(), self._on_tick)

    def finish(self):
        if self._tick is not None:
            self._tick.cancel()

    def reset(self):
        self._sent.clear()
        self._arm_inputs()  # the inputs' timeouts count from the reset (the controller had no state to answer)
        self.rebase()
        self.node.publish_state()
        if self._tick is not None and self._tick.is_canceled():
            self._tick.reset()

    def pause(self, paused):
        self.paused = paused
        if not paused:
            self.rebase()
            self._arm_inputs()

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
                self._admit_at_hand()
                return
            while True:
                taken = self.node.inputs.take(next_due)
                if taken is None:
                    break
                self.admit(taken[0], taken[1].data, taken[2])

    def _admit_at_hand(self):
        """Store every command already delivered (no wait): in the composed layout the peers'
        answers to a catch-up burst, each held from the step after the state it answers."""
        inputs = self.node.inputs
        taken = inputs.take_now() if self.node.context.ok() else None
        while taken is not None:
            self.admit(taken[0], taken[1].data, taken[2])
            taken = inputs.take_now()

    def held(self):
        """The moment the next step holds: the selected input's newest command, else (closed
        loop, after every input's timeout) the timeout policy's."""
        now = time.monotonic()
        source = self.mux.selected(now)
        closed = self.closed_loop()
        if source is None and closed:
            if not self.outage:
                self.outage = True
                self._sent.clear()
                self.warn_timeout(self.mux.awaited(), self.params["command_timeout"])
                return self.gate.timeout()
            return self.gate.policy_moment()
        self.outage = False
        self.last_source = source
        if source is None or source.last_value is None:
            return self.gate.last_command
        if closed:
            if source.fresh:
                source.fresh = False
            else:
                self.gate.counts["steps_without_command"] += 1
        moment, valid = source.last_value
        self.gate.use(moment, valid)
        return moment

    def _due_steps(self, period_ns):
        """Integrate the steps due by now with the held command; False when finished."""
        missed = int((time.monotonic_ns() - self.wall0_ns) / period_ns) - self.k
        if missed <= 0:
            return True
        if missed > 1:
            self.gate.counts["overruns"] += 1
            self.gate.counts["late_steps"] += missed - 1
        for _ in range(missed):
            self.k += 1
            if not self.node.step(self.held()):
                self.serve_peers()
                return False
            self._sent.append(self.node.published_ns)
            if self.peers or self.observers:
                self.serve_peers()
                self._admit_at_hand()
        self.sim_minus_wall = (self.k * period_ns - (time.monotonic_ns() - self.wall0_ns)) * 1e-9 * self.factor()
        return True

    def admit(self, source, value, info):
        """Store a command on ``source`` (zero-order hold) and measure its latency."""
        if source.blocked:
            self.mux.counts["blocked"] += 1
            return
        now = time.monotonic()
        selected = self.mux.selected(now)
        if selected is not None and selected.priority < source.priority:
            self.mux.counts["overridden"] += 1
        moment, valid, problem = self.gate.check(value)
        self.log_problem(problem)
        source.last_value = (moment, valid)
        source.last_mono = now
        source.fresh = True
        self._record_latency(info["source_timestamp"])

    def on_command(self, source, msg, info):
        self.admit(source, msg.data, info)

    def _record_latency(self, sent_ns):
        """Latency of one command (module doc); late when over one step period."""
        sent = self._sent
        for i in range(len(sent) - 1, -1, -1):
            if sent[i] <= sent_ns:
                latency = (time.time_ns() - sent[i]) * 1e-9
                self.node.latency.record(latency)
                if latency > self.period():
                    self.gate.counts["commands_late"] += 1
                return

    def current_input(self):
        return self.last_source

    def diagnostics(self):
        return {"sim_minus_wall": self.sim_minus_wall}
