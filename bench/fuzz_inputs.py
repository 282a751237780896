"""Fuzz campaign over every input kind with an oracle per kind (test/input_fuzzing.py): command-line
flags of simulate, run, analyze, identify, sweep, study and layouts, the sweep grammar (axes and
--spec), the replay node's parameters, scenario YAML, CSV for identify, MCAP content and the output
paths of every writer. Each case is generated from the seed and its number (so the campaign can be
split and repeated), run in one of ``--jobs`` worker processes under a 2 GiB RLIMIT_AS (a few real
``pitch-sim run`` and replay node processes on ROS domains 56–59), and judged: refused (exit 2, one
line), accepted or noted (exit 0, the answer the oracle expects, or a note where one is required),
or a failure — a traceback, a hang (no answer in --timeout s), a silent wrong result (exit 0 with
an answer that is not the true one and no note) or another broken promise.

    .venv/bin/python bench/fuzz_inputs.py [--cases 6000] [--seed 1] [--jobs 2] [--timeout 90]
                                          [--kinds K1,K2] [--real 14] [--out FILE]

Needs root for the read-only and full tmpfs mounts under the work folder (unmounted at the end);
without it those targets are left out. Failing cases' inputs are kept in the work folder.
"""

import argparse
import json
import os
import random
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter, defaultdict
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))
MEMORY_LIMIT = 2 << 30
#: A worker is replaced after this many cases (what one case leaves in the process stays bounded).
RECYCLE = 150

#: Share of the cases per kind (the counts are stated in the report).
WEIGHTS = {"simulate flags": 14, "run flags": 8, "analyze flags": 7, "identify flags": 7, "sweep flags": 4,
           "sweep grammar": 8, "study flags": 3, "layouts flags": 4, "replay parameters": 7, "scenario YAML": 12,
           "identify CSV": 11, "MCAP content": 9, "output paths": 10}


def worker(limit, cwd):
    """Answer each JSON request line of stdin with one JSON line (input_fuzzing.execute)."""
    os.chdir(cwd)
    import scipy.optimize  # noqa: F401 - imported before the limit, as the CLI's first run would
    import input_fuzzing
    input_fuzzing.run_cli(["layouts", "--out", os.path.join(cwd, "warm")])  # (imports before the limit)
    resource.setrlimit(resource.RLIMIT_AS, (limit, resource.getrlimit(resource.RLIMIT_AS)[1]))
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        request = json.loads(line)
        start = time.perf_counter()
        answer = input_fuzzing.execute(request)
        answer["seconds"] = time.perf_counter() - start
        print(json.dumps(answer, default=str), flush=True)


class Worker:
    def __init__(self, timeout, cwd):
        self.timeout, self.cwd, self.proc = timeout, cwd, None

    def start(self):
        env = {**os.environ, "PITCH_SIM_MEMORY_BUDGET": "1G", "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
               "MALLOC_ARENA_MAX": "2", "PYTHONPATH": str(ROOT)}
        self.asked = 0
        self.proc = subprocess.Popen([sys.executable, __file__, "--worker", str(MEMORY_LIMIT), "--cwd", self.cwd],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                     text=True, env=env)
        self._read(300)

    def _read(self, timeout):
        import selectors
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        if not sel.select(timeout):
            self.stop()
            return None
        line = self.proc.stdout.readline()
        if not line:
            self.stop()
            return {"code": "died", "out": "", "err": "the worker process died (killed by the memory limit?)"}
        return json.loads(line)

    def ask(self, request, fresh=False):
        if self.proc is not None and (fresh or self.asked >= RECYCLE):
            self.stop()
        if self.proc is None:
            self.start()
        self.asked += 1
        self.proc.stdin.write(json.dumps(request, default=str) + "\n")
        self.proc.stdin.flush()
        return self._read(self.timeout)

    def stop(self):
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None


