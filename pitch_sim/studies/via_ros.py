"""``pitch-sim study --via-ros``: the damping and step-vs-PD scenarios through the real node loop.

Each scenario runs through plant (and pd_controller) processes in lockstep via
``runs.loop.run_loop`` with the recorder writing DIR/via_ros/<scenario>.mcap; the θ, q and step
metrics received live and those read back from the log are compared with the offline engine's. The last sample's moment is not
published by the node loop (it would act after the run), so both sides use moment[N] =
moment[N-1] for the effort metrics. Scenarios without a config file are written with
``Scenario.to_yaml()`` to a temporary folder.
"""

import math
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..base.resources import config_path
from ..core.scenario import Scenario
from ..response.evaluation import evaluate
from ..sim.engine import simulate_scenario
from ..sim.trajectory import Trajectory
from . import step_vs_pd
from .common import critical_damping

#: Metrics whose offline and node-loop values must agree to this (absolute, same units).
TOLERANCE = 1e-9
#: The multi-rate case: PD updated every this many plant steps (pitch/sample).
MULTIRATE_PERIOD = 10


def cases(tmp):
    """[(label, scenario file, Scenario)] of the damping set and the step-vs-PD comparison."""
    out = []
    for c in ("0.2", "0.5", "1", "1.5", "2", "4", "10"):
        path = config_path(f"step_c{c}")
        out.append((f"open-loop c = {c}", path, Scenario.from_yaml(path)))
    base = Scenario.from_yaml(config_path("step_c0.5"))
    crit = replace(base, plant=replace(base.plant, damping=critical_damping()), name="step_ccrit")
    path = Path(tmp) / "step_ccrit.yaml"
    path.write_text(crit.to_yaml())
    out.append(("open-loop c = c_crit", path, crit))
    for label, sc in step_vs_pd.scenarios()[1:]:
        if sc.name == "pd_track_ff":
            path = Path(tmp) / "pd_track_ff.yaml"
            path.write_text(sc.to_yaml())
        else:
            path = config_path(sc.name)
        out.append((label, path, sc))
    pd = Scenario.from_yaml(config_path("pd"))
    multirate = replace(pd, control_period=MULTIRATE_PERIOD, name=f"pd_m{MULTIRATE_PERIOD}")
    path = Path(tmp) / f"{multirate.name}.yaml"
    path.write_text(multirate.to_yaml())
    out.append((f"PD rejecting step, control_period {MULTIRATE_PERIOD}", path, multirate))
    return out


def _held_last(traj):
    moment = np.array(traj.moment, float)
    moment[-1] = moment[-2]
    return Trajectory(traj.t, traj.theta, traj.q, moment)


def _metric_differences(m_off, m_other):
    diffs = {}
    for key, a in m_off.items():
        b = m_other[key]
        if a is None or b is None or isinstance(a, str):
            diffs[key] = 0.0 if a == b else math.inf
        else:
            diffs[key] = abs(float(a) - float(b))
    return diffs


def compare_log(path, scenario, offline, m_off):
    """The recorded MCAP log of a run against the offline run: samples, max |Δθ|, metrics."""
    from ..analysis.recorded_run import load_run

    try:
        run = load_run(path, scenario=scenario)
    except Exception as exc:  # a broken log is reported, not fatal
        return {"path": Path(path).name, "error": str(exc), "equal": False}
    row = {"path": Path(path).name, "samples": int(run.t.size), "complete": bool(run.complete)}
    if run.t.size != offline.t.size:
        return {**row, "equal": False, "max_theta_difference": math.inf, "max_metric_difference": math.inf}
    m_log = evaluate(scenario, _held_last(run.trajectory()), theta_ref=run.theta_ref, recorded=True).as_dict()
    worst = max(_metric_differences(m_off, m_log).values())
    return {**row, "max_theta_difference": float(np.max(np.abs(run.theta - offline.theta))),
            "max_metric_difference": worst, "equal": bool(worst <= TOLERANCE)}


