"""pitch-sim sweep throughput, end to end with metrics, against numpy baselines in the same run.

    python bench/sweep.py [--write bench/results/sweep.md]

Case 1, the gain map: scenario ``pd`` (I = 1, c = 0.5, k = 2, U0 = 1 N·m at 2 s, 6 s at
Δt = 1 ms = 6000 steps), Kp 0:20:100 × Kd 0:10:100, moment limit 2 N·m, every metric.
Case 2, robustness Monte Carlo: the same loop (Kp = 4, Kd = 1, moment limit 0.9 N·m, which
binds) over 100,000 draws of I ~ N(1, 0.1), c ~ U(0.3, 0.7), k ~ N(2, 0.2).

Rows: ``run_sweep`` (what ``pitch-sim sweep`` runs: members, final values, kernel, results)
on one core (Dask ``sync``), on 2 threads, and on a ``dask.distributed`` LocalCluster of 2
worker processes; today's ``engine.sweep`` with metrics (the old gains-study path, no
saturation); a classical k1..k4 numpy RK4 of the saturated loop without metrics; and the
best numpy stepping (the exact RK4 map of ``BatchStepper`` with the saturated PD law, no
metrics), which bounds what a numpy implementation could reach. Baselines of case 2 run
on the first 10,000 members (the rate is per trajectory-step). Rates are traj-steps/s =
members × steps / wall time: the best of 5 runs for run_sweep, one run for each baseline.
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from engine import timed  # noqa: E402  (bench/engine.py: best wall time of repeated calls)

from pitch_sim.base.resources import config_path  # noqa: E402
from pitch_sim.core.inputs import Step  # noqa: E402
from pitch_sim.core.integrator import BatchStepper  # noqa: E402
from pitch_sim.core.scenario import Scenario  # noqa: E402
from pitch_sim.sim.engine import sweep as engine_sweep  # noqa: E402
from pitch_sim.sweep import space  # noqa: E402
from pitch_sim.sweep.run import run_sweep  # noqa: E402

STEPS = 6000
DT = 0.001


def classical_rk4(inertia, damping, stiffness, kp, kd, limit):
    """k1..k4 RK4 of the saturated PD loop over arrays, u held per step (no metrics)."""
    th = np.zeros_like(inertia)
    q = np.zeros_like(inertia)
    for n in range(STEPS):
        u = np.clip(-kp * th - kd * q, -limit, limit) + (1.0 if n * DT >= 2.0 - 1e-9 else 0.0)

        def f(a, b):
            return b, (u - damping * b - stiffness * a) / inertia
        k1 = f(th, q)
        k2 = f(th + DT / 2 * k1[0], q + DT / 2 * k1[1])
        k3 = f(th + DT / 2 * k2[0], q + DT / 2 * k2[1])
        k4 = f(th + DT * k3[0], q + DT * k3[1])
        th = th + DT / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        q = q + DT / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return th


def numpy_exact_map(inertia, damping, stiffness, kp, kd, limit):
    """BatchStepper (exact RK4 map) with the saturated PD law in numpy, no metrics."""
    stepper = BatchStepper(inertia, damping, stiffness, DT)
    th = np.zeros_like(inertia)
    q = np.zeros_like(inertia)
    u = np.empty_like(th)
    tmp = np.empty_like(th)
    for n in range(STEPS):
        np.multiply(kp, th, out=u)
        np.multiply(kd, q, out=tmp)
        u += tmp
        np.negative(u, out=u)
        np.clip(u, -limit, limit, out=u)
        u += 1.0 if n * DT >= 2.0 - 1e-9 else 0.0
        stepper.step(th, q, u)
    return th


def case(label, scenario, axes, samples, seed, baseline_members, cluster, rows):
    """Time one case every way; rows get (label, way, traj-steps/s, seconds, members)."""
    def ours(**kw):
        return run_sweep(scenario, axes, samples=samples, seed=seed, **kw)

    sec, result = timed(lambda: ours(scheduler="sync"), repeat=5)
    total = result.size * STEPS
    rows.append((label, "run_sweep, 1 core (Dask sync)", total / sec, sec, result.size))
    one_core = total / sec
    sec, _ = timed(lambda: ours(scheduler="threads", workers=2), repeat=5)
    rows.append((label, "run_sweep, 2 threads (Dask threads)", total / sec, sec, result.size))
    sec, remote = timed(lambda: ours(scheduler=cluster.scheduler_address), repeat=5)
    rows.append((label, "run_sweep, LocalCluster 2 worker processes", total / sec, sec, result.size))
    same = all(np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
               for a, b in ((result.results[k], remote.results[k]) for k in result.results))
    m = {k: v[:baseline_members] for k, v in result.members.items()}
    n = m["kp"].size
    sec, _ = timed(lambda: engine_sweep(inertia=m["inertia"], damping=m["damping"], stiffness=m["stiffness"],
                                        kp=m["kp"], kd=m["kd"], inputs=Step(2.0, 1.0), dt=DT, duration=6.0,
                                        final_value="theory"), repeat=1)
    rows.append((label, f"engine.sweep with metrics (today's path, no saturation), {n} members", n * STEPS / sec, sec, n))
    args = (m["inertia"], m["damping"], m["stiffness"], m["kp"], m["kd"], m["moment_limit"])
    sec, _ = timed(lambda: classical_rk4(*args), repeat=1)
    rows.append((label, f"classical numpy k1..k4 RK4, saturated, no metrics, {n} members", n * STEPS / sec, sec, n))
    sec, _ = timed(lambda: numpy_exact_map(*args), repeat=1)
    rows.append((label, f"numpy exact map + saturated law, no metrics, {n} members", n * STEPS / sec, sec, n))
    return one_core, same


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mc-members", type=int, default=100_000)
    ap.add_argument("--write", help="write a markdown result file")
    args = ap.parse_args()
    from distributed import LocalCluster

    pd = Scenario.from_yaml(config_path("pd"))
    assert pd.duration / pd.dt == STEPS
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    startup = time.perf_counter() - t0
    rows = []
    try:
        grid_axes = [space.parse_axis("kp", "0:20:100"), space.parse_axis("kd", "0:10:100"),
                     space.parse_axis("moment_limit", "2")]
        run_sweep(pd, grid_axes[:1], scheduler=cluster.scheduler_address)   # warm the workers' kernels
        grid_rate, grid_same = case("gain map 100 × 100 × 6000", pd, grid_axes, 1, 0, 10_000, cluster, rows)
        mc_axes = [space.parse_axis(n, t) for n, t in (("inertia", "normal:1:0.1"), ("damping", "uniform:0.3:0.7"),
                                                        ("stiffness", "normal:2:0.2"), ("kp", "4"), ("kd", "1"),
                                                        ("moment_limit", "0.9"))]
        mc_rate, mc_same = case(f"Monte Carlo {args.mc_members:,} × 6000, saturated", pd, mc_axes,
                                args.mc_members, 1, 10_000, cluster, rows)
    finally:
        cluster.close()
    load_after = os.getloadavg()
    lines = ["| case | way | traj-steps/s | wall [s] | members |", "|---|---|---:|---:|---:|"]
    for label, way, rate, sec, members in rows:
        lines.append(f"| {label} | {way} | {rate / 1e6:,.1f} M | {sec:.3f} | {members:,} |")
    grid = [r for r in rows if r[0].startswith("gain")]
    text = "\n".join([
        "# Sweep benchmark", "",
        "Command: `python bench/sweep.py --write bench/results/sweep.md`  ",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores (shared), {platform.python_implementation()} "
        f"{platform.python_version()}, numpy {np.__version__}; load average before {load_before[0]:.2f}, "
        f"after {load_after[0]:.2f} (1 min).  ",
        f"LocalCluster start-up (2 worker processes, not in the rates): {startup:.1f} s.", "",
        "\n".join(lines), "",
        f"Gain map end to end on one core: **{grid_rate / 1e6:.0f} M traj-steps/s** "
        f"(target ≥ 150 M: {'met' if grid_rate >= 150e6 else 'NOT met'}), "
        f"{grid_rate / grid[3][2]:.1f}× today's engine.sweep, {grid_rate / grid[4][2]:.1f}× the classical numpy RK4 "
        f"(which computes no metrics), {grid_rate / grid[5][2]:.1f}× the best numpy stepping (no metrics).  ",
        f"Monte Carlo end to end on one core: **{mc_rate / 1e6:.0f} M traj-steps/s**.  ",
        f"Scaling on 2 cores (threads / 1 core): gain map {grid[1][2] / grid[0][2]:.2f}×, Monte Carlo "
        f"{rows[7][2] / rows[6][2]:.2f}×; LocalCluster results identical to in-process: "
        f"{'yes' if grid_same and mc_same else 'NO'}.", "",
    ])
    print(text)
    if args.write:
        Path(args.write).write_text(text)


if __name__ == "__main__":
    main()
