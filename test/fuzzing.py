"""Fuzzing the log-reading commands with damaged copies of a real log (test_fuzz.py and
bench/fuzz.py).

* Mutations: ``records(data)`` lists the top-level records of an intact log (offset,
  opcode, length); each mutation in ``KINDS`` takes the log's bytes, that layout and three
  numbers (drawn by hypothesis or a random generator) and returns damaged bytes.
* ``Worker``: a ``fuzz_worker.py`` process under an address-space limit that runs
  ``pitch-sim analyze``, ``pitch-sim identify`` and the replay node's loader on a file and
  answers with exit codes and output; a request that takes longer than ``timeout`` is a hang.
* ``Reference`` (the intact log's states and messages) and ``judge`` (what an answer must
  satisfy): exit 0 or 2, no traceback, an error is one line naming the file, a run that
  lost states says so, and nothing recovered differs from the intact log.
"""

import json
import os
import select
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np

MAGIC = b"\x89MCAP0\r\n"
HUGE = (2 ** 63, 2 ** 64 - 1, 2 ** 32, 2 ** 40 + 7)


def records(data):
    """[(offset, opcode, length)] of an intact log's top-level records, footer included."""
    out, pos = [], len(MAGIC)
    while pos + 9 <= len(data) - len(MAGIC):
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        out.append((pos, opcode, length))
        pos += 9 + length
    return out


def bit_flip(data, layout, a, b, c):
    """Flip bit c % 8 of byte a % len."""
    out = bytearray(data)
    out[a % len(data)] ^= 1 << (c % 8)
    return bytes(out)


def bit_flips(data, layout, a, b, c):
    """Flip 2–9 bits at positions spread from a."""
    out = bytearray(data)
    for k in range(2 + b % 8):
        out[(a + k * (c + 1) * 7919) % len(data)] ^= 1 << ((c + k) % 8)
    return bytes(out)


def truncate(data, layout, a, b, c):
    """Keep the first a % len bytes."""
    return data[:a % len(data)]


def truncate_in_record(data, layout, a, b, c):
    """Cut inside record a (at b % its size)."""
    pos, _, length = layout[a % len(layout)]
    return data[:pos + b % (9 + length)]


def zero_range(data, layout, a, b, c):
    """Zero 1–4096 bytes from a."""
    start = a % len(data)
    out = bytearray(data)
    n = 1 + b % 4096
    out[start:start + n] = bytes(min(n, len(data) - start))
    return bytes(out)


def random_range(data, layout, a, b, c):
    """Overwrite 1–256 bytes from a with bytes derived from c."""
    start = a % len(data)
    n = min(1 + b % 256, len(data) - start)
    filler = bytes((c * 131 + k * 197) % 256 for k in range(n))
    return data[:start] + filler + data[start + n:]


def huge_length(data, layout, a, b, c):
    """Set record a's 8-byte length field (or, for a chunk, its records length) to a huge value."""
    pos, opcode, _ = layout[a % len(layout)]
    value = HUGE[b % len(HUGE)]
    out = bytearray(data)
    at = pos + 1
    if opcode == 0x06 and c % 2 and pos + 41 <= len(data):
        (clen,) = struct.unpack_from("<I", data, pos + 9 + 28)
        at = pos + 9 + 32 + clen
    if at + 8 <= len(out):
        struct.pack_into("<Q", out, at, value)
    return bytes(out)


def duplicate_record(data, layout, a, b, c):
    """Insert a copy of record a before record b."""
    pos, _, length = layout[a % len(layout)]
    at = layout[b % len(layout)][0]
    return data[:at] + data[pos:pos + 9 + length] + data[at:]


def splice_records(data, layout, a, b, c):
    """Move record a to before record b."""
    pos, _, length = layout[a % len(layout)]
    piece = data[pos:pos + 9 + length]
    rest = data[:pos] + data[pos + 9 + length:]
    at = min(layout[b % len(layout)][0], len(rest))
    return rest[:at] + piece + rest[at:]


def delete_record(data, layout, a, b, c):
    """Remove record a."""
    pos, _, length = layout[a % len(layout)]
    return data[:pos] + data[pos + 9 + length:]


def append_garbage(data, layout, a, b, c):
    """Append 1–4096 bytes (zeros, a copy of the log's start, or a byte pattern)."""
    n = 1 + a % 4096
    kind = b % 3
    tail = bytes(n) if kind == 0 else data[:n] if kind == 1 else bytes((c + 7 * k) % 256 for k in range(n))
    return data + tail


KINDS = {f.__name__: f for f in (bit_flip, bit_flips, truncate, truncate_in_record, zero_range, random_range,
                                 huge_length, duplicate_record, splice_records, delete_record, append_garbage)}


