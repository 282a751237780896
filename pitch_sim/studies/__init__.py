"""The study reproductions (``pitch-sim study``): one module per study, run in this order.

Each module has NAME, TITLE and ``run(out_dir, quick=False, progress=None) -> StudyResult``;
``report`` writes report.md and metrics.json from the results. ROS-free: may import ``base``,
``core``, ``response``, ``sim``, ``logs``, ``analysis`` and ``sweep``; ``via_ros`` (``study
--via-ros``) also ``runs``, which brings rclpy in only when it runs the loop.
"""

import importlib

#: Study name -> module name, in report order.
STUDIES = {
    "convergence": "convergence",
    "timestep": "timestep",
    "damping": "damping",
    "phase": "phase",
    "step-vs-pd": "step_vs_pd",
    "gains": "gains",
    "regimes": "regimes",
    "control-rate": "control_rate",
    "scenarios": "scenarios",
    "delay": "delay",
    "noise": "noise",
}


def study_module(name):
    """The module of study ``name`` (a key of STUDIES)."""
    from ..base.validation import ParameterError

    if name not in STUDIES:
        raise ParameterError("study", name, f"must be one of {', '.join(STUDIES)}")
    return importlib.import_module(f"{__name__}.{STUDIES[name]}")
