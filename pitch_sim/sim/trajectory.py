"""A sampled run in the engine's convention: t_n [s], θ_n [rad], q_n [rad/s] and the moment
u_n [N·m] applied over [t_n, t_{n+1}) (``moment[N]``, at the final state, is never applied)."""

import csv
from dataclasses import dataclass

import numpy as np


@dataclass
class Trajectory:
    """Sampled run: t [s], theta [rad], q [rad/s], moment [N·m] (applied from t_n)."""

    t: np.ndarray
    theta: np.ndarray
    q: np.ndarray
    moment: np.ndarray

    def write_csv(self, path):
        """Write columns t,theta,q,moment with full float precision (whole or not at all:
        ``base.outputs``)."""
        from ..base.outputs import replaced

        with replaced(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t", "theta", "q", "moment"])
            for row in zip(self.t, self.theta, self.q, self.moment):
                w.writerow([repr(float(v)) for v in row])
