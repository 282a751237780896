"""Nothing unbounded, nothing half-written, no traceback (issue 17): params files read as rcl
reads them or refused with the line, sizes checked against a budget before anything is
allocated, outputs whole or not at all (a full disk included), every refusal one line with exit
status 2. One property-based family per input kind: flags, sweep grammar, scenario YAML, CSV,
output paths (MCAP content: test_fuzz.py)."""

import os
import string
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pitch_sim.base.validation import ParameterError
from pitch_sim.cli import main
from pitch_sim.core import params_yaml
from pitch_sim.core.scenario import params_from_text

ROOT = Path(__file__).resolve().parent.parent
SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def in_process(argv):
    """(exit code, stdout, stderr) of pitch-sim ``argv`` run in this process."""
    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse's own refusal (usage line, exit 2)
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def one_line_error(capsys, argv, code=2):
    """Run pitch-sim in this process; the exit code and its one stderr line (no traceback)."""
    got = main([str(a) for a in argv])
    err = capsys.readouterr().err.strip()
    assert got == code, err
    if code == 2:
        assert len(err.splitlines()) == 1 and err.startswith(f"pitch-sim {argv[0]}: error: ") and "Traceback" not in err
    return err


SCENARIO = """/**/plant:
  ros__parameters:
    inertia: {inertia}
    damping: 0.5
    stiffness: 2.0
    dt: 0.001
    duration: 1.0
/**/pd_controller:
  ros__parameters:
    kp: 4.0
"""


@pytest.mark.parametrize("text, message", [
    ("/**/plant:\n  ros__parameters:\n    inertia: 1.0\n    inertia: 5.0\n",
     "line 4, column 5: the key 'inertia' appears twice (first at line 3)"),
    (SCENARIO.format(inertia='"1.0"'), "plant.inertia='1.0' is invalid: is quoted (line 3)"),
    (SCENARIO.format(inertia="010"), "line 3, column 14: '010': a leading 0 makes an integer octal for ROS (8)"),
    (SCENARIO.format(inertia="1:30"), "'1:30' is a number for YAML 1.1 (PyYAML) but text for ROS"),
    (SCENARIO.format(inertia="1_000"), "'1_000' is a number for YAML 1.1"),
    (SCENARIO.format(inertia="!!python/object:os.system x"),
     "line 3, column 14: the explicit tag '!!python/object:os.system' may not be used in a params file"),
    (SCENARIO.format(inertia="!!str 4"), "line 3, column 14: the explicit tag '!!str' may not be used"),
    (SCENARIO.format(inertia=""), "line 3, column 13: the value is empty"),
    (SCENARIO.format(inertia=1.0).replace("duration: 1.0", "duration: 1.0\n    command_publishers: 1.5"),
     "plant.command_publishers=1.5 is invalid: must be a whole number (an integer parameter)"),
    ("a: &a [1,1,1,1,1,1,1,1,1,1]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a,*a]\nc: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b,*b]\n"
     "d: &d [*c,*c,*c,*c,*c,*c,*c,*c,*c,*c]\ne: [*d,*d,*d,*d,*d,*d,*d,*d,*d,*d]\n", "more than 20000 YAML nodes"),
])
def test_params_files_are_read_as_ros_reads_them_or_refused_with_the_line(text, message, tmp_path, capsys):
    path = tmp_path / "s.yaml"
    path.write_text(text)
    err = one_line_error(capsys, ["simulate", path, "--no-plots", "--out", tmp_path / "o"])
    assert message in err, err
    assert not (tmp_path / "o" / "trajectory.csv").exists()


def test_numbers_mean_what_they_mean_for_rcl():
    values = params_yaml.load("a: 1e-3\nb: .inf\nc: 0x10\nd: +5\ne: yes\nf: 'text'\ng: 2.\nh: -.INF\n", "x")
    assert values == {"a": 0.001, "b": float("inf"), "c": 16, "d": 5, "e": True, "f": "text", "g": 2.0,
                      "h": float("-inf")}
    assert isinstance(values["f"], params_yaml.Quoted) and values["f"].line == 6


@settings(max_examples=200, **SETTINGS)
@given(st.text(alphabet=string.printable, max_size=300))
def test_any_params_text_loads_or_is_one_parameter_error(text):
    try:
        params_from_text(text, "fuzz.yaml")
    except ParameterError as exc:
        assert "\n" not in str(exc).strip() and str(exc).startswith("scenario=")


SCALARS = st.one_of(st.integers(-10**6, 10**6).map(str), st.floats(allow_nan=False, width=32).map(repr),
                    st.sampled_from(["010", "1:30", "1_000", "0x1f", "yes", "off", "~", "'1.0'", '"2"', ".inf", "nan",
                                     "1e-3", "-.5", "0b101", "[1, 2]", "{a: 1}", "!!str 3"]),
                    st.text(alphabet=string.ascii_letters + string.digits + ".:_-+", min_size=1, max_size=8))


