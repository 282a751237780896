"""The plant's command gate: which control moments are accepted, and what replaces the others.

A command is a moment u_c [N·m] from ``pitch/moment``. ``admit`` returns the moment the plant
steps with, or None when the command is ignored:

* ignored (None): while a publisher outside ``allowed_controllers`` is present (``blocked``,
  counted as rejected), and *stale* commands — after a timeout or reset, a command sent before
  the awaited state was published answers an older state (counted as stale).
* refused: NaN/±inf, or |u_c| > moment_limit with limit_policy ``refuse`` (counted as rejected;
  over-limit ones also as over_limit). The step then gets the timeout policy's moment.
* clamped: |u_c| > moment_limit with ``clamp`` → ±moment_limit (counted as over_limit).

The timeout policy's moment is the last accepted command (``hold``) or 0 (``zero``). ROS-free:
the node passes the values, the source timestamps and wall times.
"""

import collections
import math


class CommandGate:
    """Validation, limits, timeout policy, stale detection and their counters."""

    def __init__(self, values):
        self.values = values
        self.counts = collections.Counter()
        self.last_command = 0.0
        self.last_accepted_mono = None  # wall time [s, time.monotonic] of the last accepted command
        self.blocked = ""  # names of publishers outside allowed_controllers ('' = none)
        self.timed_out = False
        self.published_ns = 0  # system-clock publish time of the newest state (set by the node)
        self._check_stale = False

    def configure(self, values):
        """Use a new set of parameter values (moment_limit, limit_policy, timeout_policy)."""
        self.values = values

    def policy_moment(self):
        """The timeout policy's moment [N·m]: last accepted command (hold) or 0 (zero)."""
        return self.last_command if self.values["timeout_policy"] == "hold" else 0.0

    def held_moment(self):
        """The moment a zero-order hold applies now: the policy's after a timeout, else the last command."""
        return self.policy_moment() if self.timed_out else self.last_command

    def expect_fresh(self):
        """Ignore commands sent before the newest state was published until a fresh one arrives."""
        self._check_stale = True

    def admit(self, value, source_ns, now_mono):
        """The moment to step with for one command, or None if it is ignored (module doc).

        Returns (moment or None, problem text or None); the problem text is for a throttled log.
        """
        if self.blocked:
            self.counts["rejected"] += 1
            return None, None
        if self._check_stale:
            if source_ns < self.published_ns:
                self.counts["stale"] += 1
                return None, None
            self._check_stale = False
        problem = None
        limit = self.values["moment_limit"]
        if not math.isfinite(value):
            self.counts["rejected"] += 1
            problem = f"command {value} N·m refused: not finite"
            value = self.policy_moment()
        elif abs(value) > limit:
            self.counts["over_limit"] += 1
            if self.values["limit_policy"] == "clamp":
                value = math.copysign(limit, value)
                self.last_command = value
            else:
                self.counts["rejected"] += 1
                problem = f"command {value} N·m refused: |u| > moment_limit {limit}"
                value = self.policy_moment()
        else:
            self.last_command = value
        self.last_accepted_mono = now_mono
        self.timed_out = False
        return value, problem

    def check_timeout(self, now_mono, timeout):
        """Zero-order hold: True when this call starts a timeout (no command for ``timeout`` s)."""
        if self.timed_out or self.last_accepted_mono is None or now_mono - self.last_accepted_mono <= timeout:
            return False
        self.timed_out = True
        self.counts["timeouts"] += 1
        return True

    def timeout(self):
        """Lockstep: the awaited command did not come; count it, ignore its late answer; the moment."""
        self.counts["timeouts"] += 1
        self.expect_fresh()
        return self.policy_moment()

    def reset(self):
        """A reset: no last command, late answers to the old run are stale."""
        self.last_command = 0.0
        self.timed_out = False
        self.expect_fresh()
