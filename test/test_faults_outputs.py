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