@settings(max_examples=300, **SETTINGS)
@given(st.sampled_from(["inertia", "damping", "dt", "duration", "theta0", "command_publishers", "mode",
                        "allow_unstable", "input.type", "command_inputs"]), SCALARS)
def test_a_plant_value_is_accepted_only_as_rcl_would_type_it(name, value):
    """Whatever value is written for a plant parameter, the scenario either loads with the value
    of the type the table declares, or is refused in one line naming the parameter or the line."""
    from pitch_sim.core.scenario import Scenario

    key, _, leaf = name.partition(".")
    body = f"    {key}:\n      {leaf}: {value}\n" if leaf else f"    {key}: {value}\n"
    text = "/**/plant:\n  ros__parameters:\n" + body
    try:
        plant, controller = params_from_text(text, "fuzz.yaml")
        scenario = Scenario.from_params(plant, controller)
    except ParameterError as exc:
        assert "\n" not in str(exc) and (name.split(".")[-1] in str(exc) or "line " in str(exc)), exc
        return
    got = scenario.plant_params()
    if name in ("inertia", "damping", "dt", "duration", "theta0"):
        assert isinstance(got[name], float) and got[name] == float(plant[name])


@pytest.mark.parametrize("argv, message", [
    (["simulate", "pd", "--duration", "1e6"], "duration=1000000.0 is invalid: the run of 1,000,000,001 steps"),
    (["simulate", "pd", "--dt", "1e-7", "--duration", "600"], "needs about"),
    (["run", "pd", "--duration", "1e6", "--no-record"], "a run of 1,000,000,001 states through the nodes needs about"),
    (["sweep", "pd", "--kp", "0:20:1000", "--kd", "0:10:1000", "--inertia", "1:2:1000"],
     "members=1000000000 is invalid: a sweep of 1,000,000,000 members needs about"),
    (["sweep", "pd", "--kp", "0:20:10000000"], "COUNT must be at most 1,000,000 values per axis"),
    (["sweep", "pd", "--kp", "normal:4:1", "--samples", "1000000000000"], "needs about"),
    (["simulate", "/dev/zero"], "scenario='/dev/zero' is invalid: is not a regular file"),
    (["sweep", "pd", "--spec", ","], "has an empty condition"),
    (["sweep", "pd", "--kp", "normal:4:1", "--seed", "-1"], "--seed=-1 is invalid: must be a whole number in [0, 2^53]"),
    (["run", "pd", "--timeout", "0"], "--timeout=0.0 is invalid: must be a number of wall seconds > 0"),
    (["run", "pd", "--timeout", "nan"], "--timeout=nan is invalid"),
    (["run", "pd", "--real-time-factor", "-1"], "--real-time-factor=-1.0 is invalid: must be in [0, 1e6]"),
    (["run", "pd", "--no-record", "--record", "y.mcap"], "--record='y.mcap' is invalid: cannot be used with --no-record"),
    (["simulate", "pd", "--out", "/etc/hostname"], "cannot write into /etc/hostname: it is a file, not a folder"),
    (["simulate", "pd", "--out", "/proc/pitch_sim"], "cannot make the folder /proc/pitch_sim"),
    (["identify", "OUTPUT_CSV", "--json", "/tmp"], "--json='/tmp' is invalid: is a folder; give a file name"),
    (["study", "damping", "☃", "--quick"], "study='☃' is invalid: must be one of convergence"),
    (["study", "noise", "../x", "--quick"], "study='../x' is invalid: must be one of"),
    (["study", "convergence", "--quick", "--domain", "-1", "--via-ros"], "domain_id=-1 is invalid: must be in [0, 232]"),
])
def test_sizes_options_and_output_paths_are_refused_before_any_work(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("PITCH_SIM_MEMORY_BUDGET", "2G")
    argv = [str(tmp_path / "x.csv") if a == "OUTPUT_CSV" else a for a in argv]
    (tmp_path / "x.csv").write_text("t,theta,q,moment\n0,0,0,0\n")
    err = one_line_error(capsys, argv + (["--out", str(tmp_path / "o")] if argv[0] in ("sweep", "study") else []))
    assert message in err, err
    assert not list(tmp_path.glob("o/*")), "nothing written before the refusal"


def test_a_response_that_diverges_names_the_divergence_not_an_internal_array(tmp_path, capsys):
    """simulate pd --ki 1e9 overflows at t = 3.424 s: the line said 'y=-inf is invalid ... y[3424]'
    (issue 17 audit, lesser gaps); it names θ, when, and why there are no metrics."""
    err = one_line_error(capsys, ["simulate", "pd", "--ki", "1e9", "--no-plots", "--out", tmp_path])
    assert "θ='-inf at t = 3.424 s (sample 3424)' is invalid: must stay finite: the response diverged" in err, err
    assert "y[" not in err and not (tmp_path / "trajectory.csv").exists()


def test_identify_a_series_that_does_not_excite_the_plant_is_one_line(tmp_path, capsys):
    import math

    path = tmp_path / "sin.csv"
    rows = [f"{n * 0.01},{math.sin(n * 0.01)},{math.cos(n * 0.01)},{1.0 if (n // 100) % 2 else -1.0}" for n in range(2000)]
    path.write_text("t,theta,q,moment\n" + "\n".join(rows) + "\n")
    err = one_line_error(capsys, ["identify", path])
    assert "does not excite the dynamics enough" in err or "is invalid" in err


@pytest.fixture
def tiny_disk(tmp_path):
    """A 256 KiB tmpfs (root only; skipped otherwise)."""
    if os.geteuid() != 0:
        pytest.skip("a full disk needs a small tmpfs: mount needs root")
    mount = tmp_path / "tiny"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mount)]).returncode:
        pytest.skip("mount -t tmpfs failed")
    yield mount
    subprocess.run(["umount", "-l", str(mount)])


