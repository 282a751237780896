"""How long a run's nodes take to find one another: the wall time of a short ``pitch-sim run``
with config/fastdds.xml as shipped (10 initial announcements 100 ms apart, then one a second) against the same
profile without its participant section (Fast DDS's 5 initial announcements, then one every
3 s), alternated in one run.

    .venv/bin/python bench/discovery.py [--repeat 8] [--domain 15] [--write FILE]

The path a user runs: ``pitch-sim run pd --no-record --duration 0.2`` (plant and pd_controller
processes, lockstep: 200 steps take 0.1 s, the rest is start-up, discovery and shutdown), its
wall time and CPU seconds (the run and its nodes). Reported: mean wall and CPU (a run either
waits for an announcement period or not, so the median hides the waits), and how many runs
took longer than the fastest by more than 2 s (a discovery that waited for the 3 s period).
"""

import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from report import arguments, header, publish, ros_environment, stamped

ROOT = Path(__file__).resolve().parent.parent
PROFILE = ROOT / "config" / "fastdds.xml"


def one_run(env, cwd, domain):
    """(wall s, CPU s) of one short run."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.monotonic()
    subprocess.run([sys.executable, "-m", "pitch_sim.cli", "run", "pd", "--no-record", "--no-plots", "--out",
                    str(Path(cwd) / "out"), "--domain", str(domain), "--duration", "0.2"],
                   env=env, cwd=cwd, check=True, stdout=subprocess.DEVNULL)
    wall = time.monotonic() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime


def main():
    args = arguments(__doc__, repeat=8, domain=15).parse_args()
    env = ros_environment()
    with tempfile.TemporaryDirectory() as tmp:
        default = Path(tmp) / "writer_only.xml"
        text, n = re.subn(r"\s*<participant .*?</participant>", "", PROFILE.read_text(), flags=re.S)
        assert n == 1, "config/fastdds.xml has no participant section"
        default.write_text(text)
        cases = {"Fast DDS's announcements": {**env, "PITCH_SIM_DDS_PROFILE": str(default)},
                 "config/fastdds.xml": {**env, "PITCH_SIM_DDS_PROFILE": str(PROFILE)}}
        got = {case: [] for case in cases}
        for _ in range(args.repeat):
            for case, case_env in cases.items():  # alternated: the box's speed drifts
                got[case].append(one_run(case_env, tmp, args.domain))
    fastest = min(w for runs in got.values() for w, _ in runs)
    base = statistics.mean(w for w, _ in got["Fast DDS's announcements"])
    lines = [f"{os.cpu_count()} cores, {args.repeat} alternated runs per case of `pitch-sim run pd --no-record "
             "--duration 0.2`:", "",
             "| profile | mean wall [s] | × baseline | mean CPU [s] | runs > fastest + 2 s |", "|---|---|---|---|---|"]
    for case, runs in got.items():
        wall = statistics.mean(w for w, _ in runs)
        lines.append(f"| {case} | {wall:.2f} | {wall / base:.2f}× | {statistics.mean(c for _, c in runs):.2f} | "
                     f"{sum(w > fastest + 2 for w, _ in runs)} of {len(runs)} |")
    lines += ["", "walls: " + "; ".join(f"{case}: " + ", ".join(f"{w:.2f}" for w, _ in runs) for case, runs in got.items())]
    command = stamped(f".venv/bin/python bench/discovery.py --repeat {args.repeat} --domain {args.domain}")
    publish(header("Discovery at the start of a run (bench/discovery.py)", __doc__, command) + lines, args.write)


if __name__ == "__main__":
    main()
