"""Offline engine throughput against scipy's solve_ivp, measured in the same run.

    python bench/engine.py [--write bench/results/engine.md]

Single trajectory: the study's step case (I = 1, c = 0.5, k = 2, U0 = 1 N·m at 2 s,
Δt = 1 ms) over 1000 s (10⁶ RK4 steps), open loop and with the PD controller in the loop;
baselines: solve_ivp (RK45, rtol 1e-10, atol 1e-12, output on the same grid) and a classical
k1..k4 RK4 written with numpy arrays. Batch: ``BatchStepper`` over N plants; baselines:
solve_ivp on the 2N-state system and the classical numpy RK4 over arrays. Error columns
are max |θ − θ_exact| against the closed form.
"""

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from pitch_sim.core.control import PDController  # noqa: E402
from pitch_sim.core.inputs import Step  # noqa: E402
from pitch_sim.core.integrator import BatchStepper, rk4_step  # noqa: E402
from pitch_sim.core.model import PitchPlant  # noqa: E402
from pitch_sim.sim.engine import simulate  # noqa: E402

PLANT = PitchPlant(1.0, 0.5, 2.0)
DT = 1e-3


def timed(fn, repeat=3):
    """Best wall time of ``repeat`` calls and the last result."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def single(duration):
    """Our RK4 over ``duration`` and over the study's 6 s window, vs solve_ivp on 6 s."""
    rows = []
    n = int(round(duration / DT))
    sec, _ = timed(lambda: simulate(PLANT, Step(2.0, 1.0), None, dt=DT, duration=duration))
    rows.append((f"pitch_sim simulate, open loop, {duration:g} s", n / sec, float("nan")))
    sec_pd, _ = timed(lambda: simulate(PLANT, Step(2.0, 1.0), PDController(4.0, 1.0), dt=DT, duration=duration))
    rows.append((f"pitch_sim simulate, PD in the loop, {duration:g} s", n / sec_pd, float("nan")))

    window = 6.0
    m = int(round(window / DT))
    t = np.arange(m + 1) * DT
    exact = PLANT.step_response(t, 1.0, 2.0)[0]
    sec6, run = timed(lambda: simulate(PLANT, Step(2.0, 1.0), None, dt=DT, duration=window), repeat=20)
    rows.append(("pitch_sim simulate, study window 6 s", m / sec6, np.max(np.abs(run.theta - exact))))

    def rhs(tt, x):
        return [x[1], (float(tt >= 2.0) - PLANT.damping * x[1] - PLANT.stiffness * x[0]) / PLANT.inertia]

    sec_ivp, sol = timed(lambda: solve_ivp(rhs, (0, window), [0.0, 0.0], method="RK45", t_eval=t,
                                           rtol=1e-10, atol=1e-12), repeat=5)
    rows.append((f"scipy solve_ivp RK45 (rtol 1e-10), 6 s, same grid ({sol.nfev} f-evals)",
                 m / sec_ivp, np.max(np.abs(sol.y[0] - exact))))

    f = lambda tt, x, u: PLANT.derivative(x, u)  # noqa: E731

    def classical():
        x = np.zeros(2)
        for k in range(m):
            x = rk4_step(f, k * DT, x, 1.0 if k * DT >= 2.0 else 0.0, DT)
        return x

    sec_rk4, _ = timed(classical, repeat=1)
    rows.append(("classical k1..k4 RK4, numpy per step, 6 s", m / sec_rk4, float("nan")))
    return rows, n / sec, m / sec6 / (m / sec_ivp)


def batch(members, steps):
    c = np.linspace(0.1, 6.0, members)
    rows = []
    stepper = BatchStepper(1.0, c, 2.0, DT)

    def ours():
        th, q = np.zeros(members), np.zeros(members)
        for _ in range(steps):
            stepper.step(th, q, 1.0)
        return th

    sec, th = timed(ours)
    exact = np.array([PitchPlant(1.0, ci, 2.0).step_response(steps * DT, 1.0)[0] for ci in c])
    rows.append((f"BatchStepper, {members} plants", members * steps / sec, np.max(np.abs(th - exact))))

    def classical():
        th, q = np.zeros(members), np.zeros(members)
        for _ in range(steps):
            def f(a, b):
                return b, (1.0 - c * b - 2.0 * a)
            k1 = f(th, q)
            k2 = f(th + DT / 2 * k1[0], q + DT / 2 * k1[1])
            k3 = f(th + DT / 2 * k2[0], q + DT / 2 * k2[1])
            k4 = f(th + DT * k3[0], q + DT * k3[1])
            th = th + DT / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            q = q + DT / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        return th

    sec_naive, th_naive = timed(classical, repeat=1)
    rows.append(("classical k1..k4 RK4 over numpy arrays", members * steps / sec_naive,
                 np.max(np.abs(th_naive - exact))))
    small = min(members, 2000)

    def rhs(tt, x):
        a, b = x[:small], x[small:]
        return np.concatenate([b, 1.0 - c[:small] * b - 2.0 * a])

    sec_ivp, sol = timed(lambda: solve_ivp(rhs, (0, steps * DT), np.zeros(2 * small), method="RK45",
                                           t_eval=np.arange(steps + 1) * DT, rtol=1e-10, atol=1e-12),
                         repeat=1)
    rows.append((f"scipy solve_ivp RK45 on {small} plants (2N states)", small * steps / sec_ivp,
                 np.max(np.abs(sol.y[:small, -1] - exact[:small]))))
    return rows, members * steps / sec, small * steps / sec_ivp


def table(rows, unit):
    lines = [f"| case | {unit} | max error [rad] |", "|---|---:|---:|"]
    for name, rate, err in rows:
        lines.append(f"| {name} | {rate:,.0f} | {'—' if np.isnan(err) else f'{err:.2e}'} |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=1000.0, help="single-trajectory sim time [s]")
    ap.add_argument("--members", type=int, default=8192, help="batch size")
    ap.add_argument("--steps", type=int, default=2000, help="batch steps")
    ap.add_argument("--write", help="write a markdown result file")
    args = ap.parse_args()
    rows1, ours1, ratio1 = single(args.duration)
    rows2, ours2, ivp2 = batch(args.members, args.steps)
    text = "\n".join([
        "# Engine benchmark", "",
        f"Command: `python bench/engine.py{' --duration %g' % args.duration if args.duration != 1000 else ''}"
        f"{' --members %d' % args.members if args.members != 8192 else ''}"
        f"{' --steps %d' % args.steps if args.steps != 2000 else ''} --write bench/results/engine.md`  ",
        f"Machine: {platform.machine()}, {platform.python_implementation()} {platform.python_version()}, "
        f"numpy {np.__version__}, 2 cores.", "",
        "## Single trajectory (Δt = 1 ms)", "",
        table(rows1, "RK4 steps/s"), "",
        "Rates are output samples on the 1 ms grid per second of wall time.", "",
        f"Ratio ours / solve_ivp on the study window: **{ratio1:.1f}×** (target ≥ 1 M steps/s: "
        f"{'met' if ours1 >= 1e6 else 'NOT met'}, {ours1 / 1e6:.2f} M).", "",
        f"## Batch ({args.members} plants × {args.steps} steps)", "",
        table(rows2, "traj-steps/s"), "",
        f"Ratio ours / solve_ivp: **{ours2 / ivp2:.0f}×** (target ≥ 150 M traj-steps/s: "
        f"{'met' if ours2 >= 150e6 else 'NOT met'}, {ours2 / 1e6:.0f} M).", "",
    ])
    print(text)
    if args.write:
        Path(args.write).write_text(text)


if __name__ == "__main__":
    main()