def test_a_full_disk_is_one_line_and_leaves_no_file_that_looks_complete(tiny_disk, capsys):
    (tiny_disk / "filler").write_bytes(bytes(200 * 1024))
    err = one_line_error(capsys, ["simulate", "pd", "--out", tiny_disk / "out"])
    assert "No space left on device (ENOSPC)" in err or "which has" in err, err
    names = {p.name for p in (tiny_disk / "out").iterdir()} if (tiny_disk / "out").exists() else set()
    assert not any(n.startswith(".") and "partial" in n for n in names), names  # no leftovers
    for name in names:  # what is there is whole: written, flushed and renamed
        assert name in ("trajectory.csv", "metrics.json", "response.png", "response.svg", "phase.png", "phase.svg")
    csv = tiny_disk / "out" / "trajectory.csv"
    if csv.exists():
        assert csv.read_text().count("\n") == 6002
    # the check before the run: the trajectory alone does not fit
    err = one_line_error(capsys, ["simulate", "pd", "--duration", "60", "--out", tiny_disk / "out2"])
    assert "would write about" in err and "which has" in err


@settings(max_examples=60, **SETTINGS)
@given(st.sampled_from(["", "a", "x.csv", "deep/er/folder", "..", "/etc/hostname", "/proc/1/x", "/dev/null",
                        "/nonexistent/bad", "a" * 300]))
def test_any_output_path_is_written_or_refused_in_one_line(tmp_path_factory, name):
    base = tmp_path_factory.mktemp("out")
    target = Path(name) if name.startswith("/") else base / name
    code, _, err = in_process(["simulate", "validation", "--duration", "0.1", "--no-plots", "--out", target])
    assert code in (0, 2), err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err
    else:
        assert (target / "trajectory.csv").read_text().count("\n") == 102


@settings(max_examples=80, **SETTINGS)
@given(st.lists(st.sampled_from(["--kp", "--kd", "--inertia", "--damping", "--dt", "--samples", "--seed", "--spec",
                                 "--moment-limit", "--duration", "--theta-ref"]), min_size=1, max_size=3),
       st.lists(st.one_of(st.sampled_from(["0:1:3", "1,2", "normal:1:0.1", "uniform:2:1", "-1", "0", "nan", "inf",
                                           "1e9", "abc", ",", "a<=1", "overshoot<=5", "1:2:0", "normal:1", "5"]),
                          st.text(alphabet="0123456789.:,-e", max_size=8)), min_size=3, max_size=3))
@example(flags=["--duration"], values=["1e20", "0:1:3", "0:1:3"])  # a time grid past memory: one line, not a traceback
def test_any_sweep_flags_run_or_are_one_line(tmp_path_factory, flags, values):
    out = tmp_path_factory.mktemp("sweep")
    argv = ["sweep", "pd", "--duration", "0.5", "--no-plots", "--out", str(out), "--scheduler", "sync"]
    for flag, value in zip(flags, values):
        argv += [flag, value]
    code, _, err = in_process(argv)
    assert code in (0, 2), (argv, err)
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 or lines[0].startswith("usage:"), (argv, err)


@settings(max_examples=150, **SETTINGS)
@given(st.lists(st.lists(st.one_of(st.floats(width=32).map(repr), st.sampled_from(["", "x", "1e308", "-0", "nan"])),
                         min_size=1, max_size=5), max_size=40),
       st.sampled_from(["t,theta,q,moment", "t,theta,q,moment,theta_ref", "t,theta,q", "t,theta,q,moment,t", "x"]))