#: Failures already listed in /tmp/a17.md (the audit of issue 17): (number, test on kind and text).
KNOWN = [
    ("a17 #1 (figures of a response that ends before the step)", lambda k, t: "plots.py" in t and "NoneType" in t),
    ("a17 #2 (writers replace device nodes, FIFOs, symlinks)", lambda k, t: "replaced or changed" in t
     or ("through' a device node" in t)),
    ("a17 #3 (swapped schema names)", lambda k, t: "schema_names_swapped" in k or "cdr_layouts" in t),
    ("a17 #4 (identify on a small Δt)", lambda k, t: ("Δt=1e-0" in k or "Δt=1e-" in k and any(
        f"Δt={d}" in k for d in ("1e-06", "1e-07", "1e-09"))) or "stamps_nanoseconds" in k or "smoothed_derivative" in t),
    ("a17 #5 (analyze --scenario of another loop trusted)", lambda k, t: "not flown with" in t and any(
        f"--scenario {s}" in k for s in ("step_c0.5", "validation", "pd_noisy"))),
    ("a17 #7 (gust filter)", lambda k, t: "--air-" in k and ("infs or NaNs" in t or "LinAlgWarning" in t
                                                             or "RuntimeWarning" in t)),
    ("a17 #8 (real-time factor)", lambda k, t: "stall limit" in t or "real_time_factor" in t),
    ("a17 #9 (duplicate joint names)", lambda k, t: "duplicate_pitch" in k),
    ("a17 #10 (!!str)", lambda k, t: "!!str" in k or "!!str" in t),
    ("a17 lesser: analyze --t-step accepts nan, inf, out of the data", lambda k, t: "--t-step" in k and (
        "outside the data" in t or "must be refused" in t or "non-finite" in t)),
    ("a17 lesser: /pitch/moment values never checked", lambda k, t: "bad_moments" in k),
    ("a17 lesser: --seed beyond 2^53 accepted", lambda k, t: "--seed" in k and ("9007199254740993" in k or "range" in t)),
    ("a17 lesser: layouts --namespace '!!' accepted", lambda k, t: k.startswith("--namespace") and "no ROS name" in t),
    ("a17 lesser: sweep --spec 1e400", lambda k, t: "1e400" in k and "--spec" in k and "without one error line" not in t),
]


def known(how, text):
    for label, test in KNOWN:
        try:
            if test(how, text):
                return label
        except Exception:  # noqa: BLE001
            pass
    return None


def safe_judge(fz, case, answer):
    try:
        return fz.judge(case, answer)
    except Exception:  # noqa: BLE001 - an oracle that fails on an answer is listed, not hidden
        import traceback
        return "oracle error", traceback.format_exc()[-1500:]


