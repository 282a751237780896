"""Worker process of the fuzz test and bench/fuzz.py: runs ``pitch-sim analyze``,
``pitch-sim identify`` and the replay node's loader on one log per request, in this
process, under an address-space limit (RLIMIT_AS), so a length field that made the reader
allocate without bound fails here as a MemoryError instead of swapping the machine.

    python test/fuzz_worker.py LIMIT_BYTES INTACT_LOG

Requests are JSON lines ``{"path": ..., "out": ...}`` on stdin; each answer is one JSON
line ``{"analyze": [code, stdout, stderr], "identify": [...], "replay": [code, text, extra],
"seconds": s, "max_rss_kb": kb}``; ``extra`` counts the messages the replay loader returned
that are not in INTACT_LOG. identify fits t = 1.9 … 2.4 s only (``--t-start/--t-end``): the
whole file is still read and checked, and a case stays short. An exception escaping a command (what a user would see as a
traceback) is answered as code "traceback" with the formatted traceback.
"""

import contextlib
import io
import json
import resource
import shutil
import sys
import time
import traceback


def run_cli(main, argv):
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(argv)
    except BaseException:  # noqa: B902 - what escapes is what the test looks for
        return ["traceback", out.getvalue(), err.getvalue() + traceback.format_exc()]
    return [code, out.getvalue(), err.getvalue()]


def run_replay_loader(load_messages, errors, path, intact):
    try:
        _, messages, note = load_messages(path)
    except errors as exc:
        return [2, f"replay: error: {exc}", 0]
    except BaseException:  # noqa: B902
        return ["traceback", traceback.format_exc(), 0]
    return [0, note or "", len(messages) - sum(map(intact.__contains__, messages))]


def main():
    limit, intact_log = int(sys.argv[1]), sys.argv[2]
    from pitch_sim.base.validation import LogError, ParameterError
    from pitch_sim.cli import main as cli
    from pitch_sim.logs.replay_plan import load_messages
    intact = set(load_messages(intact_log)[1])
    import scipy.optimize  # noqa: F401 - imported before the limit, as the CLI's first run would
    resource.setrlimit(resource.RLIMIT_AS, (limit, resource.getrlimit(resource.RLIMIT_AS)[1]))
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        request = json.loads(line)
        path, out = request["path"], request["out"]
        shutil.rmtree(out, ignore_errors=True)
        start = time.perf_counter()
        answer = {
            "analyze": run_cli(cli, ["analyze", path, "--no-plots", "--out", out]),
            "identify": run_cli(cli, ["identify", path, "--t-start", "1.9", "--t-end", "2.4"]),
            "replay": run_replay_loader(load_messages, (LogError, ParameterError), path, intact),
        }
        answer["seconds"] = time.perf_counter() - start
        answer["max_rss_kb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        print(json.dumps(answer), flush=True)


if __name__ == "__main__":
    main()
