"""Fuzz: damaged copies of a real recorded log (3 s of the ``pd`` run of plant, controller and
recorder processes) and foreign files through ``pitch-sim analyze``, ``pitch-sim identify``
and the replay node's loader, in a worker process under a 2 GiB address-space limit.

Every answer is exit 0 or 2, never a traceback, never a hang (60 s per case); an error is
one line naming the file; a run that lost states says so ("file incomplete (…)" / "file
damaged (…)"), and no state it recovers differs from the intact log (see fuzzing.judge).
The longer campaign is bench/fuzz.py (bench/results/fuzz.md).
"""

import os
import struct
import types

import pytest
from fuzzing import KINDS, Reference, Worker, judge, mutate, records
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pitch_sim.logs import rosbag_schema

NUMBER = st.integers(0, 2 ** 40)
MUTATION = st.tuples(st.sampled_from(sorted(KINDS)), NUMBER, NUMBER, NUMBER)
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


class Fuzz(types.SimpleNamespace):
    def __repr__(self):  # hypothesis prints the fixture with a failing example
        return f"Fuzz({self.log})"


@pytest.fixture(scope="module")
def fuzz(tmp_path_factory):
    """The intact log, its layout and reference, the series.csv analyze makes of it, a worker.
    The log: 3 s of the pd run (past the step at 2 s and identify's window 1.9–2.4 s), half the
    6 s run's bytes with every record kind the recorder writes, so each case costs half; paced at
    real time, so the recorder's 1 s flushes cut it into several chunks."""
    from conftest import recorded_run
    folder = tmp_path_factory.mktemp("fuzz")
    log = recorded_run(tmp_path_factory, "pd", "--duration", "3", "--real-time-factor", "1").log
    worker = Worker(log)
    reference = Reference(log)
    intact = worker.ask(log, folder / "intact")
    assert judge(intact, reference, log, folder / "intact") == "intact", intact
    data = log.read_bytes()
    yield Fuzz(log=log, data=data, layout=records(data), reference=reference,
                                csv=(folder / "intact" / "series.csv").read_bytes(), worker=worker, folder=folder)
    worker.stop()


def damaged(fuzz, name, data):
    path = fuzz.folder / name
    path.write_bytes(data)
    return path


@pytest.mark.long(20)
@settings(max_examples=250, **SETTINGS)
@given(mutations=st.lists(MUTATION, min_size=1, max_size=2))
def test_damaged_log_is_salvaged_with_a_note_or_refused_in_one_line(fuzz, mutations):
    data = fuzz.data
    for kind, a, b, c in mutations:
        data = mutate(data, fuzz.layout, kind, a, b, c)
    path = damaged(fuzz, "case.mcap", data)
    judge(fuzz.worker.ask(path, fuzz.folder / "out"), fuzz.reference, path, fuzz.folder / "out")


@settings(max_examples=80, **SETTINGS)
@given(mutation=MUTATION)
def test_damaged_series_csv_is_read_or_refused_in_one_line(fuzz, mutation):
    kind, a, b, c = mutation
    path = damaged(fuzz, "case.csv", mutate(fuzz.csv, [(0, 0, len(fuzz.csv) - 9)], kind, a, b, c))
    judge(fuzz.worker.ask(path, fuzz.folder / "out"), fuzz.reference, path, fuzz.folder / "out", log=False)


