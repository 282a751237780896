"""Output targets that are not what they seem (issue 17): every writer (base.outputs) writes a
new file or replaces a regular one; a device, FIFO, socket or symbolic link at the target is
refused in one line, exit 2, and left as it was (a rename over it would replace the node or the
link, not write the file it stands for)."""

import os
import socket

import pytest

from pitch_sim.cli import main


def one_line(capsys, argv):
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.fixture(scope="module")
def trajectory(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    assert main(["simulate", "pd", "--duration", "6", "--no-plots", "--out", str(out)]) == 0
    return out / "trajectory.csv"


def special_files(folder):
    """{kind: path} of a FIFO, a socket, a symbolic link and (as root) a character device."""
    made = {}
    os.mkfifo(folder / "fifo")
    made["a FIFO"] = folder / "fifo"
    (folder / "target").write_text("kept\n")
    os.symlink(folder / "target", folder / "link")
    made["a symbolic link"] = folder / "link"
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(folder / "sock"))
    sock.close()
    made["a socket"] = folder / "sock"
    if os.geteuid() == 0:
        os.mknod(folder / "null", 0o666 | 0o020000, os.makedev(1, 3))
        made["a character device"] = folder / "null"
    return made


def test_identify_json_and_plot_never_replace_a_device_fifo_socket_or_link(trajectory, tmp_path, capsys):
    for kind, path in special_files(tmp_path).items():
        before = os.lstat(path)
        err = one_line(capsys, ["identify", trajectory, "--json", path])
        assert f"cannot write {path}: it is {kind}, not a regular file" in err, err
        after = os.lstat(path)
        assert (after.st_mode, after.st_ino, after.st_rdev) == (before.st_mode, before.st_ino, before.st_rdev)
        assert capsys.readouterr().out == ""  # refused before the fit
    os.symlink(tmp_path / "target", tmp_path / "fig.png")
    err = one_line(capsys, ["identify", trajectory, "--plot", tmp_path / "fig"])
    assert "fig.png: it is a symbolic link" in err
    assert (tmp_path / "target").read_text() == "kept\n" and not (tmp_path / "fig.svg").exists()


