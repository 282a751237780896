"""Fuzz campaign over every input kind but the log's bytes (bench/fuzz.py has those): command-line
flags of ``simulate`` (the flight-like models' included), ``sweep``'s grammar (axes, samples,
seeds, specs), scenario YAML (mutated shipped files), identify's CSV and output paths. Each case
is a ``pitch-sim`` command run in a worker process under a 2 GiB RLIMIT_AS; it must exit 0, or
exit 2 with one line (argparse: its usage line plus one error line). A traceback, another exit
code, more lines or no answer within --timeout s is a failure and is listed.

    .venv/bin/python bench/fuzz_inputs.py [--cases 5000] [--seed 1] [--timeout 60] [--out FILE]
"""

import argparse
import json
import random
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
MEMORY_LIMIT = 2 << 30
HOSTILE = ["0", "-0", "-1", "1e-9", "1e-300", "1e308", "-1e308", "nan", "inf", "-inf", "abc", "", " ", "1,2",
           "0x10", "1_000", "010", "1:30", "true", "2.5", "3", "100", "1e6", "9" * 30, "-", "e", "1e", "--", "☃"]
SIMULATE_FLAGS = None  # filled from pitch_sim.commands.simulate.OVERRIDES
SWEEP_FLAGS = ["--kp", "--kd", "--ki", "--inertia", "--damping", "--stiffness", "--dt", "--theta-ref",
               "--moment-limit", "--input-magnitude", "--theta0", "--q0", "--samples", "--seed", "--spec"]
FORMS = ["0:1:3", "1:2:1", "1:2:0", "2:1:4", "0:20:5", "1,2,3", "1,,2", ",", "normal:1:0.1", "normal:1:-1",
         "uniform:0:1", "uniform:2:1", "lognormal:1:1", "normal:1", "normal:nan:1", "0:1:1e9", "0:1:2.5"]
SPECS = ["overshoot<=5", "settling<=2", "overshoot<=5,settling<=2", "a<=1", ",", "overshoot<", "<=5",
         "overshoot<=nan", "overshoot>=0", "iae<=1e308", "overshoot<=5,overshoot<=4", "rise<=-1"]
YAML_TOKENS = ["1.0", "-1.0", "0", "nan", ".nan", ".inf", "-.inf", '"0.001"', "'x'", "010", "1:30", "1_000",
               "true", "null", "~", "[]", "{}", "[1, 2]", "!!python/object:os.system", "&a 1", "*a", "1e400",
               "0x1F", "step", "chirp", "-5", "1e-12", "2", "|\n  x", "? x"]


def worker(limit):
    """Run each JSON argv line of stdin as ``pitch-sim`` in this process; answer one JSON line."""
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    sys.path.insert(0, str(ROOT / "test"))
    from fuzz_worker import run_cli
    from pitch_sim.cli import main as cli

    def main(argv):
        try:
            return cli(argv)
        except SystemExit as exc:  # argparse's refusal
            return exc.code
    for line in sys.stdin:
        argv = json.loads(line)
        start = time.perf_counter()
        answer = run_cli(main, argv)
        print(json.dumps({"answer": answer, "seconds": time.perf_counter() - start}), flush=True)


class Worker:
    def __init__(self, timeout):
        self.timeout, self.proc = timeout, None

    def ask(self, argv):
        """(code, stdout, stderr, seconds), or None on a hang (the worker is restarted)."""
        import selectors
        if self.proc is None:
            self.proc = subprocess.Popen([sys.executable, __file__, "--worker", str(MEMORY_LIMIT)], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=ROOT)
        self.proc.stdin.write(json.dumps([str(a) for a in argv]) + "\n")
        self.proc.stdin.flush()
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        if not sel.select(self.timeout):
            self.stop()
            return None
        line = self.proc.stdout.readline()
        if not line:
            self.stop()
            return ["died", "", "the worker process died (killed by the memory limit?)"], 0.0
        data = json.loads(line)
        return data["answer"], data["seconds"]

    def stop(self):
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None


def simulate_case(rng, box):
    argv = ["simulate", rng.choice(["pd", "pd_noisy", "validation", "step_c0.5"]), "--no-plots", "--out", box / "o",
            "--duration", rng.choice(["0.5", "1", "0.25", "nan", "-1", "0", "1e6", "abc"])]
    for flag in rng.sample(SIMULATE_FLAGS, rng.randint(1, 4)):
        if flag == "--duration":
            continue
        value = (rng.choice(HOSTILE) if rng.random() < 0.4 else
                 rng.choice([f"{rng.uniform(0, 5):.3g}", str(rng.randint(0, 40)), f"{rng.uniform(-5, 5):.3g}"]))
        if flag == "--dt" and value in ("1e-9", "1e-300"):
            value = "1e-5"  # valid and legal but a 50,000-step-per-second CSV: cost, not a finding
        argv += [flag, value]
    return argv