def test_every_kind_of_damage_is_caught_and_reported(fuzz):
    """One case of each kind chosen to hit the data: a flipped bit in a chunk is a CRC
    failure, a huge length is skipped past, a repeated chunk is used once (also when the copy
    comes first), garbage after the footer is ignored — each with its note, and the rest of the
    log is used."""
    at = [i for i, (_, opcode, _) in enumerate(fuzz.layout) if opcode == 0x06]  # the chunks' record indexes
    chunks = [fuzz.layout[i][::2] for i in at]  # (pos, length)
    first, index, last = at[0], at[1], at[-1]
    cases = {
        "bit flip in a chunk": (mutate(fuzz.data, fuzz.layout, "bit_flip", chunks[1][0] + 200, 0, 3),
                                "chunk skipped"),
        "huge length": (mutate(fuzz.data, fuzz.layout, "huge_length", index, 0, 0), "bytes"),
        "repeated chunk": (mutate(fuzz.data, fuzz.layout, "duplicate_record", index, index + 1, 0), "repeats the chunk"),
        "garbage after the footer": (fuzz.data + b"\0garbage" * 99, "bytes after the end of the log"),
        "zeroed range": (mutate(fuzz.data, fuzz.layout, "zero_range", chunks[-1][0] - 5, 600, 0), "skipped"),
        # the last chunk (the run's newest command) copied ahead of the second: read there, its
        # original skipped as a repeat; the messages still come out in time order (same metrics)
        "a chunk copied ahead": (mutate(fuzz.data, fuzz.layout, "duplicate_record", last, index, 0), "repeats the chunk"),
        # ... and ahead of the first chunk, where no channel is defined yet: its messages are
        # taken from the original when the walk reaches it
        "a chunk copied ahead of the channels": (mutate(fuzz.data, fuzz.layout, "duplicate_record", last, first, 0),
                                                 "read before its channels were defined"),
    }
    for name, (data, note) in cases.items():
        path = damaged(fuzz, "kind.mcap", data)
        answer = fuzz.worker.ask(path, fuzz.folder / "kind")
        assert judge(answer, fuzz.reference, path, fuzz.folder / "kind") == "salvaged", name
        assert note in answer["analyze"][1].splitlines()[0], (name, answer["analyze"][1])
        assert answer["replay"][0] == 0 and note in answer["replay"][1], (name, answer["replay"])
        if name.startswith("a chunk copied ahead"):  # every column as the intact log's, the newest command last
            assert (fuzz.folder / "kind" / "series.csv").read_bytes() == fuzz.csv


def test_a_channel_record_moved_ahead_of_its_schema_is_the_same_channel(fuzz):
    """Each of the summary's channel records moved to the front of the file, before the header
    and every schema: the walk meets the channel before its schema, then the chunk's own record
    of it with the schema. That is the same channel completed, not a redefinition: every topic
    is decoded, the metrics are the intact log's, and the only note is the summary's CRC (the
    hypothesis campaign found the commands' channel left without its schema, so the newest
    command went unread and the last moment and max |u| changed without a word)."""
    channels = [i for i, (_, opcode, _) in enumerate(fuzz.layout) if opcode == 0x04]
    summary = [i for i in channels if i > max(i for i, (_, op, _) in enumerate(fuzz.layout) if op == 0x06)]
    assert len(summary) >= 3
    for index in summary:
        path = damaged(fuzz, "channel.mcap", mutate(fuzz.data, fuzz.layout, "splice_records", index, 0, 0))
        answer = fuzz.worker.ask(path, fuzz.folder / "channel")
        assert judge(answer, fuzz.reference, path, fuzz.folder / "channel") == "salvaged", index
        assert "redefined" not in answer["analyze"][1], (index, answer["analyze"][1])
        assert (fuzz.folder / "channel" / "series.csv").read_bytes() == fuzz.csv, index


def foreign_log(path, topics, profile="ros2", encoding="cdr"):
    """A log with [(topic, type, schema text or None for the real definition, [payloads])]."""
    from mcap.writer import Writer
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=2048)
        w.start(profile=profile, library="test")
        for topic, type_name, text, payloads in topics:
            text = rosbag_schema.full_definition(type_name) if text is None else text
            sid = w.register_schema(type_name, "ros2msg" if encoding == "cdr" else "jsonschema", text.encode())
            cid = w.register_channel(topic, encoding, sid, {})
            for k, data in enumerate(payloads):
                w.add_message(cid, log_time=k * 1_000_000, data=data, publish_time=0)
        w.finish()
    return path


def chunk_log(size, data, compression=b"zstd", chunks=1):
    """Header, ``chunks`` chunks declaring ``size`` uncompressed bytes of ``data``, footer."""
    def record(opcode, content):
        return bytes([opcode]) + struct.pack("<Q", len(content)) + content
    magic = b"\x89MCAP0\r\n"
    out = magic + record(1, struct.pack("<I", 4) + b"ros2" + struct.pack("<I", 0))
    for k in range(chunks):  # message times differ: not repeats of one chunk
        out += record(6, struct.pack("<QQQII", k, k, size, 0, len(compression)) + compression
                      + struct.pack("<Q", len(data)) + data)
    return out + record(2, bytes(20)) + magic


def zstd_bomb(path, chunks=1):
    """Chunks of 200 MiB of zeros in 6 kB of zstd each (within the reader's chunk limit)."""
    import zstandard
    size = 200 << 20
    path.write_bytes(chunk_log(size, zstandard.ZstdCompressor(level=19).compress(bytes(size)), chunks=chunks))