def test_any_csv_for_identify_is_fitted_or_one_line(tmp_path_factory, rows, header):
    path = tmp_path_factory.mktemp("csv") / "series.csv"
    path.write_text(header + "\n" + "\n".join(",".join(r) for r in rows) + "\n")
    code, _, err = in_process(["identify", path])
    assert code in (0, 2), err
    if code == 2:
        assert len(err.strip().splitlines()) == 1 and str(path) in err, err


@pytest.mark.parametrize("seed", range(6))
def test_identify_on_random_numbers_is_one_line_without_solver_warnings(seed, tmp_path, capsys):
    """Found by bench/fuzz_inputs.py: noise the model cannot follow drove the solver to overflow
    (RuntimeWarnings on stderr) or into an SVD that failed (a traceback)."""
    import random
    rng = random.Random(seed)
    path = tmp_path / "noise.csv"
    path.write_text("t,theta,q,moment\n" + "\n".join(
        f"{k * 0.01:.2f}," + ",".join(f"{rng.gauss(0, 1):.6g}" for _ in range(3)) for k in range(300)) + "\n")
    code, out, err = in_process(["identify", path])
    assert "Warning" not in err and "Traceback" not in err, err
    if code == 2:
        assert len(err.strip().splitlines()) == 1, err
    else:  # a fit of noise is printed with its (poor) quality, never as a good one
        assert code == 0 and "R²(θ)" in out and "R²(θ) = 1.0" not in out, out


@pytest.mark.parametrize("link", ["loop", "dangling"])
def test_run_record_symlink_refused_before_start(tmp_path, link):
    """run --record at a symbolic link (a loop, a dangling link) is one line, exit 2, before any
    node starts (not the RuntimeError of Path.resolve on a loop)."""
    if link == "loop":
        os.symlink(tmp_path / "loop_b", tmp_path / "loop_a")
        os.symlink(tmp_path / "loop_a", tmp_path / "loop_b")
        path = tmp_path / "loop_a"
    else:
        path = tmp_path / "dangling"
        os.symlink(tmp_path / "nowhere", path)
    code, out, err = in_process(["run", "pd", "--duration", "0.5", "--record", path])
    assert code == 2, (out, err)
    assert err.count("\n") == 1 and "symbolic link" in err and str(path) in err and "Traceback" not in err


@pytest.mark.parametrize("true, message", [
    ("nan,1,1", "--true='nan,1,1' is invalid: inertia = nan must be a finite number > 0"),
    ("0,1,1", "--true='0,1,1' is invalid: inertia = 0 must be a finite number > 0"),
    ("1,inf,1", "--true='1,inf,1' is invalid: damping = inf must be a finite number"),
    ("1,1,1,-inf", "--true='1,1,1,-inf' is invalid: bias = -inf must be a finite number"),
])
def test_identify_true_values_must_be_finite(tmp_path, capsys, true, message):
    """--true nan,1,1 was taken as known parameters (errors in % of NaN): refused in one line."""
    (tmp_path / "x.csv").write_text("t,theta,q,moment\n0,0,0,0\n")
    err = one_line_error(capsys, ["identify", tmp_path / "x.csv", "--json", tmp_path / "r.json", "--true", true])
    assert message in err, err
    assert not (tmp_path / "r.json").exists()


def test_identify_a_window_of_pure_feedback_is_refused_not_a_wrong_fit(tmp_path, capsys):
    """identify sim_pd --t-start 2 (issue 17 campaign, case 1882): from the step on, the PD's
    u = 1 − 4θ − q exactly, so (I, c, k, b) are not identifiable (a one-parameter family fits
    alike; the fit gave I = 0.659 without a word). Refused in one line; the window from 1.9 s
    (holding the step) and --no-bias still give I, c, k."""
    import json

    code, out, err = in_process(["simulate", "pd", "--no-plots", "--out", tmp_path / "sim"])
    assert code == 0, err
    csv = tmp_path / "sim" / "trajectory.csv"
    err = one_line_error(capsys, ["identify", csv, "--t-start", "2"])
    assert "moment='u = -4·θ - 1·q + 1' is invalid: must not be a fixed function of θ and q" in err, err
    for extra in (["--t-start", "1.9"], ["--t-start", "2", "--no-bias"]):
        code, out, err = in_process(["identify", csv, "--json", tmp_path / "r.json", *extra])
        assert code == 0, err
        est = json.loads((tmp_path / "r.json").read_text())["estimates"]
        assert abs(est["inertia"] - 1) < 1e-3 and abs(est["damping"] - 0.5) < 1e-3 and abs(est["stiffness"] - 2) < 1e-3
