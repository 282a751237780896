"""The actuator: from the command to the moment applied over [t_n, t_{n+1}) (ROS-free).

With c_n the command answering the state of step n (after the plant's moment_limit and the
controller's saturation), the actuator applies

    c'_n = c_{n−d}   (0 for n < d; d = ``delay_steps``: a bus or a servo's dead time),
    y_n  = α y_{n−1} + (1 − α) c'_n,   α = exp(−Δt/τ)   (first-order lag, τ = ``time_constant``),
    a_n  = a_{n−1} + clip(y_n − a_{n−1}, −R Δt, R Δt)   (rate limit R = ``rate_limit`` [N·m/s]),

with y_{−1} = a_{−1} = 0 and y_n := a_n after the limit (the servo's output is its state). The lag
is the exact (step-invariant) discretisation of τ y' + y = c with c held over a step, taken at
the step's end, so τ = 0 is the ideal actuator and adds no step of delay. That end value is the
moment applied over the whole step [t_n, t_{n+1}): exact for the lag alone, not for the cascade
lag → plant, whose moment it leads by Δt/2 − Δt²/(12τ) (O(Δt); doc/flight.md, *Lag*: a delay margin of
310 steps against the exact cascade's 309 for the study's loop). τ [s], R [N·m/s] (inf: no limit).
"""

import math
from collections import deque

#: The actuator's plant parameters (``actuator.<name>``), in table order.
NAMES = ("delay_steps", "time_constant", "rate_limit")


class Actuator:
    """The chain above; ``apply`` is called once per step, in order."""

    def __init__(self, values, dt):
        self.dt = float(dt)
        self.delay = int(values["actuator.delay_steps"])
        self.configure(values)
        self.reset()

    @staticmethod
    def wanted(values):
        """True when the actuator is not ideal."""
        return (values.get("actuator.delay_steps", 0) != 0 or values.get("actuator.time_constant", 0.0) != 0
                or values.get("actuator.rate_limit", math.inf) != math.inf)

    def configure(self, values):
        """Take a new time constant and rate limit (live); the delay line and output keep their state."""
        tau = float(values["actuator.time_constant"])
        self.alpha = math.exp(-self.dt / tau) if tau > 0 else 0.0
        self.max_change = float(values["actuator.rate_limit"]) * self.dt

    def reset(self):
        """Back to rest: output 0, the delay line full of zeros."""
        self.output = 0.0
        self._line = deque([0.0] * self.delay)

    def apply(self, command):
        """The moment a_n applied over this step for the command c_n (module doc)."""
        line = self._line
        if self.delay:
            line.append(command)
            command = line.popleft()
        y = self.alpha * self.output + (1.0 - self.alpha) * command if self.alpha else command
        if self.max_change != math.inf:
            y = self.output + min(max(y - self.output, -self.max_change), self.max_change)
        self.output = y
        return y