def plan_cases(total, kinds, seed, real):
    """[(n, kind, real)]: the counts by WEIGHTS (each kind at least 1), then ``real`` process cases."""
    weights = {k: WEIGHTS[k] for k in kinds}
    scale = total / sum(weights.values())
    counts = {k: max(1, round(w * scale)) for k, w in weights.items()}
    cases = [(k, False) for k in kinds for _ in range(counts[k])]
    random.Random(seed).shuffle(cases)
    if real:
        runs = [("run flags", True)] * (real // 2) + [("replay parameters", True)] * (real - real // 2)
        cases += runs
    return [(n, k, r) for n, (k, r) in enumerate(cases)]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=6000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--timeout", type=float, default=90.0)
    parser.add_argument("--kinds", default="")
    parser.add_argument("--real", type=int, default=14, help="real run/replay node processes (domains 56-59)")
    parser.add_argument("--out", default=None)
    parser.add_argument("--work", default=None, help="work folder (default: a new one under /tmp)")
    parser.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--cwd", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker(args.worker, args.cwd)
    import input_fuzzing as fz

    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()] or list(WEIGHTS)
    work = Path(args.work or tempfile.mkdtemp(prefix="fz17_", dir="/tmp"))
    work.mkdir(parents=True, exist_ok=True)
    (work / "cwd").mkdir(exist_ok=True)
    refs = fz.References(work / "refs")
    mounts = None
    if os.geteuid() == 0:
        try:
            mounts = fz.Mounts(work / "mounts", n=args.jobs + 1)
        except (subprocess.CalledProcessError, OSError) as exc:
            print(f"no tmpfs mounts ({exc}): read-only and full-disk targets left out", flush=True)
    refs.mounts = mounts
    for name in fz.SCENARIOS:
        refs.simulate(name)
    refs.analyzed()
    cases = plan_cases(args.cases, kinds, args.seed, args.real if "run flags" in kinds else 0)
    counts, failures = Counter(), []
    by_kind = defaultdict(Counter)
    workers = [Worker(args.timeout, str(work / "cwd")) for _ in range(args.jobs)]
    free = list(workers)
    lock = threading.Lock()
    slowest = [0.0, ""]
    domains = iter([56, 57, 58, 59] * 100)
    done = [0]
    start = time.perf_counter()

    def one(item):
        n, kind, real = item
        rng = random.Random(f"{args.seed}-{n}")
        box = work / "boxes" / str(n)
        box.mkdir(parents=True, exist_ok=True)
        try:
            if real:
                with lock:
                    domain = next(domains)
                case = (fz.gen_run_real(rng, box, refs, domain) if kind == "run flags"
                        else fz.gen_replay_params(rng, box, refs, real=True, domain=domain))
            else:
                case = fz.KINDS[kind](rng, box, refs)
        except Exception:  # noqa: BLE001 - a generator failure is the campaign's own bug
            import traceback
            return n, kind, "generator error", traceback.format_exc()[-1500:], "", [], 0.0, ""
        with lock:
            w = free.pop()
        t0 = time.perf_counter()
        try:
            release = fz.prepare(case, refs, f"{args.seed}-{n}")
            try:
                if case.real:
                    answer = fz.run_process({**case.request, "cwd": str(box)}, f"{args.seed}-{n}")
                else:
                    answer = w.ask(case.request)
                    first = safe_judge(fz, case, answer)[0]
                    if first not in ("refused", "accepted", "noted"):
                        # once more in a fresh worker: the verdict is a fresh process's, as a user's would be
                        release()
                        shutil.rmtree(box, ignore_errors=True)  # the same inputs again: generated anew
                        box.mkdir(parents=True)
                        case = fz.KINDS[kind](random.Random(f"{args.seed}-{n}"), box, refs)
                        release = fz.prepare(case, refs, f"{args.seed}-{n}")
                        answer = w.ask(case.request, fresh=True)
                        second = safe_judge(fz, case, answer)[0]
                        with lock:
                            retried.append((n, kind, first, second))
            finally:
                release()
        finally:
            with lock:
                free.append(w)
        seconds = time.perf_counter() - t0
        verdict, detail = safe_judge(fz, case, answer)
        if verdict in ("refused", "accepted", "noted"):
            shutil.rmtree(box, ignore_errors=True)
        return n, kind + (" (real processes)" if real else ""), verdict, detail, case.how, case.argv(), seconds, case.rule

    rules, retried, figures = {}, [], Counter()
    with ThreadPoolExecutor(args.jobs) as pool:
        for n, kind, verdict, detail, how, argv, seconds, rule in pool.map(one, cases):
            counts[verdict] += 1
            by_kind[kind][verdict] += 1
            rules.setdefault(kind, rule)
            if ("(figures)" in how and kind != "run flags") or how.startswith("real run: figures"):
                figures[kind] += 1
            if seconds > slowest[0]:
                slowest[:] = [seconds, " ".join(argv)[:300]]
            if verdict not in ("refused", "accepted", "noted"):
                failures.append((n, kind, verdict, detail, how, argv))
            done[0] += 1
            if done[0] % 250 == 0:
                print(f"{done[0]} cases, {len(failures)} failures ({time.perf_counter() - start:.0f} s)", flush=True)
    for w in workers:
        w.stop()
    if mounts is not None:
        mounts.close()
    elapsed = time.perf_counter() - start
    (work / "failures.json").write_text(json.dumps(failures, indent=1, default=str))
    report = write_report(args, cases, by_kind, failures, elapsed, slowest, work, kinds, mounts is not None, rules)
    report += ("\n\nFigures on (PNG/SVG written and checked whole) in " + str(sum(figures.values())) + " cases: "
               + ", ".join(f"{k} {v}" for k, v in sorted(figures.items())) + ".")
    changed = [r for r in retried if r[2] != r[3]]
    report += (f"\n\nEvery failing case was run once more in a fresh worker process and is counted by that run: "
               f"{len(retried)} retried, {len(changed)} of them judged otherwise the second time"
               + (" (" + ", ".join(f"case {n} {k}: {a} → {b}" for n, k, a, b in changed[:12]) + ")" if changed else "")
               + ": what a long-lived worker's state did, not the input." if retried else "")
    print(report)
    if args.out:
        Path(args.out).write_text(report + "\n")
    return 1 if failures else 0


COLUMNS = ("refused", "accepted", "noted", "traceback", "hang", "silent wrong", "other failure")


