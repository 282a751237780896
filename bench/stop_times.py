"""How long after a terminal's Ctrl-C is an executable gone? Each run starts COMMAND in its own
process group (as a terminal does), waits until its output holds the --ready text and then 1 s,
sends SIGINT to the whole group (what Ctrl-C does; ``ros2 launch`` forwards it to its nodes) and
times until the group leader has exited and no process of the group is left. Prints each run's
time, exit status and whether a traceback appeared, then the range. A stop time, not a
benchmark of speed: on a loaded box it grows with the load (say the load with the numbers).

    python bench/stop_times.py --ready "recording" [--runs 5] -- ros2 run pitch_sim recorder --ros-args -p output:=idle.mcap
    python bench/stop_times.py --ready "plant ready" -- ros2 run pitch_sim plant --ros-args --params-file .../pd.yaml
    python bench/stop_times.py --ready "starting:" -- ros2 launch pitch_sim pitch_sim.launch.py mode:=realtime stay_up:=true

Why: doc/nodes.md "How a run ends" (the measured stop times of the executables).
"""

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def group_alive(pgid):
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def one_run(command, ready, log, timeout=120.0):
    """(seconds from the group SIGINT until no process of the group is left, exit status, text)."""
    with open(log, "wb") as out:
        proc = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, process_group=0)
    start = time.monotonic()
    while ready not in log.read_text(errors="replace"):
        if proc.poll() is not None or time.monotonic() - start > timeout:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            raise SystemExit(f"stop_times: error: {command[0]} did not print {ready!r} "
                             f"(exit {proc.poll()}); its output: {log}")
        time.sleep(0.1)
    time.sleep(1.0)
    t0 = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    code = proc.wait(60)
    while group_alive(proc.pid):
        time.sleep(0.01)
    return time.monotonic() - t0, code, log.read_text(errors="replace")


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if "--" not in argv:
        raise SystemExit("usage: stop_times.py --ready TEXT [--runs N] -- COMMAND ...")
    cut = argv.index("--")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ready", required=True, help="text in the output after which Ctrl-C is sent (+1 s)")
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args(argv[:cut])
    command = argv[cut + 1:]
    folder = Path(tempfile.mkdtemp(prefix="stop_times_"))
    times = []
    for k in range(args.runs):
        seconds, code, text = one_run(command, args.ready, folder / f"run_{k}.log")
        times.append(seconds)
        print(f"run {k}: {seconds:.2f} s, exit {code}, traceback {'Traceback' in text}", flush=True)
    print(f"{' '.join(command[:4])} …: {min(times):.2f}–{max(times):.2f} s over {len(times)} runs "
          f"(load average {os.getloadavg()[0]:.1f}; outputs in {folder})")


if __name__ == "__main__":
    main()
