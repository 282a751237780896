"""Soak: real time at 1 kHz for an hour across two hosts with a lossy link, recorded.

    sudo .venv/bin/python bench/soak.py [--duration 3600] [--loss 1%] [--delay 1ms]
        [--warmup 300] [--domain 65] [--out out/soak] [--write bench/results/soak.md]

Hosts are network namespaces on one bridge (pitch_sim.netlab): the plant on one, the
pd_controller and the recorder on the other, the plant's link through the user-space relay
(``--delay`` each way, ``--loss`` per frame each way, seeded). The plant runs the pd scenario
in real time (``mode: realtime``, keep-last depth 10000: 10 s of backlog for a repair burst).
Every ``--sample`` s the resident set size (VmRSS) and CPU time of each process are read from
/proc. At the end the recorder's log is read back. Targets: 0 states lost in the log (every
step n = 0..N present, stamps exactly n·Δt), drift ≤ 1 ms (the publication lateness of the
states against t_0 + n·Δt, median of the last minute minus median of the first: the schedule's
trend, not one late wakeup), RSS growth of each process ≤ 5 % from the end of the warm-up to
the end. Needs root.
"""

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from pitch_sim.base.resources import config_path  # noqa: E402
from pitch_sim.logs.reader import read_log  # noqa: E402
from pitch_sim.netlab import hosts  # noqa: E402
from pitch_sim.netlab.relay import parse_fraction, parse_seconds  # noqa: E402
from pitch_sim.nodes.plant_diagnostics import plant_values  # noqa: E402
from pitch_sim.runs.plan import node_command, recorder_params, ros_environment  # noqa: E402
from pitch_sim.runs.processes import stop_process  # noqa: E402

TICKS = os.sysconf("SC_CLK_TCK")


