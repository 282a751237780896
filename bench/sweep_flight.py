"""The sweep kernel with the flight-like models on against the ideal loop, same run: ``run_sweep``
(what ``pitch-sim sweep`` runs, every metric) of a Kp × Kd map and of a Monte Carlo over the
models' seed, for ``pd`` (ideal) and ``pd_noisy`` (sensor noise, bias and walk, quantization,
2 + 10 steps of delay, servo lag and rate limit, Dryden gusts: every model on).

    .venv/bin/python bench/sweep_flight.py [--repeat 3] [--out FILE]

Rates are traj-steps/s = members × steps / wall time, the best of ``--repeat`` runs; the ratio
is pd_noisy's rate over pd's in the same configuration. Issue 19 asks for every model on at
≥ 0.5× "today's kernel rate", which it gives as ~53 M traj-steps/s per core beside 125 M for a
plain numpy loop on this machine (0.42× that loop); the same numpy loop (bench/sweep.py's
``numpy_exact_map``: the exact RK4 map and the saturated PD law, no metrics, 10,000 members)
runs here in the same run, so that kernel's rate is 0.42× the loop's.
"""

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from report import header, publish  # noqa: E402  (bench/report.py)
from sweep import numpy_exact_map  # noqa: E402  (bench/sweep.py)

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
def _vectorised(keys, steps, out, fa, ia, fb, ib, fc):
    odd = np.empty_like(out)
    for m in range(steps // 2):
        normals.fill_pair(keys, m, out, odd, fa, ia, fb, ib, fc)


@njit(nogil=True)
def _scalar(keys, steps, out):
    for n in range(steps):
        for r in range(keys.size):
            out[r] = normals.normal(keys[r], n)


#: The kernel of issue 19's filing against the numpy loop, as the issue measured them (53 / 125 M/s).
FILED_KERNEL = 53.0 / 125.0


def numpy_loop_rate(repeat, members=10_000, steps=6000):
    """traj-steps/s of the numpy loop (best of ``repeat``) over the gain map's Kp × Kd."""
    kp, kd = np.repeat(np.linspace(0.0, 20.0, 100), 100), np.tile(np.linspace(0.2, 10.0, 100), 100)
    args = (np.ones(members), np.full(members, 0.5), np.full(members, 2.0), kp, kd, np.full(members, 5.0))
    walls = []
    for _ in range(repeat):
        start = time.perf_counter()
        numpy_exact_map(*args)
        walls.append(time.perf_counter() - start)
    return members * steps / min(walls)


def normal_costs(members=1024, steps=2000):
    """ns a normal: ``normals.fill_pair`` (vectorised, a pair at a time) and ``normals.normal``
    (libm, scalar), one core."""
    keys = np.array([noise.stream_key(seed, 1) for seed in range(members)], dtype=np.uint64)
    out, a, b = np.zeros(members), np.zeros(members), np.zeros(members)
    runs = {"vectorised": lambda k: _vectorised(keys, k, out, a, a.view(np.uint64), b, b.view(np.uint64),
                                                  np.zeros(members)),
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
    loop = numpy_loop_rate(args.repeat)
    print("numpy loop", loop, flush=True)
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
    noisy_one_core = rows[0][4]
    lines += ["", "With the models off (pd) the seed axis changes nothing; pd's Monte Carlo row is the same loop "
                  "10,000 times. 2-core Zen 1 machine, nothing else running.", "",
              f"Against issue 19's \"today's kernel\": the numpy loop ran at {loop / 1e6:.1f} M traj-steps/s in this "
              f"run, so the kernel of the issue's filing ({FILED_KERNEL:.2f}× that loop) would run at "
              f"{FILED_KERNEL * loop / 1e6:.1f} M; every model on (first row, one core) runs at "
              f"{noisy_one_core / 1e6:.1f} M, **{noisy_one_core / (FILED_KERNEL * loop):.2f}×** it (target ≥ 0.5). "
              "Against the ideal loop of today's kernel, which has since become "
              f"{rows[0][3] / (FILED_KERNEL * loop):.1f}× faster than that, the ratio column above.", "",
              "pd_noisy draws five normals per member and step (θ and q noise, the bias walk, the two gust "
              "inputs), made a Box–Muller pair at a time and vectorised across members (``sweep.normals.fill_pair``: "
              f"fdlibm's ln, cos and sin polynomials, {costs['vectorised']:.1f} ns a normal in this run, against "
              f"{costs['scalar']:.1f} ns for libm's scalar ln and cos or sin, 1,024 members × 2,000 steps): about "
              f"{5 * costs['vectorised']:.0f} of the {1e9 / noisy_one_core:.0f} ns a member-step costs with every "
              f"model on (first row, one core), against {1e9 / rows[0][3]:.0f} ns for the ideal loop. "
              "Before the vectorised normals (commit 96768fd, same bench) the rows read 10.0, 19.2, 6.4 and "
              "12.0 M traj-steps/s (0.03–0.05×); with one normal per Box–Muller pair and model loops that "
              "branch per member (commit a136c76) 21.9, 38.1, 19.1 and 33.5 M (0.11–0.17×)."]
    publish(lines, args.out)


if __name__ == "__main__":
    main()
