"""The sweep kernel with the flight-like models on against the ideal loop, same run: ``run_sweep``
(what ``pitch-sim sweep`` runs, every metric) of a Kp × Kd map and of a Monte Carlo over the
models' seed, for ``pd`` (ideal) and ``pd_noisy`` (sensor noise, bias and walk, quantization,
2 + 10 steps of delay, servo lag and rate limit, Dryden gusts: every model on).

    .venv/bin/python bench/sweep_flight.py [--repeat 3] [--out FILE]

Rates are traj-steps/s = members × steps / wall time, the best of ``--repeat`` runs; the ratio
is pd_noisy's rate over pd's in the same configuration (issue 19's target: ≥ 0.5).
"""

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from report import header, publish  # noqa: E402  (bench/report.py)

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from pitch_sim.base.resources import config_path  # noqa: E402
from pitch_sim.core import noise  # noqa: E402
from pitch_sim.core.scenario import Scenario  # noqa: E402
from pitch_sim.sweep import kernel, normals, space  # noqa: E402
from pitch_sim.sweep.run import run_sweep  # noqa: E402


def best(scenario, axes, samples, scheduler, repeat):
    rates = []
    for _ in range(repeat):
        start = time.perf_counter()
        result = run_sweep(scenario, axes, samples=samples, scheduler=scheduler, workers=2)
        wall = time.perf_counter() - start
        rates.append(result.traj_steps / wall)
    return max(rates), result.size


@njit(nogil=True)
def _vectorised(keys, steps, out, fa, ia, fb, ib):
    odd = np.empty_like(out)
    for m in range(steps // 2):
        normals.fill_pair(keys, m, out, odd, fa, ia, fb, ib)


@njit(nogil=True)
def _scalar(keys, steps, out):
    for n in range(steps):
        for r in range(keys.size):
            out[r] = normals.normal(keys[r], n)


def normal_costs(members=1024, steps=2000):
    """ns a normal: ``normals.fill_pair`` (vectorised, a pair at a time) and ``normals.normal``
    (libm, scalar), one core."""
    keys = np.array([noise.stream_key(seed, 1) for seed in range(members)], dtype=np.uint64)
    out, a, b = np.zeros(members), np.zeros(members), np.zeros(members)
    runs = {"vectorised": lambda k: _vectorised(keys, k, out, a, a.view(np.uint64), b, b.view(np.uint64)),
            "scalar": lambda k: _scalar(keys, k, out)}
    costs = {}
    for name, run in runs.items():
        run(2)
        start = time.perf_counter()
        run(steps)
        costs[name] = (time.perf_counter() - start) / (members * steps) * 1e9
    return costs


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    kernel.compile_now()
    cases = (("gain map Kp 0:20:100 × Kd 0.2:10:100", [space.parse_axis("kp", "0:20:100"),
                                                      space.parse_axis("kd", "0.2:10:100")], 1),
             ("Monte Carlo, 10,000 noise seeds", [space.parse_axis("seed", "0:9999:10000")], 1))
    costs = normal_costs()
    print(costs, flush=True)
    rows = []
    for label, axes, samples in cases:
        for scheduler, where in (("sync", "1 core"), ("threads", "2 threads")):
            ideal_rate, size = best(Scenario.from_yaml(config_path("pd")), axes, samples, scheduler, args.repeat)
            noisy_rate, _ = best(Scenario.from_yaml(config_path("pd_noisy")), axes, samples, scheduler, args.repeat)
            rows.append((label, where, size, ideal_rate, noisy_rate))
            print(rows[-1], flush=True)
    lines = header("Sweep kernel with the flight-like models on", __doc__,
                   f".venv/bin/python bench/sweep_flight.py --repeat {args.repeat}")
    lines += ["| sweep | where | members × 6000 steps | pd (ideal) [M traj-steps/s] | pd_noisy (every model) "
             "[M traj-steps/s] | ratio |", "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {label} | {where} | {size:,} | {a / 1e6:.1f} | {b / 1e6:.1f} | {b / a:.2f} |"
              for label, where, size, a, b in rows]
    lines += ["", "With the models off (pd) the seed axis changes nothing; pd's Monte Carlo row is the same loop "
                  "10,000 times. 2-core Zen 1 machine, nothing else running.", "",
              "pd_noisy draws five normals per member and step (θ and q noise, the bias walk, the two gust "
              "inputs). Vectorised across members (``sweep.normals.fill``: fdlibm's ln and cos "
              f"polynomials, {costs['vectorised']:.1f} ns a normal in this run, against {costs['scalar']:.1f} ns "
              "for libm's scalar ln and cos, 1,024 members × 2,000 steps), they still take about "
              f"{5 * costs['vectorised']:.0f} of the {1e9 / rows[0][4]:.0f} ns a member-step costs with every "
              f"model on (first row, one core), against {1e9 / rows[0][3]:.0f} ns for the ideal loop: the "
              "256-bit division and square root of Box–Muller run at half rate on Zen 1. "
              "Before the vectorised normals (commit 96768fd, same bench) the rows read 10.0, 19.2, 6.4 and "
              "12.0 M traj-steps/s (0.03–0.05×)."]
    publish(lines, args.out)


if __name__ == "__main__":
    main()