FOREIGN = {
    # name: (how to make it, what analyze's error says)
    "text file": (lambda p: p.write_text("not a log\n" * 50), "not an MCAP file"),
    "empty file": (lambda p: p.write_bytes(b""), "file is empty (0 bytes)"),
    "magic only": (lambda p: p.write_bytes(b"\x89MCAP0\r\n"), "file ends at byte 8"),
    "magic and zeros": (lambda p: p.write_bytes(b"\x89MCAP0\r\n" + bytes(100_000)), "skipped"),
    "directory": (lambda p: p.mkdir(), "is a directory"),
    "fifo": (lambda p: os.mkfifo(p), "is not a regular file"),
    "under a file": (None, "cannot be read (Not a directory)"),
    "dangling symlink": (lambda p: p.symlink_to(p.with_name("nowhere")), "no such file"),
    "other topics": (lambda p: foreign_log(p, [("/chatter", "std_msgs/msg/String", None, [b"\0\1\0\0\3\0\0\0hi\0"])]),
                     "no pitch/state (sensor_msgs/msg/JointState) channel in the log, in any namespace; topics present: /chatter"),
    "state of another type": (lambda p: foreign_log(p, [("/pitch/state", "std_msgs/msg/String", None,
                                                           [b"\0\1\0\0\3\0\0\0hi\0"] * 5)]),
                              "/pitch/state has type std_msgs/msg/String"),
    "json encoding": (lambda p: foreign_log(p, [("/pitch/state", "sensor_msgs/msg/JointState", "{}", [b"{}"] * 5)],
                                            profile="", encoding="json"), "(json), expected"),
    "chunk declaring 2^40 bytes": (lambda p: p.write_bytes(chunk_log(1 << 40, b"\x28\xb5\x2f\xfd" + bytes(64))),
                                   "more than the 268435456 this reader accepts"),
    "zstd bomb": (zstd_bomb, "the rest of the chunk skipped"),
    "zstd bombs past the file's budget": (lambda p: zstd_bomb(p, chunks=3), "which no log needs; chunk skipped"),
    "garbage schema and payloads": (lambda p: foreign_log(p, [("/pitch/state", "sensor_msgs/msg/JointState",
                                                               "float64[ x\n\0", [b"\0\1\0\0" + bytes(7)] * 5)]),
                                    "but its definition declares x, not header, name, position, velocity, effort"),
}


@pytest.mark.parametrize("name", sorted(FOREIGN))
def test_foreign_or_unreadable_input_is_refused_in_one_line(fuzz, tmp_path, name):
    make, message = FOREIGN[name]
    path = tmp_path / "input.mcap"
    if make is None:
        (tmp_path / "file").write_text("")
        path = tmp_path / "file" / "input.mcap"
    else:
        make(path)
    answer = fuzz.worker.ask(path, tmp_path / "out")
    assert judge(answer, fuzz.reference, path, tmp_path / "out", log=False) == "refused"
    assert message in answer["analyze"][2], answer["analyze"][2]


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their mode")
def test_unreadable_file_is_refused_in_one_line(fuzz, tmp_path):
    path = tmp_path / "locked.mcap"
    path.write_bytes(fuzz.data)
    path.chmod(0)
    answer = fuzz.worker.ask(path, tmp_path / "out")
    assert judge(answer, fuzz.reference, path, tmp_path / "out", log=False) == "refused"
    assert "cannot be read (Permission denied)" in answer["analyze"][2]


JUNK_CSV = {
    "binary": (bytes(range(256)) * 20, "not UTF-8 text"),
    "typo in the header": (b"t,theta,q,momnet\n0,0,0,0\n", "column 'momnet' is not known"),
    "missing column": (b"t,theta,q\n0,0,0\n", "no column 'moment'"),
    "short row": (b"t,theta,q,moment\n0,0,0,0\n1,1\n", "line 3: 2 values, the header has 4"),
    "not a number": (b"t,theta,q,moment\n0,0,zero,0\n", "line 2, column q: 'zero' is not a number"),
    "nul byte": (b"t,theta,q,moment\n0,0,0\x00,0\n", "line 2"),
    "header only": (b"t,theta,q,moment\n", "has 0 samples"),
}


@pytest.mark.parametrize("name", sorted(JUNK_CSV))
def test_junk_csv_for_identify_is_refused_in_one_line(fuzz, tmp_path, name):
    data, message = JUNK_CSV[name]
    path = tmp_path / "series.csv"
    path.write_bytes(data)
    answer = fuzz.worker.ask(path, tmp_path / "out")
    assert judge(answer, fuzz.reference, path, tmp_path / "out", log=False) == "refused"
    assert message in answer["identify"][2], answer["identify"][2]
