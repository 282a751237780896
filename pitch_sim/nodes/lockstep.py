"""Lockstep timing: publish state n; at a control instant wait for the command that answers it,
then step with it held until the next control instant (``control_period`` steps).

The plant waits on the awaited input (``command_mux``: the highest-priority one with an
allowed publisher) for at most its timeout (wall time), then steps with the timeout policy's
moment. For a run's first answer the timeout counts only once every subscriber acknowledged
the state (at most until ``start_timeout`` after the plant started): until then the loop is
still being wired (DDS discovery over a lossy link may match the controller's side late; the
state is delivered once it does). If every subscriber has it and the answer is still overdue,
the controller most likely answered before its writer had matched the plant (that answer is
lost for good, and discovery may take seconds more over a lossy link): the first state is
published again every timeout until answered or ``start_timeout`` passed (counted as
``states_resent``; subscribers see it again with the same stamp), then the timeout policy. Which state a command answers follows the mux's answer count, so late answers to
older states (after a timeout, a link cut, a reset) are stale and never shift the loop out
of phase. Open loop (``command_publishers: 0``) it steps without waiting, holding the newest
valid command. Paced by ``real_time_factor`` > 0 (step k not before k·Δt/factor of wall time),
else as fast as the loop allows. For speed it waits on a private wait set holding only the
input subscriptions (topics.FastWait) for at most FAST_TURN s per executor turn, and, paced,
sleeps in the turn until a step is due (a step due in a later turn resumes by a guard
condition, or by a timer when the period is longer than a turn: a 1 kHz timer through the
executor cost a core at real time, 6.5 CPU-s for a 6 s run composed); in the
composed layout it first lets the in-process peers (controller, recorder, collector) take what
was just published (``peers``), so a step costs no executor turn and no process hop.
Lost samples are repaired by DDS reliability (config/fastdds.xml: heartbeats every 10 ms).
"""

import time

from .timing import FAST_TURN, Policy

#: Open-loop lockstep steps per executor turn at most.
OPEN_LOOP_BURST = 200
#: Composed layout: observers (recorder, collector) take what was delivered every this many steps.
OBSERVE_EVERY = 64


