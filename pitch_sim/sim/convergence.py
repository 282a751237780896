"""RK4 convergence study (study §2.5): error at T against the closed form, vs Δt.

Validation case: u = 0, θ0 = 1, q0 = 0, I = 1, k = 2, c = 0.5. The global error of RK4
scales as Δt⁴, so the fitted log-log slope of error vs Δt should be ≈ 4.
"""

import numpy as np

from ..core.model import PitchPlant
from .engine import simulate

VALIDATION_PLANT = PitchPlant(inertia=1.0, damping=0.5, stiffness=2.0)
DEFAULT_DTS = (0.1, 0.05, 0.025, 0.0125, 0.00625)


def convergence_study(plant=VALIDATION_PLANT, theta0=1.0, q0=0.0, duration=6.0, dts=DEFAULT_DTS):
    """Return {"dt", "error_at_T", "max_error", "slope", "intercept"}; slope fitted on error_at_T.

    Each Δt must divide ``duration``. ``max_error`` is max |θ_RK4 − θ_exact| over all samples.
    """
    dts = np.asarray(dts, dtype=float)
    err_t, err_max = [], []
    for dt in dts:
        run = simulate(plant, None, None, theta0, q0, float(dt), duration)
        exact, _ = plant.free_response(run.t, theta0, q0)
        diff = np.abs(run.theta - exact)
        err_t.append(diff[-1])
        err_max.append(diff.max())
    err_t = np.asarray(err_t)
    slope, intercept = np.polyfit(np.log(dts), np.log(err_t), 1)
    return {"dt": dts, "error_at_T": err_t, "max_error": np.asarray(err_max),
            "slope": float(slope), "intercept": float(intercept)}
