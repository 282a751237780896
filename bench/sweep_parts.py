"""What one member-step of the sweep kernel costs, part by part, with every flight-like model on
(``pd_noisy``) and without: ns per member and step of each compiled pass of ``sweep.kernel`` and
``sweep.flight_kernel`` on one chunk of 512 members, and of whole ``run_sweep`` runs with the models
switched off one family at a time. Issue 19 asks for every model on at ≥ 0.5× the kernel it was
filed against; this page says where the time goes.

    .venv/bin/python bench/sweep_parts.py [--members 10000] [--steps 4000] [--write FILE]

Each pass is called ``--steps`` times on the same chunk (its rows stay in cache, as in the
kernel, where time runs in the outer loop); CPU time of this process (``time.process_time``), so a
busy box changes little. The run_sweep rows are the Monte Carlo of bench/sweep_speed.py on one
core (Dask sync), best of 3; the filed kernel's row is best of 3 fresh processes.
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from report import header, publish, stamped  # noqa: E402  (bench/report.py)
from sweep_speed import filed_tree, kernel_cpu  # noqa: E402  (bench/sweep_speed.py)

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from pitch_sim.base.resources import config_path  # noqa: E402
from pitch_sim.core import noise  # noqa: E402
from pitch_sim.core.scenario import Scenario  # noqa: E402
from pitch_sim.sweep import flight_kernel as FK  # noqa: E402
from pitch_sim.sweep import kernel, normals, running, sample_pair, scheduler, space  # noqa: E402
from pitch_sim.sweep import run as sweep_run  # noqa: E402

MC = (("inertia", "normal:1:0.1"), ("damping", "uniform:0.3:0.7"), ("stiffness", "normal:2:0.2"), ("kp", "4"),
      ("kd", "1"), ("moment_limit", "0.9"))
#: run_sweep variants: pd_noisy with some models switched off (flag values), and pd (ideal).
VARIANTS = (("pd (ideal loop)", "pd", ()),
            ("pd (ideal loop), samples one at a time (sample_pair off)", "pd", (), False),
            ("pd_noisy, every model on", "pd_noisy", ()),
            ("pd_noisy without quantization", "pd_noisy", (("sensor.quantization", "0"),)),
            ("pd_noisy without gusts (2 normals fewer)", "pd_noisy", (("air.gust_intensity", "0"),)),
            ("pd_noisy without sensor noise and walk (3 normals fewer)", "pd_noisy",
             (("sensor.theta_noise", "0"), ("sensor.q_noise", "0"), ("sensor.q_bias_walk", "0"))),
            ("pd_noisy without any random stream (delays, lag, rate limit, bias, quantization left)", "pd_noisy",
             (("sensor.theta_noise", "0"), ("sensor.q_noise", "0"), ("sensor.q_bias_walk", "0"),
              ("air.gust_intensity", "0"))))
B = 512


@njit(nogil=True)
def _measure(fpar, m, fs, steps):
    for n in range(steps):
        FK.measure(fpar, n, m, fs)


@njit(nogil=True)
def _actuate(fpar, m, fs, steps):
    for n in range(steps):
        FK.actuate(fpar, n, m, fs)


@njit(nogil=True)
def _air(fpar, fs, steps):
    for n in range(steps):
        FK.air(fpar, n, fs)


@njit(nogil=True)
def _fill_normals(keys, fs, steps):
    for n in range(steps):
        FK.fill_normals(keys, n, fs)


@njit(nogil=True)
def _window(m, target, lim, steps):
    for n in range(steps):
        running.window_sample(m, running.Y_A, running.Y_B, target, float(n), 1e-3, 1e-3, 1e-3, 0.02)


@njit(nogil=True)
def _step_pd(par, m, steps):
    for n in range(steps):
        kernel._step_pd(par, m, 0.0, running.Y_A)


@njit(nogil=True)
def _pair(par, m, target, steps):
    w = np.full(3, 1e-3)
    for n in range(0, steps, 2):
        sample_pair.step_pair(par, m, target, float(n), w, w, 0.0, 0.0, 0.02, 0.1, 0.9, 0)


@njit(nogil=True)
def _uniform_bits(keys, ia, ib, steps):
    for n in range(steps):
        normals._uniform_bits(keys, np.uint64(n) * normals.GAMMA, ia, ib)


@njit(nogil=True)
def _box_muller(even, odd, fa, ia, fb, ib, fc, steps):
    for n in range(steps):
        normals.box_muller(even, odd, fa, ia, fb, ib, fc)


def passes(steps):
    """[(part, ns per member-step)] of the kernel's passes on one pd_noisy chunk."""
    scenario = Scenario.from_yaml(config_path("pd_noisy"))
    members, *_ = space.build([space.parse_axis("seed", f"0:{B - 1}:{B}")], sweep_run.base_values(scenario), 1, 1)
    index = np.arange(B)
    fpar, keys, sensor_ring, actuator_ring = FK.pack_flight(members, index, scenario.dt)
    fs = FK.new_state(fpar, keys, sensor_ring, actuator_ring)
    m = running.new_state(B, np.zeros(B), np.zeros(B))
    m[running.HELD, :B] = 0.3
    m[running.S, :B] = m[running.INV, :B] = m[running.SIZE, :B] = 1.0
    par = sweep_run.pack(members, index, True, np.zeros(B), np.zeros(B))
    target = np.zeros(B)
    one = np.array([noise.stream_key(seed, 1) for seed in range(B)], dtype=np.uint64)
    fa, fb, fc, even, odd = (np.full(B, 0.3) for _ in range(5))
    ia, ib = fa.view(np.uint64), fb.view(np.uint64)
    parts = (("normals of the 5 streams on (fill_normals: a Box–Muller pair per stream every 2nd step)",
              lambda k: _fill_normals(keys, fs, k)),
             ("  of one pair: the counter hash of one uniform (SplitMix64, 64-bit multiplies), ×2 a pair",
              lambda k: _uniform_bits(one, ia, ib, k)),
             ("  of one pair: Box–Muller's ln, cos, sin and √ (polynomials, 4 wide)",
              lambda k: _box_muller(even, odd, fa, ia, fb, ib, fc, k)),
             ("sensor: noise, bias and walk, quantization, delay ring (measure)", lambda k: _measure(fpar, m, fs, k)),
             ("air: Dryden filter and moment (air)", lambda k: _air(fpar, fs, k)),
             ("actuator: delay ring, lag, rate limit (actuate)", lambda k: _actuate(fpar, m, fs, k)),
             ("the PD law and the RK4 map (_step_pd, ideal loop)", lambda k: _step_pd(par, m, k)),
             ("the window's running metrics (window_sample)", lambda k: _window(m, target, par[11], k)),
             ("the last two rows for two samples in one pass (sample_pair.step_pair), per sample",
              lambda k: _pair(par, m, target, k)))
    rows = []
    for label, run in parts:
        run(2)
        start = time.process_time()
        run(steps)
        rows.append((label, (time.process_time() - start) / (steps * B) * 1e9))
        print(rows[-1], flush=True)
    return rows