def test_every_writer_refuses_a_special_file_at_its_target(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    os.mkfifo(out / "metrics.json")
    err = one_line(capsys, ["simulate", "validation", "--duration", "0.1", "--no-plots", "--out", out])
    assert "metrics.json: it is a FIFO" in err
    (tmp_path / "s").mkdir()
    os.symlink(tmp_path / "nowhere", tmp_path / "s" / "members.csv")
    err = one_line(capsys, ["sweep", "pd", "--duration", "3", "--kp", "1,2", "--no-plots", "--scheduler", "sync",
                            "--out", tmp_path / "s"])
    assert "members.csv: it is a symbolic link" in err
    assert os.path.islink(tmp_path / "s" / "members.csv") and not (tmp_path / "nowhere").exists()


def test_a_failure_half_way_leaves_the_earlier_set_and_no_plots_removes_stale_figures(tmp_path, capsys,
                                                                                       monkeypatch):
    """Issue 17 audit, lesser gaps: a full disk at response.png left the new metrics.json and
    trajectory.csv (θ0 = 0.5) beside the old figures (θ0 = 1). The outputs of a command are one
    set (base.outputs.batch): renamed together once all are written."""
    import errno
    import json

    from pitch_sim.base import outputs

    out = tmp_path / "s"
    assert main(["simulate", "validation", "--out", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(before) == {"trajectory.csv", "metrics.json", "response.png", "phase.png"}
    real = outputs.save_figure

    def full(fig, path, fmt, dpi=120):
        if str(path).endswith("phase.png"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fig, path, fmt, dpi)

    monkeypatch.setattr(outputs, "save_figure", full)
    err = one_line(capsys, ["simulate", "validation", "--theta0", "0.5", "--out", out])
    assert "No space left on device (ENOSPC)" in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the earlier set, whole, and nothing else
    monkeypatch.setattr(outputs, "save_figure", real)
    assert main(["simulate", "validation", "--theta0", "0.5", "--no-plots", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "trajectory.csv"]  # no figures of θ0 = 1
    assert json.loads((out / "metrics.json").read_text())["parameters"]["plant"]["theta0"] == 0.5


def test_a_stopped_command_leaves_no_partial_file_and_a_killed_ones_is_cleared(tmp_path):
    """SIGTERM while trajectory.csv is written: exit 143, one line, no .partial file (it was left
    behind, 13.8 MB); the partial of a process killed with SIGKILL is removed by the next writer."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "D"
    proc = subprocess.Popen([sys.executable, "-m", "pitch_sim.cli", "simulate", "pd", "--dt", "1e-6", "--duration",
                             "1", "--no-plots", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and not list(out.glob(".*partial*")):
        time.sleep(0.05)
    assert proc.poll() is None, "finished before its CSV was being written"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.strip() == "pitch-sim simulate: error: stopped by SIGTERM; no output was left half-written", err
    assert list(out.iterdir()) == []
    dead = out / ".metrics.json.partial-4194999"  # (no such process: above the largest PID Linux gives)
    dead.write_text("{")
    assert main(["simulate", "validation", "--duration", "0.1", "--no-plots", "--out", str(out)]) == 0
    assert not dead.exists() and sorted(p.name for p in out.iterdir()) == ["metrics.json", "trajectory.csv"]


@pytest.mark.parametrize("where, message", [
    ("loop_a", "cannot write into {base}/loop_a: it is a symbolic link loop (ELOOP)"),
    ("loop_a/deeper/out", "cannot write into {base}/loop_a/deeper/out: a part of it, {base}/loop_a, "
                          "is a symbolic link loop (ELOOP)"),
    ("dangling", "cannot write into {base}/dangling: it is a symbolic link to {base}/nowhere, which does not exist"),
    ("dangling/out", "a part of it, {base}/dangling, is a symbolic link to {base}/nowhere, which does not exist"),
    ("file", "cannot write into {base}/file: it is a file, not a folder"),
])
@pytest.mark.parametrize("command", [["simulate", "pd", "--no-plots"], ["sweep", "pd", "--kp", "1,2", "--no-plots"]])
def test_an_output_folder_that_is_a_symbolic_link_loop_is_named_so(command, where, message, tmp_path, capsys):
    """Found by bench/fuzz_inputs.py: --out at a symbolic link loop (ln -s b A; ln -s A b) was 'a part
    of it is a file, not a folder'; the line names the link and what is wrong with it."""
    os.symlink(tmp_path / "loop_b", tmp_path / "loop_a")
    os.symlink(tmp_path / "loop_a", tmp_path / "loop_b")
    os.symlink(tmp_path / "nowhere", tmp_path / "dangling")
    (tmp_path / "file").write_text("x")
    err = one_line(capsys, command + ["--out", tmp_path / where])
    assert message.format(base=tmp_path) in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling", "file", "loop_a", "loop_b"]


def test_a_file_a_thread_finishes_after_its_output_set_ended_is_removed(tmp_path):
    """A command's thread still writing when an error or a signal ends its set (sweep writes its
    tables in one while the figures are drawn): the file cannot join the ended set, so its
    writer removes it instead of leaving .late.csv.partial-PID behind (the set's list was a
    plain list that nobody read after the set ended)."""
    import threading

    from pitch_sim.base import outputs

    written, release = threading.Event(), threading.Event()

    def late():
        with outputs.replaced(tmp_path / "late.csv") as fh:
            fh.write(b"t,theta\n")
            written.set()
            release.wait(30)

    with pytest.raises(RuntimeError, match="stopped"):
        with outputs.batch(tmp_path):
            future = outputs.in_background(late)
            assert written.wait(30)
            raise RuntimeError("stopped")
    release.set()
    with pytest.raises(outputs.OutputError, match="its output set ended before it was written"):
        future.result(30)
    assert list(tmp_path.iterdir()) == []