def signature(kind, verdict, detail):
    import re
    lines = detail.strip().splitlines() or [""]
    first = lines[0]
    if verdict == "traceback":
        errors = [line for line in lines if re.match(r"^[\w.]*(Error|Exception|Interrupt|Warning)\b", line)]
        first = (lines[0].split(")")[0] + ") " if lines[0].startswith("(") else "") + (errors[-1] if errors else lines[-1])
    if first.startswith("exit 2 without one error line"):
        m = re.search(r"pitch-sim \w+: error: (\S+?)=", detail)
        first = ("exit 2 with more than one line on stderr (progress or warnings before the error"
                 + (f" about {m.group(1)}" if m else "") + ")")
    first = re.sub(r"\[[^\]]*\]", "[…]", first)
    first = re.sub(r"'[^']*'", "'X'", first)
    first = re.sub(r"/tmp/\S+", "PATH", first)
    first = re.sub(r"[-+]?\d[\d.e+-]*", "N", first)
    return kind, verdict, first[:160]


def write_report(args, cases, by_kind, failures, elapsed, slowest, work, kinds, mounted, rules):
    import input_fuzzing as fz
    lines = ["# Fuzz campaign: every input kind, each with an oracle", "",
             __doc__.split("\n\n")[0].replace("\n", " "), "",
             f"    .venv/bin/python bench/fuzz_inputs.py --cases {args.cases} --seed {args.seed} --jobs {args.jobs} "
             f"--timeout {args.timeout:g}" + (f" --kinds '{args.kinds}'" if args.kinds else "") + f" --real {args.real}", "",
             "| input kind | cases | " + " | ".join(COLUMNS) + " |", "| --- | --- | " + " | ".join("---" for _ in COLUMNS) + " |"]
    total = Counter()
    extra = [k for k in by_kind if k not in kinds]
    for kind in list(kinds) + sorted(extra):
        row = by_kind.get(kind, Counter())
        n = sum(row.values())
        if not n:
            continue
        total.update(row)
        lines.append(f"| {kind} | {n} | " + " | ".join(str(row[c]) for c in COLUMNS)
                     + (f" (+{row['generator error'] + row['oracle error']} harness errors)" if row['generator error'] + row['oracle error'] else "") + " |")
    lines.append(f"| **all** | **{sum(total.values())}** | " + " | ".join(f"**{total[c]}**" for c in COLUMNS) + " |")
    lines += ["", f"{len(cases)} cases in {elapsed:.0f} s with {args.jobs} workers; slowest {slowest[0]:.1f} s: "
                  f"`{slowest[1]}`; read-only and full tmpfs targets: {'yes' if mounted else 'no (not root)'}", ""]
    groups = defaultdict(list)
    for f in failures:
        groups[signature(f[1], f[2], f[3])].append(f)
    if groups:
        lines += ["## Failures, grouped (one reproducer each; inputs kept in " + str(work / "boxes") + "/N)", "",
                  "| kind | verdict | cases | known? | what | reproducer (case N) |", "| --- | --- | --- | --- | --- | --- |"]
        for (kind, verdict, first), items in sorted(groups.items(), key=lambda kv: (-len(kv[1]), kv[0])):
            n, _, _, detail, how, argv = min(items, key=lambda f: len(" ".join(f[5])))
            label = known(how, detail) or "**new**"
            cell = first.replace("|", "\\|")
            lines.append(f"| {kind} | {verdict} | {len(items)} | {label} | {cell} | case {n}: `{' '.join(argv)[:260]}` ({how[:160]}) |".replace("\n", " "))
    lines += ["", "## How each kind is generated, and its oracle", "",
              "Common to every case (input_fuzzing.basic): exit 0, or exit 2 with one line (argparse: its usage "
              "line and one error line); no traceback, no other exit code, no warning on stderr at exit 0, no "
              "process left running, every file a command reports as written whole (PNG to its IEND, SVG/XML "
              "parsed, JSON parsed, CSV rows of one length), no partial file left.", ""]
    for kind in kinds:
        gen = fz.KINDS[kind]
        lines.append(f"* **{kind}** ({gen.__name__}): " + " ".join((gen.__doc__ or "").split())
                     + (f" *Oracle:* {rules[kind]}." if kind in rules else ""))
    if "MCAP content" in kinds:
        import mcap_content
        lines += ["", "MCAP content mutations (test/mcap_content.py) and the rule each reader is held to:", "",
                  "| mutation | what | analyze | identify | replay |", "| --- | --- | --- | --- | --- |"]
        for name, (f, rule) in sorted(mcap_content.MUTATIONS.items()):
            lines.append(f"| {name} | {' '.join((f.__doc__ or '').split())} | {rule['analyze']} | {rule['identify']} | "
                         f"{rule['replay']} |")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
