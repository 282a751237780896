"""Lyapunov prediction against Monte Carlo: how many independent members (seeds) of a stationary
noisy run until the measured θ standard deviation agrees with the discrete Lyapunov prediction
(``core.delayed_loop``) to 1 %, for the gyro noise alone and for every noise of pd_noisy.

    .venv/bin/python bench/noise_mc.py [--members 400] [--member-duration 50] [--out FILE]

Each member is the scenario run through the plant's own step (``engine.simulate_flight``) with
its own seed, from t = 20 s of its ``--member-duration`` + 20 s; the pooled estimate after k
members is the root of the mean of their variances (members are independent, so its standard
error is the spread of the member variances over √k). Printed: the relative error after 1, 10,
100, … members, the first k from which it stays within 1 %, and the standard error there.
"""

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from report import header, publish  # noqa: E402  (bench/report.py)


def main():
    from pitch_sim.core.delayed_loop import FlightLoop
    from pitch_sim.sim.engine import simulate_scenario
    from pitch_sim.studies.noise import noisy_scenario

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=400)
    parser.add_argument("--member-duration", type=float, default=50.0)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    lines = header("Lyapunov prediction against Monte Carlo members", __doc__,
                   f".venv/bin/python bench/noise_mc.py --members {args.members} --member-duration {args.member_duration:g}")
    lines += ["| noises | predicted σ_θ [rad] | error after 1 / 10 / 100 / all members | members until within 1 % "
             "(and stays) | standard error there | seconds per member |", "| --- | --- | --- | --- | --- | --- |"]
    for label, only in (("gyro noise only (σ_q = 1.07e-2 rad/s)", ("seed", "sensor.q_noise")),
                        ("every noise of pd_noisy", None)):
        base = noisy_scenario(args.member_duration + 20.0, only=only)
        predicted = math.sqrt(FlightLoop.of_scenario(base).stationary_covariance()["theta"])
        variances = []
        start = time.perf_counter()
        for seed in range(args.members):
            base.flight["seed"] = seed + 1000
            traj = simulate_scenario(base)
            th = traj.theta[traj.t >= 20.0]
            variances.append(float(np.mean(th ** 2)))  # (zero mean in the model: no input, no bias)
        seconds = (time.perf_counter() - start) / args.members
        v = np.array(variances)
        pooled = np.sqrt(np.cumsum(v) / np.arange(1, v.size + 1))
        error = pooled / predicted - 1.0
        inside = np.abs(error) <= 0.01
        first = next((k for k in range(v.size) if inside[k:].all()), None)
        se = (float(v[:first + 1].std(ddof=1) / math.sqrt(first + 1) / (2 * v[:first + 1].mean()))
              if first is not None and first > 0 else math.nan)
        shown = " / ".join(f"{error[k - 1]:+.2%}" for k in (1, 10, 100, v.size) if k <= v.size)
        lines.append(f"| {label} | {predicted:.5g} | {shown} | {first + 1 if first is not None else 'not within'} | "
                     f"{se:.2%} | {seconds:.2f} |")
        print(lines[-1], flush=True)
    lines += ["", f"Members of {args.member_duration:g} s after a 20 s transient, Δt = 1 ms; the bias and its walk are "
                  "left out (no stationary covariance), quantization counted as white noise δ²/12 in the prediction."]
    publish(lines, args.out)


if __name__ == "__main__":
    main()