class Lockstep(Policy):
    """Lockstep timing (module doc)."""

    mode = "lockstep"

    def __init__(self, node):
        super().__init__(node)
        self.open_loop = not self.closed_loop()
        self.awaiting = False  # a control-instant state is out and its command not in yet
        self.command = None  # moment held over the current control period (None: awaiting)
        self.source = None  # the CommandInput whose answer is awaited
        self._unobserved = 0
        self._published_mono = 0.0
        self._wait = self.params["command_timeout"]
        self._first = False  # the run's first answer is awaited (start_timeout applies)
        self._resends = 0
        self._pace = None
        self._watchdog = None
        self._burst = node.create_guard_condition(self._continue)

    # life cycle -----------------------------------------------------------------------------
    def start(self):
        self._first = True
        self._resends = 0
        self.rebase()
        self._set_pacing(self.params["real_time_factor"] > 0)
        self.begin()

    def begin(self):
        """Publish the current state and wait for its command (or go on, open loop)."""
        self.node.publish_state()
        self._after_state()
        if self.awaiting:
            self._arm_watchdog()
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
            source = self.mux.awaited()
            if source is not self.source:
                self.source = source
                if source is not None:
                    source.adopt()
            if source is not None:
                source.expect()
            self._wait = source.timeout if source is not None else self.params.values["command_timeout"]

    def _arm_watchdog(self):
        if self._watchdog is not None and self._watchdog.timer_period_ns == int(self._wait * 1e9):
            self._watchdog.reset()
            return
        if self._watchdog is not None:
            self.node.destroy_timer(self._watchdog)
        self._watchdog = self.timer(self._wait, self.on_timeout)

    def _cancel_watchdog(self):
        if self._watchdog is not None:
            self._watchdog.cancel()

    def finish(self):
        self.awaiting = False
        self._cancel_watchdog()

    def reset(self):
        """Back to t = 0: answers still owed belong to the old run; an answer sent before the
        new first state was published is stale (source timestamp, as after a new writer)."""
        self.awaiting = False
        self.command = None
        if self.source is not None:
            self.source.adopt()
        self.rebase()
        self.begin()

    def pause(self, paused):
        self.paused = paused
        if paused:
            self._cancel_watchdog()
            return
        self.rebase()
        if self.command is not None:
            self.run()
        elif self.awaiting:
            self._arm_watchdog()

    def configure(self, changed):
        """Parameters changed while running: timers and schedule follow (timeouts at the next wait)."""
        if changed & {"dt", "real_time_factor"}:
            self.rebase()
            self._pace = self.retimed(self._pace, self._on_pace, self._pace_period())
            if self.node.started:
                self._set_pacing(self.params.values["real_time_factor"] > 0)

    # stepping -------------------------------------------------------------------------------
    def _paced(self):
        return self.params.values["real_time_factor"] > 0

    def _until_due(self):
        """Wall seconds until the schedule allows the next step (≤ 0: now; always when not paced)."""
        if not self._paced():
            return 0.0
        target = (self.sim.n - self.n0 + 1) * self.period()
        return target - (time.monotonic_ns() - self.wall0_ns) * 1e-9

    def _pace_period(self):
        """The pacing timer's period: the step period, at least one turn (a shorter wait is
        slept in the turn)."""
        return max(self.period(), FAST_TURN)

    def run(self, turn_end=None):
        """Step while a command is at hand and the schedule allows, for one executor turn."""
        turn_end = time.monotonic() + FAST_TURN if turn_end is None else turn_end
        burst = 0
        while not (self.paused or self.node.finished):
            if self.command is None:
                self.command = self._take(turn_end)
                if self.command is None:
                    if self.awaiting:
                        self._arm_watchdog()
                    return
            wait = self._until_due()
            if wait > 0:
                if time.monotonic() + wait > turn_end:
                    if wait < FAST_TURN:
                        self._burst.trigger()  # due soon: the next turn, after the other callbacks
                    return  # else the pacing timer continues
                time.sleep(wait)
            if not self.node.step(self.command):
                return
            self._after_state()
            burst += 1
            if (self.open_loop and burst >= OPEN_LOOP_BURST) or (self.peers and time.monotonic() > turn_end):
                self.serve_observers()
                # let services and timers run between bursts; the guard condition resumes
                if self.awaiting:
                    self._arm_watchdog()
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
            self._pace = self.timer(self._pace_period(), self._on_pace)
        elif not paced and self._pace is not None:
            self.node.destroy_timer(self._pace)
            self._pace = None
            if self.command is not None and not self.paused:
                self.run()

    # commands -------------------------------------------------------------------------------
    def _take(self, turn_end):
        """The awaited command from the fast path, or None to hand back to the executor."""
        for peer in self.peers:
            peer.serve()
        self._unobserved += 1
        if self._unobserved >= OBSERVE_EVERY:
            self.serve_observers()
        inputs = self.node.inputs
        while True:
            now = time.monotonic()
            expires = self._published_mono + self._wait
            if now >= expires:
                verdict = self._verdict(now)
                if verdict == "timeout":
                    return self._timed_out()
                expires = self._resend() if verdict == "resend" else now + FAST_TURN
            taken = inputs.take_now() if self.peers else None
            if taken is None:
                taken = inputs.take(min(turn_end, expires))
            if taken is None:
                if time.monotonic() >= expires and self.node.context.ok():
                    continue
                return None
            moment = self.admit(taken[0], taken[1].data, taken[2])
            if moment is not None:
                return moment
            if not self.awaiting:
                return None

    def serve_observers(self):
        """Let the in-process observers take what was delivered to them."""
        self._unobserved = 0
        for observer in self.observers:
            observer.serve()

    def admit(self, source, value, info):
        """A command on ``source`` (a CommandInput): the moment for the awaited state, or None
        (blocked, overridden, stale, unexpected, or open loop: held from the next step)."""
        if source.blocked:
            self.mux.counts["blocked"] += 1
            return None
        if self.node.finished:  # the answer to the run's last state: nothing to step
            return None
        if self.open_loop:
            moment, valid, problem = self.gate.check(value)
            self.log_problem(problem)
            self.gate.use(moment, valid)
            return None
        if source is not self.source:
            if not (self.awaiting and self.node.inputs.refresh() and self.mux.awaited() is source):
                below = self.source is not None and source.priority > self.source.priority
                (self.mux.counts if below else self.gate.counts)["overridden" if below else "unexpected"] += 1
                return None
            self.source = source  # a higher-priority input appeared during the wait
            source.adopt()
            source.expect()
        verdict = source.answer(info.get("publication_sequence_number"), info["source_timestamp"],
                                self.node.published_ns)
        if verdict == "unexpected":
            self.gate.counts["unexpected"] += 1
            return None
        if verdict == "stale" or not self.awaiting:
            self.gate.counts["stale"] += 1
            return None
        now = time.monotonic()
        moment, valid, problem = self.gate.check(value)
        self.log_problem(problem)
        self.gate.use(moment, valid)
        self.awaiting = False
        self._first = False
        self.node.latency.record(now - self._published_mono)
        return moment

    def on_command(self, source, msg, info):
        """Executor callback of an input subscription."""
        moment = self.admit(source, msg.data, info)
        if moment is not None:
            self._cancel_watchdog()
            self.command = moment
            self.run()

    def _verdict(self, now):
        """What the wait for the awaited command needs now: 'wait', 'resend' (the run's first
        state) or 'timeout' (module doc)."""
        if now < self._published_mono + self._wait:
            return "wait"
        if not self._first or now >= self.node.start_mono + self.params["start_timeout"]:
            return "timeout"
        if not self.node.state_delivered():
            return "wait"
        return "resend"

    def _resend(self):
        """Publish the run's first state again; the wait starts over. Returns its new end."""
        self._resends += 1
        self.gate.counts["resent"] += 1
        self.node.get_logger().warning(
            f"no answer to the first state within {self._wait} s though every subscriber has it; "
            f"publishing it again ({self._resends}). Harmless: the controller's side of the DDS match came after "
            "the plant's, and the state or its answer sent in between is lost for good (volatile endpoints); "
            "a log holds the state twice, analyze counts it once")
        self.node.publish_state(again=True)
        self._published_mono = time.monotonic()
        if self.source is not None:
            self.source.adopt()
            self.source.expect()
        return self._published_mono + self._wait

    def _timed_out(self):
        self.awaiting = False
        if self.source is not None:
            self.source.timed_out(first=self._first)
        self._first = False
        self.warn_timeout(self.source, self._wait)
        return self.gate.timeout()

    def current_input(self):
        return self.source

    def on_timeout(self):
        self._cancel_watchdog()
        if not self.awaiting or self.paused:
            return
        verdict = self._verdict(time.monotonic())
        if verdict != "timeout":
            if verdict == "resend":
                self._resend()
            self._arm_watchdog()  # still being wired, or re-sent: look again after a timeout
            return
        self.command = self._timed_out()
        self.run()
