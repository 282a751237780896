"""Fuzz campaign: thousands of damaged copies of a real recorded log through
``pitch-sim analyze``, ``pitch-sim identify`` and the replay node's loader (the test suite's
worker and rules, test/fuzzing.py, with a seeded random generator instead of hypothesis).

    .venv/bin/python bench/fuzz.py [--cases 5000] [--seed 1] [--log LOG.mcap] [--domain N]
                                   [--timeout 60] [--out bench/results/fuzz.md]

Without --log the ``pd`` scenario is recorded first by real plant, controller and recorder
processes (as ``pitch-sim run pd`` does). Each case applies one or two mutations (kinds and
numbers from the generator) and is judged: intact (exit 0, nothing lost), salvaged (exit 0
with a note of what was lost), refused (exit 2, one line naming the file); a traceback, a
hang (no answer within --timeout s), an error that is not one line, a lost state without a
note or a recovered value that differs from the intact log are failures and are listed.
Peak memory is the worker's maximum resident set size (it runs under a 2 GiB RLIMIT_AS).
"""

import argparse
import random
import struct
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))


def record_log(folder, domain):
    from pitch_sim.base.resources import config_path
    from pitch_sim.runs.loop import run_loop
    path = Path(folder) / "pd.mcap"
    result = run_loop(config_path("pd"), record=path, domain_id=domain)
    if not result.complete:
        raise SystemExit(f"recording failed: {result.returncodes}")
    return path


def main():
    import fuzzing

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--log", default=None, help="a recorded log (default: record pd now)")
    parser.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID for the recording")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds before a case counts as a hang")
    parser.add_argument("--out", default=None, help="write the results (markdown) here")
    args = parser.parse_args()

    folder = Path(tempfile.mkdtemp(prefix="pitch_sim_fuzz_"))
    log = Path(args.log) if args.log else record_log(folder, args.domain)
    data = log.read_bytes()
    layout = fuzzing.records(data)
    reference = fuzzing.Reference(log)
    worker = fuzzing.Worker(log, timeout=args.timeout)
    rng = random.Random(args.seed)
    kinds = sorted(fuzzing.KINDS)
    verdicts, by_kind, failures = Counter(), Counter(), []
    peak_kb, slowest = 0, 0.0
    start = time.perf_counter()
    case = folder / "case.mcap"
    for n in range(args.cases):
        damage = [(rng.choice(kinds), *(rng.getrandbits(40) for _ in range(3))) for _ in range(rng.choice((1, 1, 2)))]
        mutated = data
        for kind, a, b, c in damage:
            mutated = fuzzing.mutate(mutated, layout, kind, a, b, c)
        case.write_bytes(mutated)
        try:
            answer = worker.ask(case, folder / "out")
            verdict = fuzzing.judge(answer, reference, case, folder / "out")
            peak_kb, slowest = max(peak_kb, answer["max_rss_kb"]), max(slowest, answer["seconds"])
        except fuzzing.Hang as exc:
            verdict = "hang"
            failures.append((n, damage, str(exc)))
        except AssertionError as exc:
            verdict = "traceback" if "Traceback" in str(exc) else "broken rule"
            failures.append((n, damage, str(exc)[-2000:]))
        verdicts[verdict] += 1
        by_kind[(damage[0][0] if len(damage) == 1 else "two mutations", verdict)] += 1
        if (n + 1) % 500 == 0:
            print(f"{n + 1} cases: {dict(verdicts)}", flush=True)
    worker.stop()
    elapsed = time.perf_counter() - start

    inflated = sum(struct.unpack_from("<Q", data, pos + 9 + 16)[0] for pos, opcode, _ in layout if opcode == 0x06)
    lines = ["# Fuzz campaign: damaged copies of a real log through analyze, identify and the replay loader", "",
             "Each case: one or two mutations of the log (test/fuzzing.py KINDS), then `pitch-sim analyze`, "
             "`pitch-sim identify` and the replay node's loader in a worker under RLIMIT_AS. intact = exit 0, "
             "nothing lost; salvaged = exit 0 with a note of what was lost and no recovered state different "
             "from the intact log; refused = exit 2 with one line naming the file.", "",
             f"    .venv/bin/python bench/fuzz.py --cases {args.cases} --seed {args.seed}"
             + (f" --log {args.log}" if args.log else "") + (f" --domain {args.domain}" if args.domain else ""), "",
             f"log: {log} ({len(data)} bytes, {len(layout)} top-level records, {reference.samples} states; its "
             f"chunks decompress to {inflated / len(data):.2f}× its size)", "",
             "| verdict | cases |", "| --- | --- |"]
    for verdict in ("intact", "salvaged", "refused", "traceback", "hang", "broken rule"):
        lines.append(f"| {verdict} | {verdicts[verdict]} |")
    lines += ["", f"{args.cases} cases in {elapsed:.0f} s ({1000 * elapsed / args.cases:.0f} ms per case for "
                  "analyze + identify + replay loader); slowest case "
                  f"{slowest:.2f} s; worker peak RSS {peak_kb / 1024:.0f} MB (RLIMIT_AS "
                  f"{fuzzing.MEMORY_LIMIT >> 20} MiB)", "",
              "| damage | intact | salvaged | refused | failures |", "| --- | --- | --- | --- | --- |"]
    for kind in kinds + ["two mutations"]:
        row = [by_kind[(kind, v)] for v in ("intact", "salvaged", "refused")]
        bad = sum(by_kind[(kind, v)] for v in ("traceback", "hang", "broken rule"))
        lines.append(f"| {kind} | " + " | ".join(map(str, row)) + f" | {bad} |")
    for n, damage, text in failures[:20]:
        lines += ["", f"failure in case {n} {damage}:", "", "    " + text.replace("\n", "\n    ")]
    report = "\n".join(lines)
    print(report)
    if args.out:
        Path(args.out).write_text(report + "\n")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
