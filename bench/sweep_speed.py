"""`pitch-sim sweep` end to end against a plain numpy loop, and the kernel with every flight-like
model on against the kernel issue 19 was filed against, same run: issue 19's speed clauses.

The baseline is the loop issue 19 names: numpy stepping the exact RK4 map (``BatchStepper``) of
the saturated PD loop for 20,000 members, no metrics, one thread. Against it: the command a user
types, ``pitch-sim sweep`` of the 100,000-member robustness Monte Carlo (scenario ``pd``, Kp = 4,
Kd = 1, moment limit 0.9 N·m, I ~ N(1, 0.1), c ~ U(0.3, 0.7), k ~ N(2, 0.2), 6,000 steps, every
metric, members.csv/Parquet and summary written) as a separate process — with its default two
threads, with ``--workers 1``, and with its figures — and ``run_sweep`` in this process on one
core (Dask ``sync``: the kernel and its bookkeeping without process start-up).

Kernel rows (CPU time of ``run_sweep`` on one core, measured inside a fresh process, 20,000
members of the same Monte Carlo): today's kernel on ``pd`` (ideal) and on ``pd_noisy`` (every
flight-like model on: sensor noise, bias and walk, quantization, delays, servo lag and rate
limit, Dryden gusts), and the kernel as it was when issue 19 was filed (commit 22e7f31, the
parent of the issue's first commit, unpacked from git into a temporary folder) on ``pd``.
Issue 19 asks for every model on at ≥ 0.5× that kernel.

    .venv/bin/python bench/sweep_speed.py [--rounds 3] [--write bench/results/sweep_speed.md]

Rates are traj-steps per second = members × steps / time. Each row is timed ``--rounds``
times, the rows alternating, and the best round is kept; the last column of each table is the
ratio within each round (a row against the baseline timed seconds before it), median and range
over the rounds: on a box whose speed drifts, a best time of one row and the best of another
may come from different minutes, the per-round ratios do not. Two clocks: wall time (what the user
waits; on a shared box it includes other processes' turns) and CPU time (user + system of the
process and its threads; what the work costs, the same whatever else runs). Ratios are against
the numpy loop on the same clock in the same run.
"""

import argparse
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pitch_sim.base.resources import config_path  # noqa: E402
from pitch_sim.core.integrator import BatchStepper  # noqa: E402
from pitch_sim.core.scenario import Scenario  # noqa: E402
from pitch_sim.sweep import space  # noqa: E402
from pitch_sim.sweep.run import run_sweep  # noqa: E402

STEPS, DT = 6000, 0.001
MC = (("inertia", "normal:1:0.1"), ("damping", "uniform:0.3:0.7"), ("stiffness", "normal:2:0.2"), ("kp", "4"),
      ("kd", "1"), ("moment_limit", "0.9"))
MEMBERS = 100_000


def numpy_loop(members=20_000):
    """Issue 19's baseline: the exact RK4 map and the saturated PD law in numpy, no metrics."""
    rng = np.random.default_rng(1)
    stepper = BatchStepper(rng.normal(1, 0.1, members), rng.uniform(0.3, 0.7, members), rng.normal(2, 0.2, members), DT)
    th, q, u, tmp = np.zeros(members), np.zeros(members), np.empty(members), np.empty(members)
    for n in range(STEPS):
        np.multiply(4.0, th, out=u)
        np.multiply(1.0, q, out=tmp)
        u += tmp
        np.negative(u, out=u)
        np.clip(u, -0.9, 0.9, out=u)
        u += 1.0 if n * DT >= 2.0 - 1e-9 else 0.0
        stepper.step(th, q, u)
    return members * STEPS


def in_process(scenario):
    axes = [space.parse_axis(name, text) for name, text in MC]
    return run_sweep(scenario, axes, samples=MEMBERS, seed=1, scheduler="sync").traj_steps


FILED = "22e7f31"     # the tree issue 19 was filed against
KERNEL_RUN = """
import sys, time
from pitch_sim.base.resources import config_path
from pitch_sim.core.scenario import Scenario
from pitch_sim.sweep import space
from pitch_sim.sweep.run import run_sweep
scenario = Scenario.from_yaml(config_path(sys.argv[1]))
axes = [space.parse_axis(n, t) for n, t in %r]
run_sweep(scenario, axes, samples=200, seed=1, scheduler="sync")          # compile or load the cache
start = time.process_time()
result = run_sweep(scenario, axes, samples=int(sys.argv[2]), seed=1, scheduler="sync")
print(time.process_time() - start, result.size * round(scenario.duration / scenario.dt))
""" % (MC,)


def kernel_cpu(tree, scenario, members=20_000):
    """(CPU s, traj-steps) of run_sweep on one core in a fresh process importing ``tree``."""
    out = subprocess.run([sys.executable, "-c", KERNEL_RUN, scenario, str(members)], check=True, capture_output=True,
                         text=True, cwd=tree, env=dict(os.environ, PYTHONPATH=str(tree))).stdout.split()
    return float(out[0]), int(out[1])


def filed_tree(folder):
    """The package as it was when issue 19 was filed, from git, in ``folder``."""
    archive = subprocess.run(["git", "archive", FILED, "pitch_sim", "config"], check=True, capture_output=True,
                             cwd=ROOT).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder


def cli(*extra):
    """``pitch-sim sweep`` of the Monte Carlo as its own process; returns traj-steps."""
    def run():
        flags = [f"--{name.replace('_', '-')}={text}" for name, text in MC]
        with tempfile.TemporaryDirectory() as out:
            subprocess.run([sys.executable, "-m", "pitch_sim.cli", "sweep", "pd", *flags, "--samples", str(MEMBERS),
                            "--seed", "1", "--out", out, *extra], check=True, stdout=subprocess.DEVNULL, cwd=ROOT)
        return MEMBERS * STEPS
    return run


def clocks(fn):
    """(wall s, CPU s of this process and its finished children, result) of one call."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    out = fn()
    wall = time.perf_counter() - start
    own2, kids2 = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = sum(getattr(b, f) - getattr(a, f) for a, b in ((own, own2), (kids, kids2)) for f in ("ru_utime", "ru_stime"))
    return wall, cpu, out


def _spread(rates, base):
    """'median (min–max)' of the per-round ratios rates[i] / base[i]."""
    ratios = np.asarray(rates) / np.asarray(base)
    return f"{np.median(ratios):.2f} ({ratios.min():.2f}–{ratios.max():.2f})"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--write", type=Path, default=None)
    args = parser.parse_args()
    pd = Scenario.from_yaml(config_path("pd"))
    rows = {"numpy loop, exact map + saturated PD, 20,000 members, no metrics, 1 thread": numpy_loop,
            "run_sweep in process, 1 core (Dask sync), every metric": lambda: in_process(pd),
            "pitch-sim sweep (own process, default 2 threads), every metric, --no-plots": cli("--no-plots"),
            "pitch-sim sweep --workers 1, --no-plots": cli("--workers", "1", "--no-plots"),
            "pitch-sim sweep (default 2 threads) with its figures": cli()}
    cli("--no-plots", "--samples", "10")()          # compile/load the kernel's cache once
    in_process(pd)
    scratch = tempfile.TemporaryDirectory()
    filed = filed_tree(Path(scratch.name))
    kernels = {"today's kernel, pd (ideal)": (ROOT, "pd"),
               "today's kernel, pd_noisy (every flight-like model on)": (ROOT, "pd_noisy"),
               f"the kernel issue 19 was filed against ({FILED}), pd": (filed, "pd")}
    kernel_cpu(filed, "pd", 200)                     # its first run compiles its kernel
    best = {name: (np.inf, np.inf, 0) for name in rows}
    kernel_best = {name: (np.inf, 0) for name in kernels}
    rates = {name: [] for name in rows}           # (wall rate) of each round
    kernel_rates = {name: [] for name in kernels}  # (CPU rate) of each round
    load_before = os.getloadavg()[0]
    for _ in range(args.rounds):
        for name, fn in rows.items():
            wall, cpu, steps = clocks(fn)
            best[name] = (min(best[name][0], wall), min(best[name][1], cpu), steps)
            rates[name].append(steps / wall)
        for name, (tree, scenario) in kernels.items():
            cpu, steps = kernel_cpu(tree, scenario)
            kernel_best[name] = (min(kernel_best[name][0], cpu), steps)
            kernel_rates[name].append(steps / cpu)
    load_after = os.getloadavg()[0]
    scratch.cleanup()
    base_name = next(iter(rows))
    base_wall = best[base_name][2] / best[base_name][0]
    base_cpu = best[base_name][2] / best[base_name][1]
    lines = ["# pitch-sim sweep against the numpy loop (issue 19)", "", __doc__.split("\n\n")[0].replace("\n", " "), "",
             f"    .venv/bin/python bench/sweep_speed.py --rounds {args.rounds} --write bench/results/sweep_speed.md "
             f"({time.strftime('%Y-%m-%d %H:%M')} UTC)", "",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores, CPython {platform.python_version()}, numpy "
             f"{np.__version__}; best of {args.rounds} alternated rounds; load average {load_before:.2f} before, "
             f"{load_after:.2f} after.", "",
             "| what | wall [s] | traj-steps/s (wall) | × numpy | CPU [s] | traj-steps per CPU-s | × numpy "
             "| × numpy (wall) within each round: median (range) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, (wall, cpu, steps) in best.items():
        lines.append(f"| {name} | {wall:.2f} | {steps / wall / 1e6:.1f} M | {steps / wall / base_wall:.2f} | "
                     f"{cpu:.2f} | {steps / cpu / 1e6:.1f} M | {steps / cpu / base_cpu:.2f} | "
                     f"{_spread(rates[name], rates[base_name])} |")
    lines += ["", "| kernel, run_sweep on one core, 20,000 members × 6000 steps | CPU [s] | traj-steps per CPU-s | "
              "× numpy | × the filed kernel | × the filed kernel within each round: median (range) |",
              "|---|---:|---:|---:|---:|---:|"]
    filed_name = list(kernels)[-1]
    filed_rate = kernel_best[filed_name][1] / kernel_best[filed_name][0]
    for name, (cpu, steps) in kernel_best.items():
        lines.append(f"| {name} | {cpu:.2f} | {steps / cpu / 1e6:.1f} M | {steps / cpu / base_cpu:.2f} | "
                     f"{steps / cpu / filed_rate:.2f} | {_spread(kernel_rates[name], kernel_rates[filed_name])} |")
    lines.append("")
    text = "\n".join(lines)
    print(text)
    if args.write:
        args.write.write_text(text + "\n")


if __name__ == "__main__":
    main()
