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


class LatencyStats:
    """The first ``capacity`` latency samples [s] and their percentiles."""

    def __init__(self, capacity=1 << 20):
        self._values = np.empty(capacity)
        self.count = 0

    def record(self, seconds):
        if self.count < self._values.size:
            self._values[self.count] = seconds
            self.count += 1

    def percentiles(self):
        """(p50, p99) [s], NaN without samples."""
        if not self.count:
            return math.nan, math.nan
        p50, p99 = np.percentile(self._values[:self.count], (50, 99))
        return float(p50), float(p99)


def diagnostic_array(name, values, problems, stamp):
    """DiagnosticArray with one status: ``values`` as key/values, WARN with ``problems``."""
    status = DiagnosticStatus(name=name, hardware_id=HARDWARE_ID)
    status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
    status.message = "; ".join(problems) or str(values.get("mode", ""))
    status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp
    return msg
