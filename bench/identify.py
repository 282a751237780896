"""pitch-sim identify end to end (read the CSV, fit I, c, k, b and the start state, print the
table) on the pd scenario's trajectory with sensor-like noise, against the same command with
the fitted model simulated by the step-by-step recursion (what identification.simulate did
before core.linear_response), alternated in one process; and one simulation of the model alone.

    .venv/bin/python bench/identify.py [--seconds 6 60 600] [--repeat 3] [--write bench/results/identify.md]

Reported: median CPU seconds per command (after the imports), and the ratio to the baseline.
"""

import argparse
import contextlib
import io
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from report import header, publish, stamped  # noqa: E402

from pitch_sim.analysis import identification  # noqa: E402
from pitch_sim.cli import main as cli  # noqa: E402
from pitch_sim.core.integrator import rk4_map  # noqa: E402


def recursion_simulate(params, moment, n, dt):
    """The fitted model simulated step by step (the baseline)."""
    inertia, damping, stiffness, bias, theta0, q0 = params
    a = np.array([[0.0, 1.0], [-stiffness / inertia, -damping / inertia]])
    phi, gamma = rk4_map(a, np.array([0.0, 1.0 / inertia]), dt)
    p00, p01, p10, p11 = (float(v) for v in phi.ravel())
    g0, g1 = float(gamma[0]), float(gamma[1])
    u = (np.asarray(moment[:n - 1], float) + bias).tolist()
    th_out, q_out = [0.0] * n, [0.0] * n
    th, q = float(theta0), float(q0)
    th_out[0], q_out[0] = th, q
    for k in range(n - 1):
        th, q = p00 * th + p01 * q + g0 * u[k], p10 * th + p11 * q + g1 * u[k]
        th_out[k + 1], q_out[k + 1] = th, q
    return np.array(th_out), np.array(q_out)


def series_csv(folder, seconds):
    """A series.csv of the pd scenario for ``seconds``, with noise of 1 mrad and 5 mrad/s."""
    from pitch_sim.core.scenario import Scenario
    from pitch_sim.sim.engine import simulate_scenario
    from pitch_sim.base.resources import config_path
    from dataclasses import replace

    run = simulate_scenario(replace(Scenario.from_yaml(config_path("pd")), duration=float(seconds)))
    rng = np.random.default_rng(1)
    path = folder / f"pd_{seconds}s.csv"
    data = np.column_stack([run.t, run.theta + rng.normal(0, 1e-3, run.t.size),
                            run.q + rng.normal(0, 5e-3, run.t.size), run.moment])
    np.savetxt(path, data, delimiter=",", header="t,theta,q,moment", comments="", fmt="%.17g")
    return path, run.t.size


def cpu_of(path, simulate):
    """CPU seconds of ``pitch-sim identify`` of ``path`` with ``simulate`` as identification's."""
    identification.simulate = simulate
    start = time.process_time()
    with contextlib.redirect_stdout(io.StringIO()):
        assert cli(["identify", str(path)]) == 0
    return time.process_time() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, nargs="+", default=[6, 60, 600])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    product = identification.simulate
    command = stamped(f".venv/bin/python bench/identify.py --seconds {' '.join(map(str, args.seconds))} "
                      f"--repeat {args.repeat}")
    lines = header("pitch-sim identify (bench/identify.py)", __doc__, command)
    lines += ["| series | step-by-step recursion [CPU s] | as shipped [CPU s] | ratio | one simulation: recursion / blocked [ms] |",
              "|---|---|---|---|---|"]
    with tempfile.TemporaryDirectory() as tmp:
        for seconds in args.seconds:
            path, n = series_csv(Path(tmp), seconds)
            cpu_of(path, product)  # imports and caches warm
            cpu = {"baseline": [], "product": []}
            for _ in range(args.repeat):
                for case, simulate in (("baseline", recursion_simulate), ("product", product)):
                    cpu[case].append(cpu_of(path, simulate))
            identification.simulate = product
            moment = np.random.default_rng(2).normal(size=n)
            one = {}
            for case, simulate in (("baseline", recursion_simulate), ("product", product)):
                start = time.perf_counter()
                simulate((1.0, 0.5, 2.0, 0.0, 0.1, 0.0), moment, n, 0.001)
                one[case] = (time.perf_counter() - start) * 1e3
            b, p = statistics.median(cpu["baseline"]), statistics.median(cpu["product"])
            lines.append(f"| {n:,} samples ({seconds} s) | {b:.3f} | {p:.3f} | {p / b:.2f}× | "
                         f"{one['baseline']:.1f} / {one['product']:.1f} |")
    publish(lines, args.write)


if __name__ == "__main__":
    main()