def mutate(data, layout, kind, a, b, c):
    """``KINDS[kind]`` applied to ``data`` (with the layout of the intact log it came from)."""
    return KINDS[kind](data, layout, a, b, c) if data else data


#: Address-space limit of the worker [bytes]: its imports take about 0.6 GB.
MEMORY_LIMIT = 2 << 30
WORKER = Path(__file__).with_name("fuzz_worker.py")


class Hang(Exception):
    """The worker did not answer within the timeout."""


class Worker:
    """A running ``fuzz_worker.py`` (see module doc); ``ask(path)`` returns its answer."""

    def __init__(self, reference_log, timeout=60.0, limit=MEMORY_LIMIT):
        self.reference_log, self.timeout, self.limit = str(reference_log), timeout, limit
        self.proc = None
        self.start()

    def start(self):
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
               "PYTHONPATH": os.pathsep.join([str(Path(__file__).resolve().parent.parent),
                                              os.environ.get("PYTHONPATH", "")])}
        self.proc = subprocess.Popen([sys.executable, str(WORKER), str(self.limit), self.reference_log],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
        self._read(120.0)

    def _read(self, timeout):
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            self.stop()
            raise Hang(f"no answer from the worker within {timeout:g} s")
        return json.loads(line)

    def ask(self, path, out):
        """The worker's answer for the file ``path`` (outputs in the folder ``out``); Hang on timeout."""
        self.proc.stdin.write(json.dumps({"path": str(path), "out": str(out)}) + "\n")
        self.proc.stdin.flush()
        try:
            return self._read(self.timeout)
        except Hang:
            self.start()
            raise

    def stop(self):
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)


class Reference:
    """What the intact log holds: its states by time and its analyze metrics."""

    def __init__(self, path):
        from pitch_sim.analysis import recorded_run
        run = recorded_run.load_run(path)
        self.t_ns = np.round(run.t * 1e9).astype(np.int64)  # increasing (an intact log)
        self.theta, self.q = run.theta, run.q
        self.metrics = recorded_run.run_metrics(run).as_dict()
        self.samples = run.t.size

    def holds(self, series):
        """Per row of ``series`` (columns t, θ, q, …): True when the intact log has a state at
        that t (to the nanosecond) with exactly that θ and q."""
        with np.errstate(invalid="ignore", over="ignore"):  # a t beyond int64 ns matches nothing
            keys = np.round(series[:, 0] * 1e9).astype(np.int64) if series.size else np.empty(0, np.int64)
        at = np.minimum(np.searchsorted(self.t_ns, keys), self.t_ns.size - 1)
        return (self.t_ns[at] == keys) & (self.theta[at] == series[:, 1]) & (self.q[at] == series[:, 2])


def judge(answer, reference, path, out, log=True):
    """The verdict on one answer: 'intact' (exit 0, nothing lost), 'salvaged' (exit 0, the
    note says what was lost) or 'refused' (exit 2); AssertionError when a rule is broken.
    ``log`` False: ``path`` is not a damaged copy of the reference log (a CSV, a foreign file),
    so only the exit status and the message are checked."""
    path = str(path)
    for command in ("analyze", "identify"):
        code, stdout, stderr = answer[command]
        assert code in (0, 2) and "Traceback" not in stdout + stderr, f"{command}: exit {code}\n{stdout}\n{stderr}"
        if code == 2:
            lines = stderr.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith(f"pitch-sim {command}: error: ") and path in lines[0], \
                f"{command}: not one line naming the file: {stderr!r}"
    code, text, extra = answer["replay"]
    assert code in (0, 2) and "Traceback" not in text, f"replay loader: {code}\n{text}"
    assert code == 0 or (len(text.splitlines()) == 1 and path in text), f"replay loader: {text!r}"
    assert extra == 0 or not log, f"replay loader: {extra} messages that are not in the intact log"
    code, stdout, _ = answer["analyze"]
    if code != 0:
        return "refused"
    if not log:
        return "salvaged"
    series = np.loadtxt(Path(out) / "series.csv", delimiter=",", skiprows=1, ndmin=2)
    wrong = series[~reference.holds(series)][:, 0]
    assert not wrong.size, f"analyze: {wrong.size} states differ from the intact log (first at t = {wrong[0]})"
    noted = "file incomplete (" in stdout or "file damaged (" in stdout
    assert len(series) == reference.samples or noted, "analyze: states lost without a note"
    summary = json.loads((Path(out) / "metrics.json").read_text())
    if len(series) == reference.samples and summary["scenario"] is not None:
        assert summary["metrics"] == json.loads(json.dumps(reference.metrics, default=float)), \
            "analyze: all states recovered but other metrics"
    return "salvaged" if noted else "intact"
