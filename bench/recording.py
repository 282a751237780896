"""Cost and effect of the plant's acknowledgement pacing (topics.AckPacer) on the by-hand loop:
plant + pd_controller (+ recorder, the doc/recorder.md recipe) as separate processes, lockstep,
the pd scenario. The baseline in the same run is the same processes with the pacer replaced by
a no-op (the behaviour before it existed). Reported: steps/s from the plant's own log stamps
("starting" → "finished"), the wait for acknowledgements before the plant exits ("finished" →
"acknowledged"), and the states the recorder wrote.

    .venv/bin/python bench/recording.py [--steps 20000] [--domain 11] [--write bench/results/recording.md]
"""

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
PLANT_WITHOUT_PACER = ("import sys\nfrom pitch_sim.nodes import topics\n"
                       "topics.AckPacer.published = lambda self: None\n"
                       "from pitch_sim.nodes.plant import main\nsys.exit(main())\n")
STAMP = re.compile(r"\[(\d+\.\d+)\] \[plant\]: (starting|finished|every subscriber acknowledged)")


def _environment(domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    env.setdefault("AMENT_PREFIX_PATH", sys.prefix)
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def run(steps, depth, pacer, record, domain, folder, stall=0.0):
    """One loop; ``stall`` s: the recorder is stopped (SIGSTOP) that long 1 s after the start.
    Returns (steps/s, exit wait [s], states written or None)."""
    env = _environment(domain)
    out = Path(folder) / f"run_{depth}_{pacer}_{record}.mcap"
    plant_cmd = ([sys.executable, "-m", "pitch_sim.nodes.plant"] if pacer else
                 [sys.executable, "-c", PLANT_WITHOUT_PACER])
    params = ["--params-file", str(ROOT / "config" / "pd.yaml"), "-p", f"duration:={steps / 1000.0}",
              "-p", f"qos_depth:={depth}", "-p", f"state_subscribers:={2 if record else 1}"]
    procs = []
    if record:
        procs.append(subprocess.Popen([sys.executable, "-m", "pitch_sim.nodes.recorder", "--ros-args",
                                       "-p", f"output:={out}"], env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.STDOUT))
    log = Path(folder) / "plant.log"
    with open(log, "wb") as fh:
        plant = subprocess.Popen([*plant_cmd, "--ros-args", *params], env=env, stdout=fh, stderr=subprocess.STDOUT)
        procs.append(subprocess.Popen([sys.executable, "-m", "pitch_sim.nodes.pd_controller", "--ros-args",
                                       "--params-file", str(ROOT / "config" / "pd.yaml"),
                                       "-p", f"qos_depth:={depth}"], env=env, stdout=subprocess.DEVNULL,
                                      stderr=subprocess.STDOUT))
        if stall:
            deadline = time.monotonic() + 60
            while "starting" not in log.read_text() and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(1.0)
            procs[0].send_signal(19)  # SIGSTOP
            time.sleep(stall)
            procs[0].send_signal(18)  # SIGCONT
        plant.wait(600)
    for p in procs:
        p.send_signal(2)
        p.wait(60)
    stamps = {kind: float(t) for t, kind in STAMP.findall(log.read_text())}
    rate = steps / (stamps["finished"] - stamps["starting"])
    wait = stamps.get("every subscriber acknowledged", stamps["finished"]) - stamps["finished"]
    written = None
    if record:
        from pitch_sim.logs.reader import read_log
        written = len(read_log(out).columns("pitch/state")["position"])
    return rate, wait, written


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20000)
    parser.add_argument("--small-steps", type=int, default=2000, help="steps of the depth-10 runs")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each case, interleaved; median reported")
    parser.add_argument("--domain", type=int, default=11)
    parser.add_argument("--write", default=None)
    args = parser.parse_args()
    cases = [(args.steps, 100000, False, False, 0.0), (args.steps, 100000, True, False, 0.0),
             (args.steps, 100000, False, True, 0.0), (args.steps, 100000, True, True, 0.0),
             (args.small_steps, 10, False, True, 0.0), (args.small_steps, 10, True, True, 0.0),
             (args.steps, 1000, False, True, 1.0), (args.steps, 1000, True, True, 1.0)]
    rows = []
    runs = {case: [] for case in cases}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(args.repeat):
            for case in cases:
                runs[case].append(run(*case[:4], args.domain, folder, stall=case[4]))
    median = {case: tuple(float(np.median([r[i] for r in rs])) for i in (0, 1)) for case, rs in runs.items()}
    base = {record: median[(args.steps, 100000, False, record, 0.0)][0] for record in (False, True)}
    for case, rs in runs.items():
        steps, depth, pacer, record, stall = case
        rate, wait = median[case]
        ratio = f"{rate / base[record]:.2f}×" if depth == 100000 else "—"
        record_text = f"yes, stopped {stall:g} s" if stall else ("yes" if record else "no")
        written = [r[2] for r in rs]
        rows.append(f"| {depth} | {'yes' if pacer else 'no (baseline)'} | {record_text} | {steps} | "
                    f"{rate:,.0f} ({min(r[0] for r in rs):,.0f}–{max(r[0] for r in rs):,.0f}) | {ratio} | "
                    f"{wait:.2f} | {'—' if written[0] is None else ', '.join(f'{w} of {steps + 1}' for w in written)} |")
    text = "\n".join([
        "# Acknowledgement pacing: cost and effect (lockstep, plant + pd_controller processes)", "",
        f"Command: `.venv/bin/python bench/recording.py --steps {args.steps} --small-steps {args.small_steps} "
        f"--repeat {args.repeat}`; "
        f"{time.strftime('%Y-%m-%d')}, this machine (2 cores, shared).", "",
        "| qos_depth | pacer | recorder | steps | steps/s, median (range) | vs baseline | exit wait [s], median | states in the log |",
        "|---|---|---|---|---|---|---|---|", *rows, "",
        "Baseline: the same processes with the plant's `AckPacer.published` a no-op (the plant never waits "
        "for acknowledgements; the controller's pacer is on in every row). \"stopped 1 s\": the recorder "
        "process is stopped (SIGSTOP) for 1 s, 1 s into the run, as a recorder that falls behind. Exit wait: "
        "from the plant's \"finished\" to \"every subscriber acknowledged\" (the plant then exits).", ""])
    print(text)
    if args.write:
        Path(args.write).write_text(text)


if __name__ == "__main__":
    main()