def process_sample(pid):
    """(VmRSS [kB], CPU time [s]) of one process, None when it is gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    rss = [int(line.split()[1]) for line in status.splitlines() if line.startswith("VmRSS:")]
    if not rss:
        return None  # (a zombie: it has ended, its memory is gone)
    return rss[0], (int(fields[11]) + int(fields[12])) / TICKS


def log_figures(path, dt, n_steps):
    """What the recorder's log says: states, gaps, drift and the plant's last diagnostics."""
    log = read_log(path)
    c = log.columns("pitch/state")
    stamps = c["sec"].astype(np.int64) * 1_000_000_000 + c["nanosec"]
    expected = np.rint(np.arange(n_steps + 1) * dt * 1e9).astype(np.int64)
    present = np.isin(expected, stamps)
    drift, last = [], {}
    for _, _, msg in log.decoded("/diagnostics"):
        values = plant_values(msg)
        if values is not None:
            if values.get("mode") in ("realtime", "finished"):
                drift.append(float(values["sim_minus_wall"]))
            last = values
    # Publish time of state n against the schedule t_0 + n·Δt (t_0: state 0's publish time).
    n = np.rint(stamps / (dt * 1e9)).astype(np.int64)
    late_ms = ((c["publish_time"].astype(np.int64) - int(c["publish_time"][0])) - n * int(round(dt * 1e9))) / 1e6
    minute = min(int(round(60 / dt)), late_ms.size // 2)
    return {"states": int(stamps.size), "expected": n_steps + 1, "missing": int((~present).sum()),
            "drift_ms": float(np.median(late_ms[-minute:]) - np.median(late_ms[:minute])),
            "late_p50_ms": float(np.percentile(late_ms, 50)), "late_p99_ms": float(np.percentile(late_ms, 99)),
            "late_max_ms": float(late_ms.max()),
            "duplicates": int(stamps.size - np.unique(stamps).size),
            "in_order": bool(np.all(np.diff(stamps) > 0)), "complete_file": log.complete,
            "drift_max_abs_ms": 1e3 * max((abs(d) for d in drift), default=float("nan")),
            "drift_end_ms": 1e3 * drift[-1] if drift else float("nan"), "diagnostics": last,
            "moments": int(log.columns("pitch/moment").get("data", np.empty(0)).size)}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3600.0, help="simulated = wall seconds")
    parser.add_argument("--loss", type=parse_fraction, default=0.01)
    parser.add_argument("--delay", type=parse_seconds, default=0.001)
    parser.add_argument("--warmup", type=float, default=300.0, help="seconds before the RSS reference")
    parser.add_argument("--sample", type=float, default=10.0, help="seconds between /proc samples")
    parser.add_argument("--domain", type=int, default=65)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default="out/soak", help="folder for the log and process outputs")
    parser.add_argument("--write", default=None, help="write the result (markdown) to this file")
    args = parser.parse_args()
    reason = hosts.unavailable()
    if reason:
        print(f"bench/soak.py: error: {reason}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    record = out / f"soak_{time.strftime('%Y%m%d_%H%M%S')}.mcap"
    scenario = config_path("pd")
    dt = 0.001
    n_steps = int(round(args.duration / dt))
    env = ros_environment(args.domain, "subnet", str(ROOT / "config" / "fastdds.xml"))
    load_start, started = os.getloadavg(), time.strftime("%Y-%m-%d %H:%M:%S")
    samples = []  # (elapsed, {name: (rss kB, cpu s)})
    procs = {}
    with hosts.Lab(prefix=f"sk{os.getpid() % 10000}") as lab:
        plant_host = lab.add_host("plant", delay=args.delay, loss=args.loss, seed=args.seed, impaired=True)
        control_host = lab.add_host("control")

        def start(name, host, argv):
            procs[name] = subprocess.Popen(host.command(argv), env=env, stdout=open(out / f"{name}.log", "wb"),
                                           stderr=subprocess.STDOUT)
        start("pd_controller", control_host, node_command("pd_controller", scenario))
        start("recorder", control_host, node_command(
            "recorder", scenario, recorder_params(record, scenario)))
        start("plant", plant_host, node_command("plant", scenario, {
            "mode": "realtime", "duration": args.duration, "state_subscribers": 2, "qos_depth": 10000}))
        pids = {**{name: p.pid for name, p in procs.items()}, "relay": plant_host.link.process.pid}
        t0 = time.monotonic()
        try:
            deadline = t0 + args.duration + 180
            while time.monotonic() < deadline:
                samples.append((time.monotonic() - t0, {**{n: process_sample(pid) for n, pid in pids.items()},
                                                        "load": (os.getloadavg()[0], 0.0)}))
                if "finished at" in (out / "plant.log").read_text(errors="replace"):
                    break  # (the plant exits once its subscribers acknowledged the last state)
                if any(p.poll() is not None for p in procs.values()):
                    raise RuntimeError(f"a process ended early: {[(n, p.returncode) for n, p in procs.items()]}")
                time.sleep(args.sample)
            time.sleep(3.0)  # the recorder takes the tail
            link = plant_host.link.stats()
        finally:
            codes = {name: stop_process(procs[name], timeout=60)
                     for name in ("recorder", "pd_controller", "plant") if name in procs}
    load_end = os.getloadavg()
    figures = log_figures(record, dt, n_steps)
    report = result_text(args, record, figures, samples, link, codes, load_start, load_end, started)
    print(report)
    if args.write:
        Path(args.write).write_text(report)
    return 0


def growth(samples, name, warmup):
    """(RSS at the end of the warm-up, at the end, max after warm-up [kB], growth [%])."""
    series = [(t, s[name][0]) for t, s in samples if s.get(name)]
    after = [rss for t, rss in series if t >= warmup]
    if not after:
        return None
    base, end = after[0], after[-1]
    return base, end, max(after), 100.0 * (end - base) / base


def result_text(args, record, f, samples, link, codes, load_start, load_end, started):
    d = f["diagnostics"]
    command = (f"sudo .venv/bin/python bench/soak.py --duration {args.duration:g} --loss {args.loss:g} "
               f"--delay {args.delay:g} --warmup {args.warmup:g} --domain {args.domain} --seed {args.seed} "
               f"--out {args.out}" + (f" --write {args.write}" if args.write else ""))
    lines = [f"Command: `{command}` (started {started}; load average at start "
             f"{tuple(round(x, 2) for x in load_start)}, at end {tuple(round(x, 2) for x in load_end)})", "",
             f"Log `{record}`: {f['states']} states of {f['expected']} expected, missing {f['missing']}, "
             f"duplicates {f['duplicates']}, stamps in order {f['in_order']}, file complete {f['complete_file']}; "
             f"{f['moments']} commands.", "",
             "| measure | value | target |", "|---|---|---|",
             f"| states lost in the log | {f['missing']} | 0 |",
             f"| drift: median lateness of the state publications, last minute − first minute | "
             f"{f['drift_ms']:+.3f} ms | ≤ 1 ms |",
             f"| lateness of a state publication vs t_0 + n·Δt: p50 / p99 / max | {f['late_p50_ms']:.3f} / "
             f"{f['late_p99_ms']:.3f} / {f['late_max_ms']:.1f} ms | — |",
             f"| plant's sim − wall after its catch-up, max \\|·\\| at the 1 Hz diagnostics / at the end | "
             f"{f['drift_max_abs_ms']:.3f} / {f['drift_end_ms']:.3f} ms | — |"]
    for name in ("plant", "pd_controller", "recorder", "relay"):
        g = growth(samples, name, args.warmup)
        if g:
            lines.append(f"| RSS {name}: after warm-up → end (max) | {g[0] / 1024:.1f} → {g[1] / 1024:.1f} MiB "
                         f"({g[2] / 1024:.1f}), {g[3]:+.2f} % | ≤ 5 % |")
    lines.append(f"| plant: overruns (late steps) | {d.get('overruns')} ({d.get('late_steps')}) | — |")
    lines.append(f"| plant: command timeouts | {d.get('command_timeouts')} | — |")
    lines.append(f"| plant: steps without a new command / commands late / lost | "
                 f"{d.get('steps_without_command')} / {d.get('commands_late')} / {d.get('commands_lost')} | — |")
    lines.append(f"| plant: latency p50 / p99 | {float(d.get('latency_p50', 'nan')) * 1e3:.2f} / "
                 f"{float(d.get('latency_p99', 'nan')) * 1e3:.2f} ms | — |")
    for direction, label in (("a>b", "plant → network"), ("b>a", "network → plant")):
        counts = link[direction]
        lines.append(f"| relay {label}: frames forwarded / dropped | {counts['forwarded']} / {counts['dropped']} "
                     f"({100 * counts['dropped'] / max(1, counts['received']):.2f} %) | — |")
    cpu = {}  # each process's CPU time at its last live sample
    for _, s in samples:
        cpu.update({n: v[1] for n, v in s.items() if v and n != "load"})
    lines.append(f"| CPU time (s) | " + ", ".join(f"{n} {v:.0f}" for n, v in cpu.items()) + " | — |")
    lines.append(f"| exit codes | " + ", ".join(f"{n}={c}" for n, c in codes.items()) + " | 0 |")
    loads = [s["load"][0] for _, s in samples]
    lines.append(f"| machine load (1-min average) during the run: mean / max | "
                 f"{sum(loads) / len(loads):.2f} / {max(loads):.2f} (2 cores) | — |")
    lines += ["", "RSS every 5 minutes [MiB]:", "",
              "| t [s] | " + " | ".join(("plant", "pd_controller", "recorder", "relay")) + " |",
              "|---:|---:|---:|---:|---:|"]
    next_t = 0.0
    for t, s in samples:
        if t >= next_t:
            lines.append(f"| {t:.0f} | " + " | ".join(
                f"{s[n][0] / 1024:.1f}" if s.get(n) else "—" for n in ("plant", "pd_controller", "recorder", "relay"))
                + " |")
            next_t += 300.0
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