_block_pairs = scheduler._block


def _block_single(par, grid_args):
    """scheduler._block with run_block's pairs=False: every sample its own passes."""
    return kernel.run_block(par[0], *grid_args, *par[1], False)


def whole(members):
    """[(variant, ns per member-step)] of run_sweep on one core."""
    axes = [space.parse_axis(n, t) for n, t in MC]
    rows = []
    for label, name, off, *pairs in VARIANTS:
        scenario = Scenario.from_yaml(config_path(name))
        extra = [space.parse_axis(n, t) for n, t in off]
        scheduler._block = _block_pairs if not pairs or pairs[0] else _block_single
        sweep_run.run_sweep(scenario, axes + extra, samples=200, seed=1, scheduler="sync")
        best = np.inf
        for _ in range(3):
            start = time.process_time()
            result = sweep_run.run_sweep(scenario, axes + extra, samples=members, seed=1, scheduler="sync")
            best = min(best, time.process_time() - start)
        rows.append((label, best / result.traj_steps * 1e9))
        print(rows[-1], flush=True)
    scheduler._block = _block_pairs
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=10_000)
    parser.add_argument("--steps", type=int, default=4000)
    parser.add_argument("--write", default=None)
    args = parser.parse_args()
    kernel.compile_now()
    part_rows = passes(args.steps)
    whole_rows = whole(args.members)
    lines = header("Sweep kernel, part by part", __doc__,
                   stamped(f".venv/bin/python bench/sweep_parts.py --members {args.members} --steps {args.steps}"))
    lines += ["| pass (one chunk of 512 pd_noisy members) | ns per member-step |", "| --- | ---: |"]
    lines += [f"| {label} | {ns:.2f} |" for label, ns in part_rows]
    lines += ["", f"| run_sweep, {args.members:,}-member Monte Carlo × 6000 steps, one core | ns per member-step "
                  "| traj-steps per CPU-s |", "| --- | ---: | ---: |"]
    lines += [f"| {label} | {ns:.1f} | {1e3 / ns:.1f} M |" for label, ns in whole_rows]
    ideal, single, noisy = whole_rows[0][1], whole_rows[1][1], whole_rows[2][1]
    with tempfile.TemporaryDirectory() as folder:  # (best of 3: one fresh process each)
        tree = filed_tree(Path(folder))
        filed = min(cpu / steps * 1e9 for cpu, steps in (kernel_cpu(tree, "pd") for _ in range(3)))
    lines += ["", f"The kernel issue 19 was filed against (22e7f31, pd, 20,000 members, one core, this run): {filed:.1f} ns a "
                  f"member-step. Issue 19's ≥ 0.5× of it is every model on within {2 * filed:.1f} ns; it takes "
                  f"{noisy:.1f} ns ({filed / noisy:.2f}×), against {ideal:.1f} ns for today's ideal loop. The five normals "
                  f"alone take {part_rows[0][1]:.1f} ns and the models without any random stream "
                  f"{whole_rows[-1][1]:.1f} ns. The ideal loop's samples two at a time (sample_pair) take "
                  f"{ideal / single:.2f}× the time of one at a time."]
    publish(lines, args.write)


if __name__ == "__main__":
    main()
