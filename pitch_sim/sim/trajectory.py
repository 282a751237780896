"""A sampled run in the engine's convention: t_n [s], θ_n [rad], q_n [rad/s] and the moment
u_n [N·m] applied over [t_n, t_{n+1}) (``moment[N]``, at the final state, is never applied).
With the flight-like models on, θ, q and the moment stay the true state and the applied moment;
``theta_measured``, ``q_measured`` (what the controller saw at step n) and ``command`` (what it
asked for at step n [N·m]) are columns of their own."""

import csv
from dataclasses import dataclass

import numpy as np


def command_per_state(commands, states):
    """The command answering each of ``states`` states, as sent [N·m]: the lockstep loop answers
    state n with its n-th command, so with at least ``states`` − 1 commands received (the last
    state's answer may come after the run) command[n] = commands[n] (NaN for an unanswered last
    state); None when fewer arrived (a timeout, control_period > 1: the order says nothing)."""
    commands = np.asarray(commands, float)
    if states == 0 or commands.size < states - 1:
        return None
    out = np.full(states, np.nan)
    take = min(states, commands.size)
    out[:take] = commands[:take]
    return out


@dataclass
class Trajectory:
    """Sampled run: t [s], theta [rad], q [rad/s], moment [N·m] (applied from t_n)."""

    t: np.ndarray
    theta: np.ndarray
    q: np.ndarray
    moment: np.ndarray
    theta_measured: np.ndarray | None = None
    q_measured: np.ndarray | None = None
    command: np.ndarray | None = None

    def columns(self):
        """{name: array} of the CSV columns: t, theta, q, moment, then the measured state and the
        command when the run has them."""
        out = {"t": self.t, "theta": self.theta, "q": self.q, "moment": self.moment}
        for name in ("theta_measured", "q_measured", "command"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        return out

    def write_csv(self, path):
        """Write the columns with full float precision (whole or not at all: ``base.outputs``)."""
        from ..base.outputs import replaced

        columns = self.columns()
        with replaced(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(list(columns))
            for row in zip(*columns.values()):
                w.writerow([repr(float(v)) for v in row])