def sweep_case(rng, box):
    argv = ["sweep", rng.choice(["pd", "step_c0.5", "pd_noisy"]), "--duration", "3", "--no-plots", "--out",
            box / "o", "--scheduler", "sync"]
    for flag in rng.sample(SWEEP_FLAGS, rng.randint(1, 3)):
        hostile = rng.random() < 0.3
        pool = (SPECS if flag == "--spec" else HOSTILE if hostile else ["3", "1", "17"]
                if flag in ("--samples", "--seed") else HOSTILE if hostile else FORMS)
        value = rng.choice(pool)
        if flag == "--samples" and value in ("1e6", "9" * 30, "100"):
            value = rng.choice(["5", "1e12", "0"])
        argv += [flag, value]
    return argv


def yaml_case(rng, box):
    lines = (ROOT / "config" / rng.choice(["pd.yaml", "pd_noisy.yaml", "step_c0.5.yaml"])).read_text().splitlines()
    for _ in range(rng.randint(1, 3)):
        i = rng.randrange(len(lines))
        action = rng.choice(["value", "value", "duplicate", "delete", "indent", "bytes", "key"])
        if action == "value" and ":" in lines[i]:
            head = lines[i].split(":", 1)[0]
            lines[i] = f"{head}: {rng.choice(YAML_TOKENS)}"
        elif action == "duplicate":
            lines.insert(i, lines[i])
        elif action == "delete":
            del lines[i]
        elif action == "indent":
            lines[i] = " " * rng.randint(0, 7) + lines[i].lstrip()
        elif action == "bytes":
            lines[i] = lines[i][:rng.randint(0, len(lines[i]))] + "".join(chr(rng.randint(0, 0x2FF)) for _ in range(3))
        else:
            lines.insert(i, f"    {rng.choice(['sensor.q_noise', 'seed', 'dnamping', 'ros__parameters', 'input'])}: "
                            f"{rng.choice(YAML_TOKENS)}")
    path = box / "scenario.yaml"
    path.write_text("\n".join(lines) + "\n", errors="surrogateescape")
    return ["simulate", path, "--no-plots", "--duration", "0.5", "--out", box / "o"]


def plant_series(rng):
    """Rows t,θ,q,u of a real response: random I, c, k under a random square-wave moment."""
    from pitch_sim.core.integrator import Stepper
    from pitch_sim.core.model import PitchPlant
    step = Stepper(PitchPlant(rng.uniform(0.2, 5), rng.uniform(0, 3), rng.uniform(0.5, 10)), 0.01).step
    theta, q, rows = 0.0, 0.0, []
    for k in range(rng.choice([50, 300, 1000])):
        u = rng.choice([-1.0, 1.0]) if k % 50 == 0 or not rows else rows[-1][3]
        rows.append((k * 0.01, theta, q, u))
        theta, q = step(theta, q, u)
    return "t,theta,q,moment\n" + "\n".join(",".join(repr(v) for v in r) for r in rows) + "\n"


def csv_case(rng, box):
    if rng.random() < 0.3:
        path = box / "series.csv"
        path.write_text(plant_series(rng))
        return ["identify", path]
    header = rng.choice(["t,theta,q,moment", "t,theta,q,moment,theta_ref", "t,theta,q", "theta,t,q,moment",
                         "t,theta,q,moment,t", ""])
    rows = []
    t = 0.0
    clean = rng.random() < 0.5  # a well-formed series with random numbers, else damaged cells and times
    width = max(len(header.split(",")) - 1, 1) if header else 3
    for _ in range(rng.choice([0, 1, 2, 5, 50, 300, 300])):
        t += 0.01 if clean else rng.choice([0.01, 0.01, 0.01, 0.0, -0.01, 1e-12])
        cells = [f"{rng.gauss(0, 1):.6g}" if clean else rng.choice([f"{rng.gauss(0, 1):.6g}", f"{rng.gauss(0, 1):.6g}",
                                                                   "nan", "1e308", "", "x", "-0"])
                 for _ in range(width if clean else rng.choice([width, width, width - 1, width + 1]))]
        rows.append(",".join([f"{t:.6g}"] + cells))
    path = box / "series.csv"
    path.write_text(header + "\n" + "\n".join(rows) + "\n")
    return ["identify", path, "--no-bias"] if rng.random() < 0.3 else ["identify", path]


def output_case(rng, box):
    (box / "file").write_text("x")
    (box / "folder").mkdir(exist_ok=True)
    link = box / "link"
    if not link.exists():
        link.symlink_to(box / "file")
    target = rng.choice([box / "file", box / "folder", box / "file" / "under", box / "new" / "deep" / "er", link,
                         box / ("a" * 300), box / "..", box / "x.csv", Path("/proc/1/nope"), Path("/dev/null"),
                         Path("/nonexistent/x"), box / "ünï"])
    if rng.random() < 0.5:
        return ["simulate", "validation", "--duration", "0.1", "--no-plots", "--out", target]
    csv = box / "ok.csv"
    csv.write_text("t,theta,q,moment\n" + "\n".join(f"{k * 0.01},{0.1 * k % 1},{(k % 7) - 3},{(k % 5) - 2}"
                                                    for k in range(200)) + "\n")
    return ["identify", csv, rng.choice(["--json", "--plot"]), target]


KINDS = {"simulate flags": simulate_case, "sweep grammar": sweep_case, "scenario YAML": yaml_case,
         "identify CSV": csv_case, "output paths": output_case}
