"""The plant's diagnostics: latency statistics and the /diagnostics message.

Latency [s] is the wall time from publishing a state to receiving the command that answers it
(lockstep), or from the newest state published before a command was sent to its receipt
(real time). The plant publishes one DiagnosticStatus (hardware_id ``pitch_sim``) at 1 Hz and
at the end of a run; its level is WARN when ``problems`` is not empty.
"""

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

HARDWARE_ID = "pitch_sim"


def status_name(node_fqn):
    """The DiagnosticStatus name of the plant node ``node_fqn`` (``/uav1/plant: pitch plant``)."""
    return f"{node_fqn}: pitch plant"


def plant_values(msg, node=None):
    """{key: value} of a plant's status (hardware_id HARDWARE_ID) in a DiagnosticArray (or a
    decoded one from a log) — of the plant node ``node`` (fully qualified name) when given: with
    several vehicles /diagnostics carries every plant's status — None when the message has none."""
    for status in msg.status:
        if status.hardware_id == HARDWARE_ID and (node is None or status.name == status_name(node)):
            return {kv.key: kv.value for kv in status.values}
    return None


class LatencyStats:
    """Latency samples [s] counted in log-spaced bins 1 % wide from 1 µs to 100 s (below and
    above: the end bins): constant memory however long a run lasts, percentiles within 1 %."""

    LOW, HIGH, RATIO = 1e-6, 100.0, 1.01

    def __init__(self):
        self._log_ratio = math.log(self.RATIO)
        self._last = int(math.log(self.HIGH / self.LOW) / self._log_ratio) + 1
        self._counts = [0] * (self._last + 1)
        self.count = 0

    def record(self, seconds):
        if seconds <= self.LOW:
            i = 0
        elif seconds >= self.HIGH:
            i = self._last
        else:
            i = min(self._last, 1 + int(math.log(seconds / self.LOW) / self._log_ratio))
        self._counts[i] += 1
        self.count += 1

    def percentiles(self):
        """(p50, p99) [s] (the geometric middle of the bin holding each), NaN without samples."""
        if not self.count:
            return math.nan, math.nan
        cumulative = np.cumsum(self._counts)
        bins = np.searchsorted(cumulative, (0.5 * self.count, 0.99 * self.count))
        middle = self.LOW * self.RATIO ** (np.clip(bins, 1, self._last - 1) - 0.5)
        return float(middle[0]), float(middle[1])


def diagnostic_array(name, values, problems, stamp):
    """DiagnosticArray with one status: ``values`` as key/values, WARN with ``problems``."""
    status = DiagnosticStatus(name=name, hardware_id=HARDWARE_ID)
    status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
    status.message = "; ".join(problems) or str(values.get("mode", ""))
    status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp
    return msg
