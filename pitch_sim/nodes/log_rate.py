"""Warnings of one kind at most once per period, with the count of those held back.

rclpy's ``throttle_duration_sec`` inspects the caller's stack frame on every call, throttled or
not (``inspect.getframeinfo``: measured ≈ 0.3 ms a call), which made a recorder that logged a
gap per message fall seconds behind a 1 kHz publisher. Here a suppressed warning costs one
clock read, and the next warning that is shown says how many were held back.
"""

import time


class RateLimited:
    """``warning(text)`` through ``logger`` at most every ``period`` s (module doc)."""

    def __init__(self, logger, period):
        self.logger, self.period = logger, period
        self._last = -float("inf")
        self._held = 0

    def warning(self, text):
        now = time.monotonic()
        if now - self._last < self.period:
            self._held += 1
            return
        if self._held:
            text += f" ({self._held} more like it in the last {now - self._last:.3g} s)"
        self.logger.warning(text)
        self._last, self._held = now, 0