WEIGHTS = {"simulate flags": 3, "sweep grammar": 1, "scenario YAML": 3, "identify CSV": 2, "output paths": 1}


def judge(answer):
    code, _, err = answer
    lines = [line for line in err.strip().splitlines() if line]
    if code == 0:
        return "accepted"
    if code == 2 and "Traceback" not in err and (len(lines) == 1 or (lines[0].startswith("usage:") and
                                                                      lines[-1].count("error:") == 1)):
        return "refused"
    return "failure"


def main():
    global SIMULATE_FLAGS
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--timeout", type=float, default=60.0)
    parser.add_argument("--out", default=None)
    parser.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker(args.worker)
    from pitch_sim.commands.simulate import OVERRIDES
    SIMULATE_FLAGS = ["--" + f.replace("_", "-") for f in OVERRIDES]
    rng = random.Random(args.seed)
    names = list(KINDS)
    weights = [WEIGHTS[n] for n in names]
    counts, failures, slowest = Counter(), [], (0.0, None)
    w = Worker(args.timeout)
    start = time.perf_counter()
    for n in range(args.cases):
        kind = rng.choices(names, weights)[0]
        box = Path(tempfile.mkdtemp(prefix="fz_"))
        argv = KINDS[kind](rng, box)
        got = w.ask(argv)
        if got is None:
            verdict, text = "hang", f"no answer within {args.timeout:g} s"
        else:
            answer, seconds = got
            verdict = judge(answer)
            text = answer[2][-1500:]
            if seconds > slowest[0]:
                slowest = (seconds, [str(a) for a in argv])
        if verdict in ("failure", "hang"):
            failures.append((n, kind, [str(a) for a in argv], text))
        counts[(kind, verdict)] += 1
        shutil.rmtree(box, ignore_errors=True)
        if (n + 1) % 250 == 0:
            print(f"{n + 1} cases, {len(failures)} failures", flush=True)
    w.stop()
    elapsed = time.perf_counter() - start
    lines = ["# Fuzz campaign: flags, sweep grammar, scenario YAML, CSV and output paths", "",
             __doc__.split("\n\n")[0].replace("\n", " "), "",
             f"    .venv/bin/python bench/fuzz_inputs.py --cases {args.cases} --seed {args.seed}", "",
             "| input kind | cases | accepted (exit 0) | refused (exit 2, one line) | traceback or other failure | hang |",
             "| --- | --- | --- | --- | --- | --- |"]
    for kind in names:
        row = [counts[(kind, v)] for v in ("accepted", "refused", "failure", "hang")]
        lines.append(f"| {kind} | {sum(row)} | " + " | ".join(map(str, row)) + " |")
    total = [sum(counts[(k, v)] for k in names) for v in ("accepted", "refused", "failure", "hang")]
    lines.append(f"| all | {sum(total)} | " + " | ".join(map(str, total)) + " |")
    lines += ["", f"{args.cases} cases in {elapsed:.0f} s; slowest case {slowest[0]:.1f} s: "
                  f"`pitch-sim {' '.join(slowest[1] or [])}`", "",
              "How each kind is generated (a seeded random.Random): " + "; ".join(
                  f"**{k}**: {(KINDS[k].__doc__ or '').strip() or GENERATED[k]}" for k in names)]
    for n, kind, argv, text in failures[:25]:
        lines += ["", f"failure in case {n} ({kind}): `pitch-sim {' '.join(argv)}`", "",
                  "    " + text.replace("\n", "\n    ")]
    report = "\n".join(lines)
    print(report)
    if args.out:
        Path(args.out).write_text(report + "\n")
    return 1 if failures else 0


GENERATED = {
    "simulate flags": "a shipped scenario (pd, pd_noisy, validation, step_c0.5), a duration from a small hostile "
                      "pool, then 1–4 of every override flag (the flight models' too) with values from a pool of "
                      "hostile tokens (nan, ±inf, 1e308, 010, 1:30, 1_000, empty, text, 30 nines, …) or random "
                      "numbers",
    "sweep grammar": "1–3 of the sweep flags with grids, lists, distributions, malformed forms, hostile numbers, "
                     "specs (valid, malformed, duplicated), samples up to 1e12",
    "scenario YAML": "a shipped file with 1–3 edits: a value replaced by a hostile YAML token (tags, anchors, "
                     "aliases, quoted numbers, YAML 1.1 numbers, 1e400, block scalars), a line duplicated, "
                     "deleted, re-indented, cut with random characters, or a key inserted (typos, flight "
                     "parameters)",
    "identify CSV": "30 %: the response of a random plant (I, c, k) to a random square-wave moment; else headers right, missing, reordered or doubled; 0–300 rows of random numbers, nan, 1e308, "
                    "empty and text cells, times that repeat, go back or are 1e-12 apart, rows of 2–4 cells",
    "output paths": "--out of simulate and --json/--plot of identify at an existing file, a folder, a path under "
                    "a file, a symlink, a 300-character name, .., /proc, /dev/null, a missing root, non-ASCII",
}


if __name__ == "__main__":
    sys.exit(main())
