"""The plant's command gate: which control moments are valid, and what replaces the others.

A command is a moment u_c [N·m] from one of the plant's inputs (``command_mux``). ``check``
returns the moment the plant steps with:

* valid: u_c itself;
* clamped: |u_c| > moment_limit with limit_policy ``clamp`` → ±moment_limit (counted as
  over_limit);
* refused: NaN/±inf, or |u_c| > moment_limit with limit_policy ``refuse`` (counted as rejected;
  over-limit ones also as over_limit): the timeout policy's moment instead.

The timeout policy's moment is the last command used (``hold``) or 0 (``zero``); ``use``
records the command a step used. ROS-free: the node passes the values.
"""

import collections
import math


class CommandGate:
    """Validation, limits, the timeout policy and their counters."""

    def __init__(self, values):
        self.values = values
        self.counts = collections.Counter()
        self.last_command = 0.0

    def configure(self, values):
        """Use a new set of parameter values (moment_limit, limit_policy, timeout_policy)."""
        self.values = values

    def policy_moment(self):
        """The timeout policy's moment [N·m]: last command used (hold) or 0 (zero)."""
        return self.last_command if self.values["timeout_policy"] == "hold" else 0.0

    def check(self, value):
        """(moment [N·m], valid, problem): the moment for one command (module doc); valid is
        False for a refused command; problem is a text for a throttled log, or None."""
        limit = self.values["moment_limit"]
        if not math.isfinite(value):
            self.counts["rejected"] += 1
            return self.policy_moment(), False, f"command {value} N·m refused: not finite"
        if abs(value) > limit:
            self.counts["over_limit"] += 1
            if self.values["limit_policy"] == "clamp":
                return math.copysign(limit, value), True, None
            self.counts["rejected"] += 1
            return self.policy_moment(), False, f"command {value} N·m refused: |u| > moment_limit {limit}"
        return value, True, None

    def use(self, moment, valid=True):
        """A step uses ``moment``; a valid one becomes the command ``hold`` keeps."""
        if valid:
            self.last_command = moment

    def timeout(self):
        """No command in time: count it; the policy's moment."""
        self.counts["timeouts"] += 1
        return self.policy_moment()

    def reset(self):
        """A reset: no last command."""
        self.last_command = 0.0