def compare_one(label, path, scenario, domain_id=None, record=None, composed=False):
    """Offline vs node-loop comparison of one scenario (and of its log when ``record``)."""
    from ..runs.loop import run_loop

    offline = simulate_scenario(scenario)
    result = run_loop(path, domain_id=domain_id, record=record, composed=composed)
    ros = result.trajectory
    row = {"scenario": str(path), "samples": int(ros.t.size), "expected_samples": int(offline.t.size),
           "complete": bool(result.complete), "returncodes": result.returncodes}
    if ros.t.size != offline.t.size:
        row.update(max_theta_difference=math.inf, max_q_difference=math.inf,
                   max_metric_difference=math.inf, equal=False, metrics_offline=None, metrics_ros=None)
        return row
    stamp_error = float(np.max(np.abs(ros.t - offline.t)))
    ros_traj = _held_last(Trajectory(offline.t, ros.theta, ros.q, ros.moment))
    m_off = evaluate(scenario, _held_last(offline)).as_dict()
    m_ros = evaluate(scenario, ros_traj).as_dict()
    diffs = _metric_differences(m_off, m_ros)
    worst = max(diffs.values())
    row.update(stamp_error=stamp_error,
               max_theta_difference=float(np.max(np.abs(ros.theta - offline.theta))),
               max_q_difference=float(np.max(np.abs(ros.q - offline.q))),
               max_moment_difference=float(np.max(np.abs(ros.moment[:-1] - offline.moment[:-1]))),
               max_metric_difference=worst, metric_differences=diffs, metrics_offline=m_off,
               metrics_ros=m_ros, equal=bool(worst <= TOLERANCE and stamp_error <= 1e-9))
    if record is not None:
        row["log"] = compare_log(record, scenario, offline, m_off)
    return row


def compare(out_dir, domain_id=None, progress=print, composed=False):
    """Run every case through the node loop (separate processes, or ``composed`` in one
    process); {"cases": {label: row}, "all_equal", "layout", ...}."""
    import importlib.util

    if importlib.util.find_spec("rclpy") is None:
        return {"error": "the node loop is not available (no module named 'rclpy')", "cases": {}, "all_equal": False}
    rows = {}
    log_dir = Path(out_dir) / "via_ros"
    log_dir.mkdir(parents=True, exist_ok=True)
    identification = None
    with tempfile.TemporaryDirectory() as tmp:
        for label, path, scenario in cases(tmp):
            record = log_dir / f"{scenario.name}.mcap"
            if record.exists():
                record.unlink()
            row = compare_one(label, path, scenario, domain_id=domain_id, record=record, composed=composed)
            rows[label] = row
            log = row.get("log", {})
            if progress:
                progress(f"  {label}: {row['samples']} samples, max |Δθ| = {row['max_theta_difference']:.3g} rad, "
                         f"max |Δmetric| = {row['max_metric_difference']:.3g} -> "
                         f"{'equal' if row['equal'] else 'DIFFERENT'}; log {log.get('samples', 0)} samples -> "
                         f"{'equal' if log.get('equal') else 'DIFFERENT'}")
            if scenario.name == "pd" and record.exists():
                identification = identify_recorded(record, scenario)
    return {"cases": rows, "all_equal": all(r["equal"] for r in rows.values()),
            "layout": "composed (one process)" if composed else "separate processes",
            "logs_equal": all(r.get("log", {}).get("equal", False) for r in rows.values()),
            "tolerance": TOLERANCE, "identification": identification}


#: Sensor noise added to the recorded PD log for the noisy identification [rad], [rad/s].
NOISE_THETA, NOISE_Q, NOISE_SEED = 1e-3, 2e-3, 5


def identify_recorded(path, scenario):
    """Identification on the recorded MCAP of the PD run, as recorded (the node loop has no
    sensor noise) and with seeded white noise (σ_θ = 1 mrad, σ_q = 2 mrad/s) added."""
    from ..analysis.identification import Series, identify
    from ..analysis.recorded_series import read_mcap

    truth = {"inertia": scenario.plant.inertia, "damping": scenario.plant.damping,
             "stiffness": scenario.plant.stiffness}
    out = {"log": f"{Path(path).parent.name}/{Path(path).name}", "noise": {"theta": NOISE_THETA, "q": NOISE_Q, "seed": NOISE_SEED}}
    try:
        series = read_mcap(path)
        rng = np.random.default_rng(NOISE_SEED)
        noisy = Series(series.t, series.theta + rng.normal(0, NOISE_THETA, series.t.size),
                       series.q + rng.normal(0, NOISE_Q, series.t.size), series.moment, series.source)
        for key, data in (("recorded", series), ("with_noise", noisy)):
            result = identify(data)
            out[key] = {"estimates": result.estimates, "standard_errors": result.standard_errors,
                        "relative_errors": {k: abs(result.estimates[k] - v) / v for k, v in truth.items()},
                        "fit": result.fit}
    except Exception as exc:  # report, do not abort the comparison
        out["error"] = str(exc)
    return out
