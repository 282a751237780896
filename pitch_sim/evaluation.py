"""Step metrics of a scenario's run: where the step is and what the target is.

The step is the input profile's start time when there is an input, else t = 0 (a θ_ref
step from the initial state). With a controller the target is θ_ref, so the steady-state
error and the error integrals are against the reference; open loop they are against y_final.
Control effort is the moment the controller commanded (total moment minus the input
profile); open loop it is the input profile itself.
"""

from .inputs import Zero, step_time
from .metrics import step_metrics


def scenario_step(scenario):
    """(t_step [s], reference [rad] or None) for a scenario."""
    t_step = 0.0 if isinstance(scenario.inputs, Zero) else step_time(scenario.inputs)
    reference = scenario.controller.theta_ref if scenario.controller is not None else None
    return t_step, reference


def evaluate(scenario, trajectory, **options):
    """StepMetrics of θ(t) for ``trajectory`` run under ``scenario``."""
    t_step, reference = scenario_step(scenario)
    effort = trajectory.moment
    if scenario.controller is not None:
        effort = effort - scenario.inputs(trajectory.t)
    return step_metrics(trajectory.t, trajectory.theta, t_step, u=effort,
                        reference=reference, **options)
