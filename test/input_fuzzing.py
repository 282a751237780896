"""Hostile inputs of every kind, each with an oracle (bench/fuzz_inputs.py, test_input_families.py).

A generator ``KINDS[kind](rng, box, refs)`` makes one case: a request (a ``pitch-sim`` command
line, a ``pitch-sim run`` stopped where its processes would start, the replay node's start-up
from its parameters) whose files it writes into the folder ``box``, and a ``check(answer)``
that knows what the answer must be. ``rng`` is a ``random.Random`` (the campaign's seeded one,
or hypothesis's ``st.randoms()`` in the tests); ``refs`` is a ``References``: the intact answers
the oracles compare with (the shipped scenarios' metrics, a recorded log's analysis, …).

Every check first applies the rules common to all commands (``basic``): exit 0, or exit 2 with
one line (argparse: its usage line and one error line); no traceback, no other exit code, no
warning on stderr. Then the kind's oracle judges an accepted answer; it returns "accepted" or
"noted" (exit 0 with a note that says what was found), or raises

* ``Wrong``: a silent wrong result: an answer that differs from the known true one without a
  note (a flag equal to its default written differently changed the metrics; an accepted value
  outside its documented range; a log with time going backwards analysed without a word; a sweep
  member reported as meeting a spec it does not meet; …);
* ``Broken``: any other broken promise (an error that is not one line, another exit code, a
  device node or FIFO replaced by a regular file, a partial file left, a refusal after work).

``execute(request)`` runs a request in this process (the campaign's worker and the tests use it);
``judge(case, answer)`` gives the verdict: refused, accepted, noted, traceback, hang, silent wrong,
other failure.
"""

import contextlib
import copy
import csv
import hashlib
import io
import json
import math
import os
import re
import stat
import sys
import traceback
import warnings
from decimal import Decimal
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
import mcap_content  # noqa: E402

VERDICTS = ("refused", "accepted", "noted", "traceback", "hang", "silent wrong", "other failure")


class Wrong(AssertionError):
    """A silent wrong result (module doc)."""


class Broken(AssertionError):
    """Another broken promise (module doc)."""


class Case:
    """One hostile input: ``request`` for ``execute``, ``check(answer)`` its oracle, ``how`` what was
    generated (for the report), ``rule`` the oracle's rule in words."""

    def __init__(self, kind, how, request, check, rule="", real=False):
        self.kind, self.how, self.request, self.check, self.rule, self.real = kind, how, request, check, rule, real

    def argv(self):
        r = self.request
        if r["mode"] == "replay":
            return ["replay", "--ros-args"] + [a for k, v in r["params"].items() for a in ("-p", f"{k}:={v}")]
        if r["mode"] == "multi":
            return [a for sub in r["requests"].values() for a in [";"] + Case("", "", sub, None).argv()][1:]
        return [str(a) for a in r["argv"]]


# --- running a request in this process ---------------------------------------------------------

class Started(Exception):
    """Raised by the stand-ins of the functions that would start ROS processes."""

    def __init__(self, what, **plan):
        super().__init__(what)
        self.what, self.plan = what, plan


def _run_loop_stub(scenario_path, **kwargs):
    text = Path(scenario_path).read_text()
    kwargs = {k: (str(v) if isinstance(v, Path) else v) for k, v in kwargs.items() if k != "stop"}
    raise Started("run_loop", params=text, **{k: v for k, v in kwargs.items() if _jsonable(v)})


def _viewer_stub(port, domain, discovery, max_rate=0.0):
    raise Started("live_view", port=port, domain=domain)


def _via_ros_stub(out, domain_id=None, progress=None, composed=False):
    raise Started("via_ros", domain_id=domain_id, composed=composed)


def _jsonable(v):
    try:
        json.dumps(v)
        return True
    except (TypeError, ValueError):
        return False


def run_cli(argv):
    """[code, stdout, stderr] of pitch-sim ``argv`` in this process; code "traceback" when an
    exception escapes, "started" (with the plan as a fourth element) when it would start ROS."""
    from unittest import mock

    from pitch_sim.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.ExitStack() as stack:
        stack.enter_context(mock.patch("pitch_sim.runs.loop.run_loop", _run_loop_stub))
        stack.enter_context(mock.patch("pitch_sim.commands.run.start_viewer", _viewer_stub))
        stack.enter_context(mock.patch("pitch_sim.studies.via_ros.compare", _via_ros_stub))
        import threading
        if threading.current_thread() is not threading.main_thread():  # (the campaign's references)
            stack.enter_context(mock.patch("signal.signal", lambda *a: None))
        stack.enter_context(contextlib.redirect_stdout(out))
        stack.enter_context(contextlib.redirect_stderr(err))
        stack.enter_context(warnings.catch_warnings())
        warnings.simplefilter("always")
        try:
            try:
                code = main([str(a) for a in argv])
            except SystemExit as exc:  # argparse's refusal
                code = exc.code
        except Started as exc:
            return ["started", out.getvalue(), err.getvalue(), {"what": exc.what, **exc.plan}]
        except BaseException:  # noqa: B902 - what escapes is what the campaign looks for
            return ["traceback", out.getvalue(), err.getvalue() + traceback.format_exc()]
    return [code, out.getvalue(), err.getvalue()]


def rcl_value(text):
    """The value rcl gives ``-p name:=text`` (its YAML typing, as pitch_sim.core.params_yaml
    models it; a leading-zero integer is octal for rcl)."""
    from pitch_sim.base.validation import ParameterError
    from pitch_sim.core import params_yaml

    if text == "":
        return ""
    try:
        return params_yaml.load(f"v: {text}", "-p")["v"]
    except ParameterError as exc:
        if "octal" in str(exc):
            return int(text.strip(), 8)
        raise


def replay_start(params):
    """The replay node's start-up without a ROS graph: its parameters typed as rcl types them,
    checked as rclpy (the declared type) and the node's table (``ros_params.coerce``) check them,
    then ``Replay.__init__``'s checks and plan. [code, plan-or-error-line, ""]."""
    from pitch_sim.base.validation import LogError, ParameterError
    from pitch_sim.core import parameters
    from pitch_sim.logs import replay_plan
    from pitch_sim.nodes.replay import type_available
    from pitch_sim.nodes.ros_params import coerce

    table = {p.name: p for p in parameters.REPLAY}
    values = {p.name: p.default for p in parameters.REPLAY}
    try:
        for name, text in params.items():
            if name not in table:
                continue  # (an undeclared override: rclpy keeps it, nothing reads it)
            p = table[name]
            try:
                value = rcl_value(text)
            except ParameterError as exc:
                raise ParameterError(name, text, str(exc)) from None
            kind = type(p.default)
            if kind is list:
                # ('[]': rcl gives an empty array no type; the node reads it as the empty list, ros_params)
                if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                    raise ParameterError(name, value, "rclpy: the type of the value is not a string array")
            elif kind is not float and type(value) is not kind:
                raise ParameterError(name, value, f"rclpy: the type of the value is not {kind.__name__}")
            values[name] = coerce(p, value)
        if not values["path"]:
            raise ParameterError("path", values["path"], "must name an MCAP log")
        replay_plan.parse_remaps(values["remap"])
        channels, remaps, messages, note = replay_plan.plan(values["path"], values["topics"], values["publish_clock"],
                                                           values["start_offset"], type_available, values["remap"])
    except (ParameterError, LogError) as exc:
        return [2, "", f"replay: error: {exc}"]
    except BaseException:  # noqa: B902
        return ["traceback", "", traceback.format_exc()]
    due = replay_plan.due(messages, values["rate"])
    digests = {}
    for lt, topic, data in messages:
        digests.setdefault(topic, hashlib.sha1())
        digests[topic].update(lt.to_bytes(8, "little", signed=True) + hashlib.sha1(data).digest())
    plan = {"channels": channels, "remaps": remaps, "count": len(messages), "note": note,
            "ordered": all(messages[i][0] <= messages[i + 1][0] for i in range(len(messages) - 1)),
            "first": messages[0][0], "last": messages[-1][0], "due_last": due[-1],
            "values": {k: v for k, v in values.items()},
            "digests": {t: d.hexdigest() for t, d in digests.items()}}
    return [0, json.dumps(plan, default=str), ""]


def execute(request):
    """The answer to one request (module doc): {"code", "out", "err", "plan"}; a "multi" request
    answers each of its requests in "parts"."""
    mode = request["mode"]
    if mode == "multi":
        parts = {name: execute(r) for name, r in request["requests"].items()}
        codes = [p["code"] for p in parts.values()]
        return {"code": "traceback" if "traceback" in codes else 0, "parts": parts,
                "out": "".join(p["out"] for p in parts.values()), "err": "".join(p["err"] for p in parts.values())}
    if mode == "replay":
        code, out, err = replay_start(request["params"])
        return {"code": code, "out": out, "err": err, "plan": json.loads(out) if code == 0 else None}
    got = run_cli(request["argv"])
    return {"code": got[0], "out": got[1], "err": got[2], "plan": got[3] if len(got) > 3 else None}


# --- the rules every answer follows ------------------------------------------------------------

TRACEBACK = "Traceback (most recent call last)"
WARNING = re.compile(r"\b\w*Warning\b: ")


def judge(case, answer):
    """(verdict, detail) of ``answer`` (None: no answer in time) to ``case``."""
    if answer is None:
        return "hang", "no answer within the timeout"
    text = f"{answer.get('out', '')}{answer.get('err', '')}"
    if answer["code"] == "traceback" or TRACEBACK in text:
        for name, part in (answer.get("parts") or {}).items():
            if part["code"] == "traceback" or TRACEBACK in part["out"] + part["err"]:
                return "traceback", f"({name}) " + (part["err"] + part["out"])[-2500:]
        return "traceback", answer["err"][-2500:]
    if answer["code"] == "died":
        return "other failure", answer["err"][-1500:]
    if answer.get("leftover"):
        return "other failure", f"processes left running after the command ended: {answer['leftover']}"
    try:
        verdict = case.check(answer)
    except Wrong as exc:
        return "silent wrong", str(exc)[:2500]
    except Broken as exc:
        return "other failure", str(exc)[:2500]
    assert verdict in ("refused", "accepted", "noted"), verdict
    return verdict, ""


def basic(answer, command, must_name=None):
    """"refused" for a one-line refusal, None for exit 0 (the oracle goes on); Broken otherwise.
    ``must_name``: a text the refusal must contain (the path of an output, the file read)."""
    code, err = answer["code"], answer["err"]
    lines = [line for line in err.strip().splitlines() if line.strip()]
    if code == 2:
        if command == "replay":
            ok = len(lines) == 1 and lines[0].startswith("replay: error: ")
        else:
            ok = (len(lines) == 1 and lines[0].startswith(f"pitch-sim {command}: error: ")) or (
                len(lines) >= 2 and lines[0].startswith("usage: ") and lines[-1].startswith(f"pitch-sim {command}: error: ")
                and sum("error:" in line for line in lines) == 1)
        if not ok:
            raise Broken(f"exit 2 without one error line: {err[-1500:]!r}")
        if must_name and must_name not in err:
            raise Broken(f"the refusal does not name {must_name}: {err.strip()!r}")
        return "refused"
    if code == "started":
        return None
    if code != 0:
        raise Broken(f"exit {code}: {err[-1500:]}")
    if WARNING.search(err):
        raise Broken(f"exit 0 with a warning on stderr: {err[-1000:]}")
    return None


def refused_or(answer, command, oracle, must_name=None):
    v = basic(answer, command, must_name)
    return v if v else oracle()


def same_number(a, b, rel=0.0, abs_tol=0.0):
    if a is None or b is None:
        return a is b
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str):
        return a == b
    a, b = float(a), float(b)
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b or abs(a - b) <= max(rel * max(abs(a), abs(b)), abs_tol)


def metric_differences(got, want, rel=0.0, abs_tol=0.0, skip=("final_value_note",)):
    """[(name, got, want)] of the metrics that differ."""
    return [(k, got.get(k), v) for k, v in want.items()
            if k not in skip and not same_number(got.get(k), v, rel, abs_tol)]


def non_finite_metrics(metrics):
    return [k for k, v in metrics.items() if isinstance(v, float) and not math.isfinite(v)]


# --- files the commands write -----------------------------------------------------------------

def complete_file(path):
    """None when ``path`` is a whole output of its kind, else what is wrong."""
    path = Path(path)
    try:
        info = path.lstat()
    except OSError as exc:
        return f"{path}: {exc.strerror}"
    if not stat.S_ISREG(info.st_mode):
        return f"{path} is not a regular file (mode {oct(info.st_mode)})"
    data = path.read_bytes()
    name = path.name
    try:
        if name.endswith(".png"):
            if not (data.startswith(b"\x89PNG\r\n\x1a\n") and data.endswith(b"IEND\xaeB`\x82")):
                return f"{path} is not a whole PNG ({len(data)} bytes)"
        elif name.endswith(".svg"):
            import xml.etree.ElementTree as ET
            ET.fromstring(data)
        elif name.endswith(".json"):
            json.loads(data)
        elif name.endswith(".csv"):
            text = data.decode()
            if not text.endswith("\n"):
                return f"{path} does not end with a newline"
            rows = list(csv.reader(io.StringIO(text)))
            if rows and any(len(r) != len(rows[0]) for r in rows):
                return f"{path} has rows of different lengths"
        elif name.endswith(".xml"):
            import xml.etree.ElementTree as ET
            ET.fromstring(data)
    except Exception as exc:  # noqa: BLE001 - any parse failure is a broken file
        return f"{path} does not parse: {type(exc).__name__}: {exc}"
    return None


def written(out_text):
    """The paths a command reported as written ("wrote PATH")."""
    return [line[len("wrote "):].strip() for line in out_text.splitlines() if line.startswith("wrote ")]


def check_written(answer):
    """Every reported output whole; no partial file beside them."""
    for path in written(answer["out"]):
        problem = complete_file(path)
        if problem:
            raise Broken(f"reported written but {problem}")
    for folder in {str(Path(p).parent) for p in written(answer["out"])}:
        for p in Path(folder).glob(".*.partial-*"):
            raise Broken(f"partial file left: {p}")


def read_table(path):
    """{column: np.array} of a CSV with a header (numbers; text columns kept as str arrays)."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], rows[1:]
    out = {}
    for i, name in enumerate(head):
        col = [r[i] for r in body]
        try:
            out[name] = np.array([float(v) for v in col])
        except ValueError:
            out[name] = np.array(col)
    return out


# --- number spellings ---------------------------------------------------------------------------

def spellings(value, integer=False):
    """Other ways to write ``value`` that mean exactly it on a command line (Python's float/int)."""
    if integer:
        v = int(value)
        return [str(v), f"+{v}" if v >= 0 else str(v), f"0{v}" if v >= 0 else str(v), f" {v} ", f"{v}\t"]
    v = float(value)
    if math.isinf(v):
        return ["inf", "Infinity", "INF", "+inf", "infinity"] if v > 0 else ["-inf", "-Infinity", "-INF"]
    out = [repr(v), f"{v:.16e}", f"{v:.17g}", f" {v!r} ", repr(v).upper()]
    d = Decimal(repr(v))
    for shift in (-3, 1, 5):
        out.append(f"{format(d.scaleb(shift), 'f')}e{-shift}")
    if v >= 0:
        out += [f"+{v!r}", f"00{v!r}"]
    if v == int(v) and abs(v) < 1e15:
        out += [f"{int(v)}", f"{int(v)}.", f"{int(v)}.000"]
    return out


HOSTILE = ["0", "-0", "-1", "1e-9", "1e-300", "1e308", "-1e308", "nan", "inf", "-inf", "abc", "", " ", "1,2",
           "0x10", "1_000", "010", "1:30", "true", "2.5", "3", "100", "1e6", "9" * 30, "-", "e", "1e", "--", "☃",
           "5e-324", "-5e-324", "1e400", "4.9e-324", "NaN", "+nan", "0.0.1", "1e-320", "1\x00", "٣"]


def parameter_table():
    """{(node, name): Param} of the plant and controller tables."""
    from pitch_sim.core import parameters
    return {**{("plant", p.name): p for p in parameters.PLANT},
            **{("controller", p.name): p for p in parameters.CONTROLLER}}


def in_range(param, value):
    try:
        v = float(value)
    except (TypeError, ValueError):
        return False
    if math.isnan(v):
        return False
    if math.isinf(v) and not math.isinf(param.high):
        return False
    return param.low <= v <= param.high


def python_number(text, integer):
    """What argparse makes of ``text`` (int() or float()), or None when it refuses it."""
    try:
        return int(text) if integer else float(text)
    except (ValueError, TypeError):
        return None


# --- the references the oracles compare with ----------------------------------------------------

SCENARIOS = ("pd", "pd_noisy", "validation", "step_c0.5", "step_c2", "pd_track")


class References:
    """Intact answers, computed once (lazily) in ``folder`` by the same command lines."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._sim, self._cache = {}, {}
        self.mounts = None  # Mounts (a read-only and full tmpfs), when the campaign made them

    _lock = __import__("threading").RLock()  # (run_cli redirects this process's stdout: one at a time)

    def cached(self, key, make):
        with self._lock:
            if key not in self._cache:
                self._cache[key] = make()
            return self._cache[key]

    def simulate(self, scenario):
        """(metrics.json dict, trajectory table) of ``pitch-sim simulate SCENARIO``."""
        def make():
            out = self.folder / f"sim_{scenario}"
            code, _, err = run_cli(["simulate", scenario, "--no-plots", "--out", out])[:3]
            assert code == 0, err
            return json.loads((out / "metrics.json").read_text()), read_table(out / "trajectory.csv")
        return self.cached(("sim", scenario), make)

    def scenario(self, name):
        from pitch_sim.base.resources import config_path
        from pitch_sim.core.scenario import Scenario
        return self.cached(("scenario", name), lambda: Scenario.from_yaml(config_path(name)))

    def base(self):
        """The intact content of the fuzzed logs: 3 s of the pd scenario (past the step at 2 s)."""
        def make():
            s = copy.deepcopy(self.scenario("pd"))
            s.duration = 3.0
            return mcap_content.Base(s)
        return self.cached("base", make)

    def log(self):
        """(path, written) of the intact log, and its analyze/identify answers."""
        def make():
            path = self.folder / "intact.mcap"
            wrote = mcap_content.write(path, self.base(), mcap_content.Log(self.base()))
            return path, wrote
        return self.cached("log", make)

    def analyzed(self):
        def make():
            path, _ = self.log()
            out = self.folder / "intact_analyze"
            code, stdout, err = run_cli(["analyze", path, "--no-plots", "--out", out])[:3]
            assert code == 0, err
            return json.loads((out / "metrics.json").read_text()), stdout
        return self.cached("analyzed", make)

    def identified(self, window=("1.9", "2.4")):
        def make():
            path, _ = self.log()
            out = self.folder / f"intact_identify_{'_'.join(window)}.json"
            code, stdout, err = run_cli(["identify", path, "--t-start", window[0], "--t-end", window[1],
                                         "--json", out])[:3]
            assert code == 0, err
            return json.loads(out.read_text()), stdout
        return self.cached(("identified", window), make)

    def sweep(self, scenario, extra=()):
        def make():
            out = self.folder / f"sweep_{scenario}_{len(self._cache)}"
            argv = ["sweep", scenario, "--duration", "3", "--no-plots", "--out", out, "--scheduler", "sync", *extra]
            code, _, err = run_cli(argv)[:3]
            assert code == 0, err
            return read_table(out / "members.csv"), json.loads((out / "summary.json").read_text())
        return self.cached(("sweep", scenario, tuple(extra)), make)


# --- kind: simulate flags -------------------------------------------------------------------

def simulate_flags():
    """[(flag, node, name, integer)] of simulate's (and run's) scenario overrides."""
    from pitch_sim.commands.simulate import OVERRIDES
    table = parameter_table()
    out = []
    for flag, (node, name) in OVERRIDES.items():
        if flag == "input":
            continue
        p = table[(node, name)]
        out.append((f"--{flag.replace('_', '-')}", node, name, isinstance(p.default, int) and not isinstance(p.default, bool)))
    return out


#: Sensible boxes for random valid values (inside the documented ranges): a run stays small.
SENSIBLE = {"inertia": (0.2, 5), "damping": (0, 3), "stiffness": (0.5, 10), "dt": (2e-4, 0.02), "duration": (0.5, 8),
            "theta0": (-1, 1), "q0": (-2, 2), "input.time": (0, 4), "input.magnitude": (-3, 3), "kp": (0, 20),
            "kd": (0, 8), "theta_ref": (-1, 1), "moment_limit": (0.5, 10), "feedforward_stiffness": (-2, 5),
            "ki": (0, 2), "seed": (0, 1000), "sensor.theta_noise": (0, 0.01), "sensor.q_noise": (0, 0.05),
            "sensor.q_bias": (-0.05, 0.05), "sensor.q_bias_walk": (0, 1e-3), "sensor.quantization": (0, 0.01),
            "sensor.delay_steps": (0, 20), "actuator.delay_steps": (0, 20), "actuator.time_constant": (0, 0.05),
            "actuator.rate_limit": (1, 200), "air.gust_intensity": (0, 3), "air.gust_length": (1, 1000),
            "air.airspeed": (5, 60), "air.gust_moment": (-1, 1), "air.moment_noise": (0, 0.1)}


def sensible_value(rng, name, integer):
    lo, hi = SENSIBLE.get(name, (0, 1))
    if integer:
        return str(rng.randint(int(lo), int(hi)))
    return repr(round(rng.uniform(lo, hi), rng.choice([1, 3, 6, 12])))


def reference_parameters(refs, scenario):
    """{(node, name): value} the scenario runs with (its metrics.json echo; the table's defaults for
    the rest)."""
    metrics, _ = refs.simulate(scenario)
    values = {key: p.default for key, p in parameter_table().items()}
    for node in ("plant", "controller"):
        for name, v in (metrics["parameters"][node] or {}).items():
            values[(node, name)] = v
    return values


def check_simulation(answer, out, given, refs, scenario, plots, same=False):
    """The oracle of an accepted ``simulate`` (and ``run --out``): outputs whole, every given
    value echoed and in its range, metrics finite, the independent metric checks, and with
    ``same`` (flags equal to the defaults) the reference's metrics and trajectory."""
    check_written(answer)
    out = Path(out)
    summary = json.loads((out / "metrics.json").read_text())
    metrics, params = summary["metrics"], summary["parameters"]
    table = parameter_table()
    for (node, name), value in given.items():
        echoed = (params.get(node) or {}).get(name)
        if not in_range(table[(node, name)], value):
            raise Wrong(f"accepted {name}={value!r}, outside its documented range "
                        f"[{table[(node, name)].low:g}, {table[(node, name)].high:g}]")
        if echoed is None and node == "controller" and params.get("controller") is None:
            continue  # (an open-loop scenario: no controller to override; checked below)
        if echoed is None and name not in (params.get(node) or {}) and same_number(table[(node, name)].default, value):
            continue  # (a flight-model parameter at its default is not listed)
        if echoed is None and name.startswith("input.") and params["plant"].get("input.type") == "none":
            continue  # (the input's time and magnitude of a scenario without input: unused, as for the nodes)
        if not same_number(echoed, float(value)):
            raise Wrong(f"{name}={value!r} given, but metrics.json says it ran with {echoed!r}")
    if any(node == "controller" for node, _ in given) and params.get("controller") is None:
        raise Wrong(f"controller flags {sorted(n for k, n in given if k == 'controller')} given to the open-loop "
                    "scenario and ignored without a word")
    bad = non_finite_metrics(metrics)
    if bad:
        raise Wrong(f"exit 0 with non-finite metrics {bad}: {[metrics[k] for k in bad]}")
    traj = read_table(out / "trajectory.csv")
    p = params["plant"]
    steps = int(round(p["duration"] / p["dt"])) if p["duration"] > 0 else None
    if steps is not None and traj["t"].size not in (steps + 1, steps + 2, steps):
        raise Wrong(f"trajectory.csv has {traj['t'].size} rows for duration {p['duration']} / dt {p['dt']}")
    if plots:
        for name in ("response.png", "phase.png"):
            if not (out / name).exists():
                raise Broken(f"figures on, but no {name}")
    independent_metrics(metrics, traj, p, params.get("controller"))
    if same:
        ref_metrics, ref_traj = refs.simulate(scenario)
        diff = metric_differences(metrics, ref_metrics["metrics"])
        if diff:
            raise Wrong(f"the defaults written differently changed the metrics: {diff[:4]}")
        for col in ("theta", "q", "moment"):
            if not np.array_equal(traj[col], ref_traj[col]):
                raise Wrong(f"the defaults written differently changed trajectory.csv column {col}")
    return "noted" if metrics.get("not_applicable") else "accepted"


def independent_metrics(m, traj, plant, controller):
    """Overshoot, y_initial, effort_max and the IAE recomputed from trajectory.csv by the
    definitions of response.metrics; the model's final value against the loop's DC gain."""
    from pitch_sim.core import flight
    from pitch_sim.core.inputs import TIME_EPS
    if not m.get("step") or m.get("not_applicable") or plant.get("input.type") != "step":
        return
    t, y, u = traj["t"], traj["theta"], traj["moment"]
    t_step = plant["input.time"]
    if not (t[0] <= t_step < t[-1]):
        return
    w = t >= t_step - TIME_EPS  # (the step's own rule: t ≥ time − TIME_EPS is on)
    y0 = float(np.interp(t_step, t, y))
    yf = m["y_final"]
    if yf is None:
        return
    delta = yf - m["y_initial"]
    if not same_number(m["y_initial"], y0, rel=1e-9, abs_tol=1e-12):
        raise Wrong(f"y_initial {m['y_initial']!r} but θ at the step (t = {t_step}) is {y0!r}")
    if abs(delta) > 1e-9:
        s = math.copysign(1.0, delta)
        os_ = 100.0 * max(0.0, float(np.max(s * (y[w] - yf)))) / abs(delta)
        if m["overshoot"] is not None and not same_number(m["overshoot"], os_, rel=1e-6, abs_tol=1e-9):
            raise Wrong(f"overshoot {m['overshoot']!r} % but the trajectory gives {os_!r} %")
    extras = any(plant.get(n, d) != d for n, d in flight.defaults().items() if n != "seed")
    if m.get("effort_max") is not None and not extras:
        command = u - plant["input.magnitude"] * (t >= t_step - TIME_EPS) if controller else u
        em = float(np.max(np.abs(command[w])))
        if not same_number(m["effort_max"], em, rel=1e-9, abs_tol=1e-9):
            raise Wrong(f"effort_max {m['effort_max']!r} but max |u| after the step is {em!r}")
    if m.get("final_value_source") == "model" and not extras and plant.get("control_period", 1) == 1:
        U0, k = plant["input.magnitude"], plant["stiffness"]
        if controller:
            if controller.get("ki", 0) or math.isfinite(controller.get("moment_limit", math.inf)):
                return
            kp, kff, ref = controller["kp"], controller.get("feedforward_stiffness", 0.0), controller["theta_ref"]
            want = (U0 + (kp + kff) * ref) / (k + kp) if k + kp else None
        else:
            want = U0 / k if k else None
        if want is not None and not same_number(yf, want, rel=1e-9, abs_tol=1e-12):
            raise Wrong(f"θ_final {yf!r} from the model, but the loop's DC gain gives {want!r}")


def gen_simulate_flags(rng, box, refs, command="simulate"):
    """A shipped scenario (pd, pd_noisy, validation, step_c0.5, step_c2, pd_track) and 1–4 of its
    override flags (the flight models' too): the defaults written otherwise (repr, exponent, signs,
    leading zeros, spaces, a shifted decimal point), random valid values, or hostile tokens (nan,
    ±inf, 1e308, 5e-324, 010, 1:30, 1_000, 0x10, empty, text, 30 nines, …); figures on for 20 %."""
    scenario = rng.choice(SCENARIOS)
    flags = simulate_flags()
    mode = rng.choices(["same", "valid", "hostile"], [3, 4, 3])[0]
    plots = rng.random() < 0.2
    out = box / "o"
    argv = [command, scenario, "--out", out] + ([] if plots else ["--no-plots"])
    defaults = reference_parameters(refs, scenario)
    given, how = {}, []
    if mode == "same" and _open_loop(refs, scenario):  # (a controller flag closes an open loop: no default)
        flags = [f for f in flags if f[1] == "plant"]
    for flag, node, name, integer in rng.sample(flags, rng.randint(1, 4)):
        if mode == "same":
            text = rng.choice(spellings(defaults[(node, name)], integer))
        elif mode == "valid":
            text = sensible_value(rng, name, integer)
        else:
            text = rng.choice(HOSTILE) if rng.random() < 0.7 else sensible_value(rng, name, integer)
        number = python_number(text, integer)
        if number is not None:
            given[(node, name)] = number
        argv += [flag, text]
        how.append(f"{flag} {text!r}")
    if mode != "same" and "duration" not in {n for _, n in given} and rng.random() < 0.5:
        text = rng.choice(["0.5", "1", "2.5", "1e-300", "3"])
        argv += ["--duration", text]
        given[("plant", "duration")] = float(text)
        how.append(f"--duration {text}")
    rule = ("the defaults written otherwise: the reference's metrics and trajectory.csv columns, bit for bit (a refusal "
            "is wrong); any accepted value: echoed in metrics.json exactly, inside its documented range; metrics "
            "finite; y_initial, overshoot and effort_max as recomputed from trajectory.csv by response.metrics' "
            "definitions; a model θ_final equal to the loop's DC gain (U0 + (Kp + k_ff)·θ_ref)/(k + Kp) (plain "
            "PD or open loop, no flight models); the figures whole when on")

    def check(answer):
        v = basic(answer, command)
        if v == "refused" and mode == "same":
            raise Wrong(f"the defaults written differently were refused: {answer['err'].strip()}")
        return v or check_simulation(answer, out, given, refs, scenario, plots, same=(mode == "same"))
    return Case(command + " flags", f"{mode}: {scenario} " + " ".join(how) + (" (figures)" if plots else ""),
                {"mode": "cli", "argv": argv}, check, rule)


def _open_loop(refs, scenario):
    return refs.simulate(scenario)[0]["parameters"]["controller"] is None


# --- kind: run flags (refused up front, or stopped where the processes would start) ------------

STALL = 30.0  # s without a new state before pitch-sim run gives a run up (runs.plan.STALL)


def gen_run_flags(rng, box, refs):
    """simulate's flags plus run's own; the command is stopped where it would start processes
    (``runs.loop.run_loop``, live_view), so only the refusals up front and the plan are judged."""
    case = gen_simulate_flags(rng, box, refs, command="run")
    argv = case.request["argv"]
    extra, how = {}, []
    for flag in rng.sample(["--domain", "--mode", "--real-time-factor", "--timeout", "--record", "--no-record",
                            "--composed", "--live", "--discovery", "--external"], rng.randint(1, 4)):
        if flag in ("--no-record", "--composed"):
            argv.append(flag)
            extra[flag] = True
            how.append(flag)
            continue
        pools = {"--domain": ["-1", "233", "1e3", "abc", "0", "232", "56", "", "57.0"],
                 "--mode": ["lockstep", "realtime", "LOCKSTEP", "paced", ""],
                 "--real-time-factor": HOSTILE + ["1e-14", "1e-6", "1", "0", "1e6", "1e7", "0.5", "1e-3"],
                 "--timeout": HOSTILE + ["0.01", "1e-9", "1e9", "600"],
                 "--record": [str(box / "x.mcap"), str(box), str(box / "file"), str(box / "file" / "x.mcap"),
                              "/proc/fz17_nope/x.mcap", "", str(box / ("a" * 300) / "x.mcap")],
                 "--live": ["0", "65536", "-1", "8765", "abc"],
                 "--discovery": ["localhost", "subnet", "lan", ""],
                 "--external": ["pd_controller", "recorder", "plant", "bogus", "pd_controller,pd_controller", ",", ""]}
        text = rng.choice(pools[flag])
        argv += [flag, text]
        extra[flag] = text
        how.append(f"{flag} {text!r}")
    (box / "file").write_text("x")

    def check(answer):
        if answer["code"] != "started":
            if answer["code"] == 0:
                raise Broken("pitch-sim run exited 0 without starting its processes")
            return basic(answer, "run")
        return check_run_plan(answer, extra, case, refs)
    return Case("run flags", case.how + " " + " ".join(how), case.request, check,
                "refused up front in one line, or the plan the processes get holds every given value and can run "
                f"(a step period dt/real_time_factor over the {STALL:g} s stall limit fails after the start)")


def check_run_plan(answer, extra, case, refs):
    import yaml
    plan = answer["plan"]
    if plan["what"] == "live_view":
        return "accepted"
    doc = yaml.safe_load(plan["params"])
    sections = {k.split("/")[-1]: (v or {}).get("ros__parameters", {}) for k, v in doc.items()}
    plant = sections.get("plant", {})

    def flat(d, prefix=""):
        out = {}
        for k, v in d.items():
            if isinstance(v, dict):
                out.update(flat(v, f"{prefix}{k}."))
            else:
                out[f"{prefix}{k}"] = v
        return out
    values = {"plant": flat(plant), "controller": flat(sections.get("pd_controller", {}))}
    table = parameter_table()
    given = _given_of(case)
    for (node, name), value in given.items():
        if not in_range(table[(node, name)], value):
            raise Wrong(f"run started with {name}={value!r}, outside its documented range")
        got = values[node].get(name)
        if got is None and same_number(table[(node, name)].default, value):
            continue  # (a value equal to the table's default may be left out of the file)
        if not same_number(got, float(value)):
            raise Wrong(f"{name}={value!r} given, but the params file the nodes get says {got!r}")
    if "--timeout" in extra:
        t = python_number(extra["--timeout"], False)
        if plan.get("timeout") != t and not (t is not None and math.isnan(t)):
            raise Wrong(f"--timeout {extra['--timeout']} given, the run got timeout={plan.get('timeout')!r}")
        if t is not None and not (math.isfinite(t) and t > 0):
            raise Wrong(f"run started with --timeout {extra['--timeout']}")
    rtf = (plan.get("extra_plant_params") or {}).get("real_time_factor")
    dt = values["plant"].get("dt", 0.001)
    mode = (plan.get("extra_plant_params") or {}).get("mode", values["plant"].get("mode", "lockstep"))
    if rtf is not None and not (0 <= rtf <= 1e6):
        raise Wrong(f"run started with real_time_factor={rtf!r}, outside [0, 1e6]")
    if (rtf or mode == "realtime") and rtf != 0:
        period = dt / (rtf if rtf else 1.0)
        if period > STALL:
            raise Broken(f"run started with a step period of {period:g} s wall (dt {dt:g} s / real_time_factor "
                         f"{rtf!r}): over the {STALL:g} s stall limit, it can only fail after the start")
    if "--record" in extra and "--no-record" in extra and extra["--record"]:
        raise Wrong("run started with both --record and --no-record")
    if "--record" in extra and extra["--record"] and "--no-record" not in extra:
        if plan.get("record") != extra["--record"] and "recorder" not in str(extra.get("--external", "")):
            raise Wrong(f"--record {extra['--record']} given, the recorder writes {plan.get('record')!r}")
        target = Path(extra["--record"])
        if target.exists():
            raise Wrong(f"run started recording onto the existing {target}")
    domain = plan.get("domain_id")
    if domain is None or not 0 <= int(domain) <= 232:
        raise Wrong(f"run started on ROS_DOMAIN_ID {domain!r}")
    if "--domain" in extra and python_number(extra["--domain"], True) not in (None, domain):
        raise Wrong(f"--domain {extra['--domain']} given, the run uses {domain}")
    return "accepted"


def _given_of(case):
    """{(node, name): number} of the scenario flags on a case's command line."""
    flags = {flag: (node, name, integer) for flag, node, name, integer in simulate_flags()}
    argv = case.argv()
    out = {}
    for i, a in enumerate(argv[:-1]):
        if a in flags:
            node, name, integer = flags[a]
            n = python_number(argv[i + 1], integer)
            if n is not None:
                out[(node, name)] = n
    return out


def gen_run_real(rng, box, refs, domain):
    """A real ``pitch-sim run`` (a few per campaign): short, on ``domain``, its self-check judged."""
    what = rng.choice(["flags", "flags", "yaml equivalent", "yaml !!str", "figures"])
    argv = ["run", "pd", "--domain", str(domain), "--duration", rng.choice(["2.5", "3"]), "--timeout", "120"]
    how = what
    if what == "flags":
        for flag, value in rng.sample([("--kp", sensible_value(rng, "kp", False)), ("--kd", sensible_value(rng, "kd", False)),
                                       ("--inertia", "1.5"), ("--input-time", "1")], 2):
            argv += [flag, value]
            how += f" {flag} {value}"
    elif what.startswith("yaml"):
        text = (ROOT / "config" / "pd.yaml").read_text()
        text = text.replace("kp: 4.0", "kp: !!str 4" if what == "yaml !!str" else "kp: 4.0e0  # spelled otherwise")
        text = text.replace("damping: 0.5", "damping: .5")
        (box / "s.yaml").write_text(text)
        argv[1] = str(box / "s.yaml")
    argv += ["--no-record"] if rng.random() < 0.5 else ["--record", str(box / "r.mcap")]
    if what == "figures":
        argv += ["--out", str(box / "o")]

    def check(answer):
        v = basic(answer, "run")
        if v:
            if what == "yaml !!str":
                return v
            raise Wrong(f"a valid run was refused: {answer['err'].strip()}")
        m = re.search(r"max \|θ_ros − θ_offline\| = (\S+) rad over (\d+) states", answer["out"])
        if not m:
            raise Broken("exit 0 without the self-check line")
        if float(m.group(1)) > 1e-9:
            raise Wrong(f"the lockstep run differs from the offline engine by {m.group(1)} rad")
        if "--record" in argv and not Path(argv[argv.index("--record") + 1]).stat().st_size:
            raise Wrong("recorded log is empty")
        if what == "yaml !!str":
            raise Wrong("kp: !!str 4 was run (the pd_controller node refuses a string kp: one file, two meanings)")
        check_written(answer)
        return "accepted"
    return Case("run flags", f"real run: {how}", {"mode": "process", "argv": argv, "domain": domain, "timeout": 180},
                check, "a real run: exit 0 with a 0-rad self-check and whole outputs, or one line; no process left",
                real=True)


# --- kind: analyze flags -----------------------------------------------------------------------

def gen_analyze_flags(rng, box, refs):
    """--scenario, --t-step, --namespace, --compare, LOG@NS on the intact log; figures on for some."""
    log, _ = refs.log()
    ref, _ = refs.analyzed()
    plots = rng.random() < 0.2
    out = box / "a"
    logs = [str(log)]
    opts = ["--out", str(out)] + ([] if plots else ["--no-plots"])
    c = {"refuse": False, "maybe_refuse": False, "not_model": False, "t_step": None, "compare": False}
    how = []
    chosen = rng.sample(["--scenario", "--t-step", "--namespace", "--compare", "@ns"], rng.randint(1, 2))
    chosen.sort(key=lambda f: f == "@ns")  # (LOG@NS applies to the log(s) --compare may have set)
    for flag in chosen:
        if flag == "--scenario":
            choice = rng.choice(["pd", "pd path", "pd reordered", "k5", "I2", "kp4.5", "step_c0.5", "validation",
                                 "missing", "pd_noisy", "dir", "empty"])
            value = choice
            if choice == "pd path":
                value = str(box / "pd_copy.yaml")
                Path(value).write_text(refs.base().yaml)
            elif choice == "pd reordered":
                value = str(box / "pd_re.yaml")
                Path(value).write_text("# the same scenario, keys in another order\n" + _reordered(refs.base().yaml))
            elif choice in ("k5", "I2", "kp4.5"):
                old, new = {"k5": ("stiffness: 2.0", "stiffness: 5.0"), "I2": ("inertia: 1.0", "inertia: 2.0"),
                            "kp4.5": ("kp: 4.0", "kp: 4.5")}[choice]
                value = str(box / f"{choice}.yaml")
                Path(value).write_text(refs.base().yaml.replace(old, new))
                c["not_model"] = True
            elif choice in ("step_c0.5", "validation", "pd_noisy"):
                c["not_model"] = True
            elif choice in ("missing", "dir"):
                value = str(box / "nope.yaml") if choice == "missing" else str(box)
                c["refuse"] = True
            elif choice == "empty":
                value = str(box / "empty.yaml")
                Path(value).write_text("")
                c["maybe_refuse"] = c["not_model"] = True
            opts += ["--scenario", value]
            how.append(f"--scenario {choice}")
        elif flag == "--t-step":
            kind = rng.choice(["same", "same", "valid", "hostile"])
            value = rng.choice(spellings(2.0)) if kind == "same" else (
                repr(round(rng.uniform(0.5, 2.9), 3)) if kind == "valid" else rng.choice(HOSTILE + ["3", "2.9999", "-5"]))
            opts += ["--t-step", value]
            how.append(f"--t-step {value!r}")
            number = python_number(value, False)
            if number is None:
                c["refuse"] = True
            else:
                c["t_step"] = number
                if not 0 <= number < 3:
                    c["refuse_or_na"] = True
        elif flag == "--namespace":
            value = rng.choice(["/", "", "uav1", "/uav1", "//", "!!", " ", "/pitch"])
            opts += ["--namespace", value]
            how.append(f"--namespace {value!r}")
            if value in ("uav1", "/uav1", "/pitch"):
                c["namespace_missing"] = True
            elif value != "/":
                c["maybe_refuse"] = True
        elif flag == "--compare":
            other = rng.choice([str(log), str(log) + "@/", str(box / "nope.mcap"), str(log) + "@uav1"])
            logs = ["--compare", str(log), other]
            how.append(f"--compare LOG {Path(other).name}")
            c["compare"] = True
            if "nope" in other or "uav1" in other:
                c["refuse"] = True
        else:
            suffix = rng.choice(["@/", "@uav1", "@", "@/uav1/", "@!!"])
            logs = [a + suffix if a == str(log) else a for a in logs]
            how.append(f"LOG{suffix}")
            if suffix in ("@uav1", "@/uav1/"):
                c["refuse"] = True
            elif suffix != "@/":
                c["maybe_refuse"] = True
            if suffix in ("@/", "@uav1", "@/uav1/"):
                c["own_namespace"] = True  # (LOG@NS chooses that file's loop over --namespace)
    if c.get("namespace_missing"):
        if c.get("own_namespace") and not c["compare"]:
            pass
        elif c["compare"]:
            c["maybe_refuse"] = True
        else:
            c["refuse"] = True
    argv = ["analyze"] + logs + opts
    valid = not (c["refuse"] or c["maybe_refuse"] or c.get("refuse_or_na"))

    def check(answer):
        v = basic(answer, "analyze")
        if v:
            if valid and not c["not_model"]:
                raise Broken(f"refused a valid request: {answer['err'].strip()}")
            return v
        if c["refuse"]:
            raise Wrong(f"exit 0 for {' '.join(how)}, which names no log, loop or file there is")
        check_written(answer)
        if c["compare"]:
            data = json.loads((out / "compare.json").read_text())
            nonzero = {k: v for k, v in data["difference_b_minus_a"].items() if v not in (0, 0.0, None)}
            if nonzero:
                raise Wrong(f"a log compared with itself differs: {nonzero}")
            return "accepted"
        summary = json.loads((out / "metrics.json").read_text())
        m = summary["metrics"]
        noted = (bool(set(summary["notes"]) - set(ref["notes"])) or m.get("not_applicable")
                 or m.get("final_value_note") != ref["metrics"]["final_value_note"])
        bad = non_finite_metrics(m)
        if bad:
            raise Wrong(f"non-finite metrics {bad}")
        if plots and not (out / "response.png").exists():
            raise Broken("figures on, but no response.png")
        if c["t_step"] is not None and not same_number(summary["t_step"], c["t_step"]):
            raise Wrong(f"--t-step {c['t_step']!r} given, the analysis used {summary['t_step']!r}")
        if c.get("refuse_or_na") and not m.get("not_applicable"):
            raise Wrong(f"--t-step {c['t_step']!r} is outside the data (0 … 3 s) but metrics were given without a note")
        if c["not_model"]:
            if m["final_value_source"] == "model":
                raise Wrong(f"{' '.join(how)}: θ_final {m['y_final']:.6g} taken from a scenario the log was not "
                            "flown with (the model), without a note")
            return "noted"
        if c["t_step"] in (None, 2.0):
            diff = metric_differences(m, ref["metrics"])
            if diff:
                raise Wrong(f"{' '.join(how)} changed the metrics of the intact log: {diff[:4]}")
        return "noted" if noted else "accepted"
    return Case("analyze flags", " ".join(how) + (" (figures)" if plots else ""), {"mode": "cli", "argv": argv}, check,
                "the recorded scenario given again, the default step spelled otherwise, / as namespace: the intact "
                "metrics; a scenario the log was not flown with: no model final value; a missing loop or file: "
                "refused; a step outside the data: refused or not applicable")


def _reordered(yaml_text):
    import yaml
    doc = yaml.safe_load(yaml_text)
    out = {}
    for section in reversed(list(doc)):
        params = doc[section]["ros__parameters"]
        out[section] = {"ros__parameters": dict(reversed(list(params.items())))}
    return yaml.safe_dump(out, sort_keys=False, default_flow_style=None)


# --- kind: identify flags ----------------------------------------------------------------------

TRUTH = {"inertia": 1.0, "damping": 0.5, "stiffness": 2.0, "bias": 0.0}


def check_estimates(data, truth, rel=1e-3, what="noise-free data"):
    """The fitted I, c, k (and b) of ``data`` (identify's JSON) against ``truth``."""
    for name, want in truth.items():
        if name == "bias" and not data.get("bias_fitted", True):
            continue
        got = data["estimates"].get(name)
        if got is None or not math.isfinite(got):
            raise Wrong(f"{name} estimate {got!r}")
        scale = max(abs(want), 0.05 * max(abs(truth["inertia"]), abs(truth["stiffness"]), 1e-12))
        if abs(got - want) > rel * scale:
            se = data["standard_errors"].get(name, 0.0) or 0.0
            raise Wrong(f"{name} = {got:.6g} ± {se:.2g} from {what} of {name} = {want:g}")


def gen_identify_flags(rng, box, refs):
    """--t-start/--t-end, --true, --no-bias, --namespace, --json/--plot on the engine's pd trajectory."""
    refs.simulate("pd")
    csv_path = refs.folder / "sim_pd" / "trajectory.csv"
    if rng.random() < 0.25:
        csv_path = refs.log()[0]
    js = box / "r.json"
    argv = ["identify", str(csv_path), "--json", str(js)]
    plots = rng.random() < 0.15
    if plots:
        argv += ["--plot", str(box / "fit")]
    c = {"refuse": False, "maybe": False, "same": True, "true": None}
    how = []
    end = 3.0 if str(csv_path).endswith(".mcap") else 6.0
    for flag in rng.sample(["--t-start", "--t-end", "--true", "--no-bias", "--namespace", "window"], rng.randint(1, 3)):
        if flag in ("--t-start", "--t-end"):
            kind = rng.choice(["same", "hostile", "hostile"])
            if kind == "same":
                value = rng.choice(spellings(0.0) if flag == "--t-start" else spellings(end) + ["1e9", "inf", "1e308"])
            else:
                value = rng.choice(HOSTILE + ["-5", str(end), "2", "-1e308"])
            number = python_number(value, False)
            argv += [flag, value]
            how.append(f"{flag} {value!r}")
            if kind == "hostile":
                c["same"] = False
                c["maybe"] = True
                if number is None:
                    c["refuse"] = True
        elif flag == "window":
            a = round(rng.uniform(0.0, end - 1.5), 3)
            b = round(rng.uniform(a + 1.0, end), 3)
            argv += ["--t-start", repr(a), "--t-end", repr(b)]
            how.append(f"window {a}…{b}")
            c["same"] = False
        elif flag == "--true":
            value = rng.choice(["1,0.5,2", "1,0.5,2,0", "1.0,0.50,2e0", "1,2", "a,b,c", "nan,1,1", "1,0.5,2,0,5",
                                "inf,0.5,2", "0,0,0", "", ",,", "1;0.5;2", " 1 , 0.5 , 2 "])
            argv += ["--true", value]
            how.append(f"--true {value!r}")
            parts = value.split(",")
            nums = [python_number(p, False) for p in parts]
            if value and all(n is not None for n in nums) and len(nums) in (3, 4):
                c["true"] = nums
                if not (all(math.isfinite(x) for x in nums) and nums[0] > 0):
                    c["maybe"] = True  # (no plant has them: refused, or echoed)
            else:
                c["refuse"] = c["refuse"] or bool(value)
        elif flag == "--no-bias":
            argv.append("--no-bias")
            how.append("--no-bias")
            c["same"] = False
        else:
            value = rng.choice(["/", "uav1", "", "!!"])
            argv += ["--namespace", value]
            how.append(f"--namespace {value!r}")
            if value == "uav1" and str(csv_path).endswith(".mcap"):
                c["refuse"] = True
            elif value != "/":
                c["maybe"] = True  # (a CSV has no namespaces: refused, or the same fit)

    def check(answer):
        v = basic(answer, "identify")
        if v:
            identifiable = not any(w in answer["err"] for w in ("excite", "must vary", "fixed function"))
            if not (c["refuse"] or c["maybe"]) and identifiable:
                raise Broken(f"refused a valid request: {answer['err'].strip()}")
            return v
        if c["refuse"]:
            raise Wrong(f"exit 0 for {' '.join(how)}, which must be refused")
        check_written(answer)
        data = json.loads(js.read_text())
        truth = dict(TRUTH)
        if "--no-bias" in argv:
            truth.pop("bias")
        check_estimates(data, truth, rel=1e-3)
        if c["true"] is not None:
            if not all(math.isfinite(x) for x in c["true"]):
                raise Wrong(f"--true {c['true']} (not finite) accepted as known parameters")
            want = dict(zip(("inertia", "damping", "stiffness", "bias"), c["true"] + [0.0] * (4 - len(c["true"]))))
            if any(not same_number(data["true"][k], want[k]) for k in want):
                raise Wrong(f"--true {c['true']} given, JSON says {data['true']}")
        if plots:
            for ext in ("png", "svg"):
                if not (box / f"fit.{ext}").exists():
                    raise Broken(f"--plot given, no fit.{ext}")
        if c["same"]:
            ref, _ = refs.cached(("identify", str(csv_path)), lambda: _identify_ref(refs, csv_path))
            for name in ("inertia", "damping", "stiffness"):
                if not same_number(data["estimates"][name], ref["estimates"][name], rel=1e-12):
                    raise Wrong(f"{' '.join(how)} (the defaults) changed {name}: {data['estimates'][name]!r} "
                                f"vs {ref['estimates'][name]!r}")
        return "accepted"
    return Case("identify flags", " ".join(how) + (" (figures)" if plots else ""), {"mode": "cli", "argv": argv}, check,
                "noise-free data of I = 1, c = 0.5, k = 2: any accepted window gives them to 0.1 %; the default "
                "window spelled otherwise gives the reference's estimates; --true is echoed; junk refused")


def _identify_ref(refs, path):
    out = refs.folder / f"identify_ref_{Path(path).suffix[1:]}.json"
    code, stdout, err = run_cli(["identify", str(path), "--json", str(out)])[:3]
    assert code == 0, err
    return json.loads(out.read_text()), stdout


# --- kinds: sweep flags and sweep grammar ---------------------------------------------------------

SWEEP_AXES = ["--kp", "--kd", "--ki", "--inertia", "--damping", "--stiffness", "--dt", "--theta-ref",
              "--moment-limit", "--input-magnitude", "--theta0", "--q0", "--sensor-q-noise", "--actuator-delay-steps",
              "--noise-seed", "--air-gust-intensity", "--feedforward-stiffness", "--integral-limit"]
AXIS_NAME = {"--kp": "kp", "--kd": "kd", "--ki": "ki", "--inertia": "inertia", "--damping": "damping",
             "--stiffness": "stiffness", "--dt": "dt", "--theta-ref": "theta_ref", "--moment-limit": "moment_limit",
             "--input-magnitude": "magnitude", "--theta0": "theta0", "--q0": "q0", "--sensor-q-noise": "sensor.q_noise",
             "--actuator-delay-steps": "actuator.delay_steps", "--noise-seed": "seed",
             "--air-gust-intensity": "air.gust_intensity", "--feedforward-stiffness": "feedforward_stiffness",
             "--integral-limit": "integral_limit"}
SPEC_METRICS = {"overshoot": "overshoot", "os": "overshoot", "settling": "settling_time",
                "settling_time": "settling_time", "rise": "rise_time", "rise_time": "rise_time", "iae": "iae",
                "peak_moment": "effort_max", "effort_max": "effort_max", "y_final": "y_final", "peak": "peak",
                "undershoot": "undershoot", "sse": "steady_state_error", "rms_error": "rms_error"}
OPS = {"<=": lambda a, b: a <= b, "<": lambda a, b: a < b, ">=": lambda a, b: a >= b, ">": lambda a, b: a > b}


def my_spec(text):
    """[(column, op, value)] of a spec by the grammar of ``pitch-sim sweep --help`` (independent
    of sweep.spec), or None when it is not one."""
    if not text.strip():
        return []
    out = []
    for part in text.split(","):
        m = re.fullmatch(r"\s*([A-Za-z_]+)\s*(<=|>=|<|>)\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*", part)
        if not m or m.group(1).lower() not in SPEC_METRICS:
            return None
        value = float(m.group(3))
        if not math.isfinite(value):
            return None
        out.append((SPEC_METRICS[m.group(1).lower()], m.group(2), value))
    return out


def axis_values(text, name):
    """The member values an axis form stands for (VALUE, A,B,..., START:STOP:COUNT), or
    ('dist', kind, a, b), or None when it is not a form."""
    t = text.strip()
    m = re.fullmatch(r"(normal|uniform):([^:]+):([^:]+)", t)
    if m:
        a, b = python_number(m.group(2), False), python_number(m.group(3), False)
        return None if a is None or b is None else ("dist", m.group(1), a, b)
    if re.fullmatch(r"[^:,]+:[^:,]+:[^:,]+", t):
        a, b, n = t.split(":")
        a, b, n = python_number(a, False), python_number(b, False), python_number(n, True)
        if None in (a, b, n) or n < 1:
            return None
        with np.errstate(all="ignore"):  # (inf or nan ends: the oracle's own values, not the command's stderr)
            return list(np.linspace(a, b, n))
    if "," in t:
        parts = [python_number(p, False) for p in t.split(",")]
        return None if any(p is None for p in parts) else parts
    v = python_number(t, False)
    return None if v is None else [v]


def check_sweep(answer, out, axes, spec_text, samples, refs, scenario, plots, duration):
    """An accepted sweep: members.csv holds the product of the grid axes (values as given), the
    draws' count, every member in its parameter's range; meets_spec as recomputed from the
    columns; the best member the objective's minimum among them; a one-member sweep of the
    defaults equals simulate's metrics."""
    from pitch_sim.sweep import space
    check_written(answer)
    members = read_table(out / "members.csv")
    summary = json.loads((out / "summary.json").read_text())
    n = members["member"].size
    grid = {name: vals for name, vals in axes.items() if isinstance(vals, list) and len(vals) > 1}
    dists = {name: v for name, v in axes.items() if isinstance(v, tuple)}
    want = int(np.prod([len(v) for v in grid.values()])) if grid else 1
    if dists:
        want *= samples
    if n != want:
        raise Wrong(f"{n} members for axes {dict((k, (len(v) if isinstance(v, list) else v)) for k, v in axes.items())}"
                    f" and --samples {samples}: expected {want}")
    for name, vals in axes.items():
        col = members.get(name)
        if isinstance(vals, list):
            if col is None:
                if len(vals) == 1:
                    continue
                raise Wrong(f"members.csv has no column {name}")
            if not set(np.round(col, 12)) <= set(np.round(vals, 12)):
                raise Wrong(f"{name} takes {sorted(set(col))[:5]} in members.csv, not the given {vals[:5]}")
        p = space.param(name)
        if col is not None and not all(in_range(p, v) for v in col):
            raise Wrong(f"a member has {name} outside [{p.low:g}, {p.high:g}]")
    conditions = my_spec(spec_text)
    if conditions is None:
        raise Wrong(f"--spec {spec_text!r} is not METRIC OP VALUE[,...] with a finite VALUE, but it was accepted")
    meets = (members["stable"] == "true") & (members["settled"] == "true") & np.isfinite(members["y_final"])
    for column, op, value in conditions:
        with np.errstate(invalid="ignore"):
            meets &= OPS[op](members[column], value) & np.isfinite(members[column])
    reported = members["meets_spec"] == "true"
    if not np.array_equal(meets, reported):
        k = int(np.argmax(meets != reported))
        raise Wrong(f"member {k}: meets_spec {reported[k]} but its columns give {bool(meets[k])} for {spec_text!r}")
    if summary["meet_spec"] != int(meets.sum()):
        raise Wrong(f"summary meet_spec {summary['meet_spec']} but {int(meets.sum())} members meet it")
    best = summary.get("best")
    if meets.any():
        objective = members[summary["objective"]]
        score = np.where(meets & np.isfinite(objective), objective, np.inf)
        if best is None or (np.isfinite(score).any() and score[best["member"]] != score.min()):
            raise Wrong(f"best member {best and best['member']} is not the minimum of {summary['objective']} among "
                        "the members that meet the spec")
    elif best is not None:
        raise Wrong("a best member although none meets the spec")
    if plots and not list(out.glob("*.png")):
        raise Broken("figures on, but no PNG written")
    if n == 1 and not dists and all(len(v) == 1 for v in axes.values() if isinstance(v, list)) and duration == 3.0:
        same_defaults = all(same_number(v[0], _sweep_default(refs, scenario, name)) for name, v in axes.items())
        if same_defaults:
            ref_members, _ = refs.sweep(scenario)
            for col in ("overshoot", "peak", "iae", "y_final", "effort_max", "settling_time"):
                if not same_number(members[col][0], ref_members[col][0], rel=1e-9, abs_tol=1e-12):
                    raise Wrong(f"an axis equal to the default written otherwise changed {col}: "
                                f"{members[col][0]!r} vs {ref_members[col][0]!r}")
    return "accepted"


def _sweep_default(refs, scenario, name):
    params = reference_parameters(refs, scenario)
    from pitch_sim.sweep import space
    _, node, key = space.PARAMETERS[name]
    v = params.get((node, key))
    return v


def gen_sweep_grammar(rng, box, refs):
    """1–3 axes in every form (the default spelled otherwise, grids, lists, distributions, malformed)
    and a --spec (valid, equivalent, malformed, contradictory)."""
    scenario = rng.choice(["pd", "pd", "step_c0.5", "pd_noisy"])
    out = box / "o"
    plots = rng.random() < 0.1
    argv = ["sweep", scenario, "--duration", "3", "--out", str(out), "--scheduler", "sync"] + ([] if plots else ["--no-plots"])
    axes, how, ok = {}, [], True
    for flag in rng.sample(SWEEP_AXES, rng.randint(1, 3)):
        name = AXIS_NAME[flag]
        default = _sweep_default(refs, scenario, name)
        r = rng.random()
        if r < 0.3 and default is not None:
            integer = name in ("actuator.delay_steps", "seed")
            text = rng.choice(spellings(default, integer)) if rng.random() < 0.7 else f"{default!r}:{default!r}:1"
        elif r < 0.8:
            lo, hi = SENSIBLE.get(name.replace("magnitude", "input.magnitude"), (0.5, 5))
            a, b = round(rng.uniform(lo, hi), 3), round(rng.uniform(lo, hi), 3)
            if name in ("actuator.delay_steps", "seed"):
                a, b = int(a), int(b)
            text = rng.choice([f"{a}:{b}:{rng.randint(1, 4)}", f"{a},{b}", f"{a}", f"normal:{(a + b) / 2}:{abs(b - a) / 4}",
                               f"uniform:{min(a, b)}:{max(a, b) + 0.1}"])
        else:
            text = rng.choice(["0:1:3", "1:2:0", "2:1:4", "1,,2", ",", "normal:1:-1", "uniform:2:1", "lognormal:1:1",
                               "normal:1", "normal:nan:1", "0:1:1e9", "0:1:2.5", "1:2:-1", "nan", "inf", "1e308",
                               "-1e308", "", " ", "1:2:3:4", "a:b:c", "0x10", "1_0", "1e-300", "1,2,nan", "5:5:1",
                               "0:1:1000001", "uniform:0:0", "normal:0:0"])
        argv += [flag, text]
        how.append(f"{flag} {text!r}")
        parsed = axis_values(text, name)
        if parsed is None:
            ok = False
        else:
            axes[name] = parsed
    samples = 1000
    if any(isinstance(v, tuple) for v in axes.values()) or rng.random() < 0.2:
        s = rng.choice(["3", "7", "1", "20", "5", "3", "0", "-1", "1e3", "abc"])
        argv += ["--samples", s]
        how.append(f"--samples {s}")
        samples = python_number(s, True)
        if samples is None:
            ok = False
    spec = rng.choice(["overshoot<=5", " overshoot <= 5 ", "os<=5", "overshoot<=5.0", "overshoot<=5,overshoot<=5",
                       "settling<=2", "overshoot<=5,settling<=2", "overshoot<30", "iae>=0.1", "rise<=1,peak_moment<=0.9",
                       "", "a<=1", ",", "overshoot<", "<=5", "overshoot<=nan", "overshoot<=inf", "settling<=1e400",
                       "overshoot>=5,overshoot<=3", "overshoot=<5", "overshoot<=5,", " ", "overshoot<=5;settling<=2",
                       "OVERSHOOT<=5", "overshoot<=1e-300", "y_final>0.1"])
    if rng.random() < 0.7:
        argv += ["--spec", spec]
        how.append(f"--spec {spec!r}")
    else:
        spec = "overshoot<=5"
    equivalent = spec.replace(" ", "").lower().replace("os<=", "overshoot<=") in ("overshoot<=5", "overshoot<=5.0",
                                                                                  "overshoot<=5,overshoot<=5")

    def check(answer):
        v = basic(answer, "sweep")
        if v:
            defaults_only = all(isinstance(x, list) and len(x) == 1 for x in axes.values()) and samples == 1000
            if equivalent and ok and defaults_only and not _open_loop(refs, scenario) and all(
                    same_number(x[0], _sweep_default(refs, scenario, name)) for name, x in axes.items()):
                raise Broken(f"refused the default axes written otherwise: {answer['err'].strip()}")
            return v
        if not ok:
            raise Wrong(f"accepted a malformed axis or --samples: {' '.join(how)}")
        return check_sweep(answer, out, axes, spec, samples, refs, scenario, plots, 3.0)
    return Case("sweep grammar", f"{scenario} " + " ".join(how) + (" (figures)" if plots else ""),
                {"mode": "cli", "argv": argv}, check,
                "members = the product of the grid axes × draws, values as given and in range; meets_spec and the "
                "best member as recomputed from members.csv by the documented grammar; the default spelled "
                "otherwise gives the reference member")


def gen_sweep_flags(rng, box, refs):
    """The sweep's other flags: scenario, --duration, --samples, --seed, --objective, --scheduler, --workers."""
    scenario = rng.choices(["pd", "pd_noisy", "step_c0.5", "nope", str(box / "x.yaml"), str(box)], [6, 3, 1, 1, 1, 1])[0]
    if scenario.endswith("x.yaml"):
        (box / "x.yaml").write_text(rng.choice(["", "a: [", (ROOT / "config" / "pd.yaml").read_text()]))
    out = box / "o"
    argv = ["sweep", scenario, "--out", str(out), "--no-plots", "--kp", rng.choice(["2:6:3", "4", "normal:4:0.5"])]
    how = [scenario, argv[-1]]
    duration = None
    flags = rng.sample(["--duration", "--samples", "--seed", "--objective", "--scheduler", "--workers"], rng.randint(1, 3))
    if "--scheduler" not in flags:
        argv += ["--scheduler", "sync"]
    for flag in flags:
        pool = {"--duration": HOSTILE + ["3", "1", "0.5", "2.5"],
                "--samples": ["1", "5", "0", "-3", "1e12", "abc", "2.5", "1000000000000", "9" * 30],
                "--seed": ["0", "1", "-1", "9007199254740993", "2.5", "abc", "", "1e3", "00"],
                "--objective": ["settling_time", "overshoot", "iae", "os", "nope", "", "peak_moment", "SETTLING"],
                "--scheduler": ["sync", "threads", "processes", "tcp://127.0.0.1:1", "", "bogus"],
                "--workers": ["1", "2", "0", "-1", "abc", "1000"]}[flag]
        valid = {"--duration": ["3", "1", "0.5", "2.5", "1.5"], "--samples": ["1", "5", "3"], "--seed": ["0", "1", "7", "42"],
                 "--objective": ["settling_time", "overshoot", "iae", "os", "peak_moment"],
                 "--scheduler": ["sync", "threads"], "--workers": ["1", "2"]}[flag]
        text = rng.choice(valid if rng.random() < 0.6 else pool)
        argv += [flag, text]
        how.append(f"{flag} {text!r}")
        if flag == "--duration":
            duration = python_number(text, False)
    axes = {"kp": axis_values(argv[argv.index("--kp") + 1], "kp")}
    samples = next((python_number(argv[i + 1], True) for i, a in enumerate(argv) if a == "--samples"), 1000)

    def check(answer):
        v = basic(answer, "sweep")
        if v:
            return v
        if "--duration" in argv and (duration is None or not (math.isfinite(duration) and duration > 0)):
            raise Wrong(f"sweep accepted --duration {argv[argv.index('--duration') + 1]!r}")
        summary = json.loads((out / "summary.json").read_text())
        if "--objective" in argv:
            name = argv[argv.index("--objective") + 1].strip().lower()
            if SPEC_METRICS.get(name, name) != summary["objective"]:
                raise Wrong(f"--objective {name!r} given, the sweep minimised {summary['objective']}")
        if "--seed" in argv:
            s = python_number(argv[argv.index("--seed") + 1], True)
            if s is None or not 0 <= s <= 2 ** 53:
                raise Wrong(f"sweep accepted --seed {argv[argv.index('--seed') + 1]!r}")
        return check_sweep(answer, out, axes, "overshoot<=5", samples, refs, scenario, False, duration)
    return Case("sweep flags", " ".join(how), {"mode": "cli", "argv": argv}, check,
                "an accepted sweep as in sweep grammar; --duration, --seed and --objective in their documented ranges "
                "and echoed")


# --- kind: study flags ---------------------------------------------------------------------------

QUICK_STUDIES = ("convergence", "timestep", "scenarios")


def gen_study_flags(rng, box, refs):
    """Names (valid, unknown, repeated, an invalid one after valid ones), --quick, --via-ros,
    --composed, --domain; a valid request runs one of the cheap studies with --quick (a run that
    would start ROS nodes is stopped there)."""
    from pitch_sim.studies import STUDIES
    out = box / "st"
    r = rng.random()
    names, valid = [], True
    if r < 0.2:
        names = [rng.choice(QUICK_STUDIES)]
    elif r < 0.35:
        n = rng.choice(QUICK_STUDIES)
        names = [n, n]
    else:
        names = rng.sample(list(STUDIES), rng.randint(0, 2)) + [rng.choice(["nope", "", "Convergence", "step_vs_pd",
                                                                           "../x", "all", "☃"])]
        valid = False
    argv = ["study", *names, "--out", str(out)]
    how = [" ".join(repr(n) for n in names)]
    argv.append("--quick")  # (always: an invalid name found late would run the full studies before it)
    for flag in rng.sample(["--via-ros", "--composed", "--domain"], rng.randint(0, 2)):
        if flag == "--domain":
            text = rng.choice(["-1", "233", "abc", "56", "", "1e3"])
            argv += [flag, text]
            how.append(f"--domain {text!r}")
        else:
            argv.append(flag)
            how.append(flag)

    def check(answer):
        v = basic(answer, "study")
        if v:
            if valid and "--domain" not in argv:
                raise Broken(f"refused a valid request: {answer['err'].strip()}")
            if list(out.glob("*.png")) or (out / "report.md").exists():
                raise Broken(f"refused after work: {sorted(p.name for p in out.iterdir())} written before the refusal")
            return v
        if answer["code"] == "started":
            d = answer["plan"].get("domain_id")
            if "--domain" in argv and (d is None or not 0 <= int(d) <= 232):
                raise Wrong(f"--via-ros started with --domain {d!r}")
            return "accepted"
        if not valid:
            raise Wrong(f"study accepted the names {names}")
        check_written(answer)
        data = json.loads((out / "metrics.json").read_text())
        ran = set(data.get("studies", data)) if isinstance(data, dict) else set()
        for name in set(names):
            if not any(name.replace("-", "_") in k.replace("-", "_") for k in ran):
                raise Wrong(f"study {name} asked for, metrics.json has {sorted(ran)[:6]}")
        return "accepted"
    return Case("study flags", " ".join(how), {"mode": "cli", "argv": argv}, check,
                "unknown names refused before any study runs (nothing written, one line); a valid --quick request "
                "writes report.md and metrics.json with the studies asked for; --via-ros starts only with a valid "
                "--domain")


# --- kind: layouts flags -------------------------------------------------------------------------

def ros_namespace(text):
    """The normalized namespace of ``text`` by the ROS name rules (tokens [A-Za-z_][A-Za-z0-9_]*),
    or None when it is not a valid namespace."""
    t = text.strip() if text == text.strip() else None
    if t is None:
        return None
    if t in ("", "/"):
        return "/"
    body = t.strip("/") if t.startswith("/") else t.rstrip("/")
    if not body or "//" in t:
        return None
    tokens = body.split("/")
    if not all(re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", tok) for tok in tokens):
        return None
    return "/" + "/".join(tokens)


def gen_layouts_flags(rng, box, refs):
    """--namespace: valid ROS namespaces with and without their slashes, nested ones, and text that is
    no ROS name (empty, blanks, '!!', '1abc', '//', '..', non-ASCII, 300 characters, a control byte)."""
    out = box / "lay"
    ns = rng.choice(["/", "/uav1", "uav1", "/uav1/", "/fleet/a", "fleet/a/", "", " ", "!!", "1abc", "/a//b", "/a/../b",
                     "/a b", "☃", "/uav-1", "/_x", "//", "/uav1/pitch", "~", "/" + "a" * 300, "/x\x01"])
    argv = ["layouts", "--namespace", ns, "--out", str(out)]
    want = ros_namespace(ns)
    lenient = ns in ("//",)  # (slashes alone: the root, as a path would read them; refused or /)

    def check(answer):
        v = basic(answer, "layouts")
        if v:
            if want is not None and len(ns) < 200:
                raise Broken(f"refused the valid namespace {ns!r}: {answer['err'].strip()}")
            return v
        if want is None and not lenient:
            raise Wrong(f"layouts accepted the namespace {ns!r}, which is no ROS name")
        want_ = want or "/"
        check_written(answer)
        text = (out / "pitch_sim.foxglove.json").read_text() + (out / "pitch_sim.plotjuggler.xml").read_text()
        prefix = "" if want_ == "/" else want_
        if f"{prefix}/pitch/state" not in text:
            raise Wrong(f"--namespace {ns!r}: the layouts do not show {prefix}/pitch/state")
        return "accepted"
    return Case("layouts flags", f"--namespace {ns!r}", {"mode": "cli", "argv": argv}, check,
                "a valid ROS namespace (with or without its slashes) gives layouts of <ns>/pitch/state; any other "
                "text is refused")


# --- kind: replay parameters ---------------------------------------------------------------------

def replay_log(refs, rng, box):
    """A log to replay: the intact one, a namespaced one or two loops (path, written, namespace(s))."""
    choice = rng.choice(["intact", "intact", "namespaced", "two loops"])
    if choice == "intact":
        path, wrote = refs.log()
        return path, wrote, [""]
    def make(kind):
        base = refs.base()
        log = mcap_content.Log(base)
        log.namespace = "/uav1"
        if kind == "two loops":
            log.second_loop = "/uav2"
        path = refs.folder / f"replay_{kind.replace(' ', '_')}.mcap"
        return path, mcap_content.write(path, base, log)
    path, wrote = refs.cached(("replay log", choice), lambda: make(choice))
    return path, wrote, ["/uav1"] if choice == "namespaced" else ["/uav1", "/uav2"]


def expected_replay(wrote, namespaces, values):
    """(topics replayed, remaps, count, first, last) a replay of a log holding ``wrote`` must give
    for the parameter values (the node's documentation), or a string: why it must be refused."""
    present = set(wrote)
    topics = [t for t in values["topics"] if t]
    wanted = set()
    for entry in topics:
        if entry.startswith("/"):
            wanted.add("/" + entry.lstrip("/"))
        elif len(namespaces) == 1:
            wanted.add(f"{namespaces[0]}/{entry}")
        else:
            return f"relative topic {entry!r} in a log of {len(namespaces)} loops"
    if wanted - present:
        return f"topics {sorted(wanted - present)} not in the log"
    chosen = wanted or present
    remaps = {}
    for entry in (r for r in values["remap"] if r):
        if ":=" not in entry:
            return f"remap {entry!r} has no :="
        src, dst = (s.strip() for s in entry.split(":=", 1))
        if not src or not dst:
            return f"remap {entry!r} names no topic"
        if not src.startswith("/"):
            if len(namespaces) != 1:
                return f"relative remap {src!r} in a log of {len(namespaces)} loops"
            src = f"{namespaces[0]}/{src}"
        if src not in present or src not in chosen or src in remaps:
            return f"remap {entry!r}: {src} not replayed (or twice)"
        remaps[src] = "/" + dst.lstrip("/")
    first = min(m[0][0] for m in wrote.values())
    start = first + int(round(values["start_offset"] * 1e9))
    messages = sorted(((lt, t) for t in chosen for lt, _ in wrote[t] if lt >= start))
    if not messages:
        return "no message after the start offset"
    return chosen, remaps, len(messages), messages[0][0], messages[-1][0]


def gen_replay_params(rng, box, refs, real=False, domain=None):
    """The replay node's parameters as ``-p name:=value`` texts (valid, equivalent, hostile) on the intact
    log, a namespaced one or one of two loops. In bulk, the node's start-up without a ROS graph
    (``replay_start``: each value typed as rcl types it — pitch_sim.core.params_yaml's model, a leading
    0 octal —, rclpy's declared-type check, ros_params.coerce, then Replay.__init__'s checks and
    replay_plan.plan); a few real replay node processes (domains 56–59) with what rcl itself parses
    (empty arrays, empty values) for 40 % of them, judged on their exit and 'published N messages'."""
    path, wrote, namespaces = replay_log(refs, rng, box)
    params = {"path": str(path)}
    how = []
    pools = {
        "path": [str(path), "", str(box / "nope.mcap"), str(box), "/proc/fz17_nope.mcap", "5", "[a]", "true",
                 str(refs.folder / "sim_pd" / "metrics.json")],
        "rate": ["1.0", "2", "1e3", "1e-3", "0", "-1", "nan", ".inf", "1e4", "abc", "'2'", "true", "1", "0.5", "1e-4"],
        "loop": ["false", "true", "yes", "1", "maybe", "'true'"],
        "start_offset": ["0.0", "0", "0.001", "0.0015", "2.5", "3.5", "1e9", "-1", "nan", "1e10", "abc", ".inf"],
        "topics": ["['']", "[pitch/state]", "[/pitch/state]", "[pitch/moment, pitch/state]", "[/uav1/pitch/state]",
                   "[nope]", "pitch/state", "[]", "[1, 2]", "['']", "[/clock]", "[/uav2/pitch/moment]"],
        "remap": ["['']", "['pitch/moment:=/x/moment']", "['/pitch/state:=/s']", "[nonsense]", "[':=/x']",
                  "['pitch/state:=/a', '/pitch/state:=/b']", "['/uav1/pitch/state:=/y']", "x:=y", "[]"],
        "publish_clock": ["true", "false", "1", "no"],
        "wait_for_subscribers": ["0", "-1", "1001", "0.5", "abc", "2"] if not real else ["0", "-1", "1001", "0.5"],
    }
    for name in rng.sample(sorted(pools), rng.randint(1, 4)):
        text = rng.choice(pools[name])
        if real and name == "loop" and text in ("true", "yes"):
            text = "false"  # (a looping replay never ends)
        if real and name == "rate" and text in ("1e-3", "1e-4"):
            text = "2"
        params[name] = text
        how.append(f"{name}:={text}")
    if real and rng.random() < 0.4:  # what rcl itself parses at start-up: empty arrays, an empty value
        name, text = rng.choice([("remap", "[]"), ("topics", "[]"), ("path", ""), ("rate", "")])
        params[name] = text
        how.append(f"{name}:={text}")

    def expected():
        from pitch_sim.base.validation import ParameterError
        from pitch_sim.core import parameters
        values = {p.name: p.default for p in parameters.REPLAY}
        table = {p.name: p for p in parameters.REPLAY}
        for name, text in params.items():
            try:
                v = rcl_value(text)
            except ParameterError:
                return f"{name}:={text} is no value"
            kind = type(table[name].default)
            if kind is list:
                if not isinstance(v, list) or not all(isinstance(x, str) for x in v):  # ([]: the empty list)
                    return f"{name}:={text} is not a string array"
            elif kind is float:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not in_range(table[name], v):
                    return f"{name}:={text} not a number in range"
                v = float(v)
            elif type(v) is not kind or (kind is int and not in_range(table[name], v)):
                return f"{name}:={text} is not a {kind.__name__} in range"
            values[name] = v
        if not values["path"] or values["path"] != str(path):
            return f"path {values['path']!r} is no log"
        return expected_replay(wrote, namespaces, values), values

    def check(answer):
        v = basic(answer, "replay")
        want = expected()
        if v:
            if not isinstance(want, str) and not isinstance(want[0], str):
                raise Broken(f"the replay refused valid parameters {how}: {answer['err'].strip()}")
            return v
        if isinstance(want, str) or isinstance(want[0], str):
            why = want if isinstance(want, str) else want[0]
            raise Wrong(f"the replay started with {how}, which must be refused ({why})")
        (chosen, remaps, count, first, last), values = want
        if real:
            m = re.search(r"published (\d+) messages", answer["out"] + answer["err"])
            if not m or int(m.group(1)) != count:
                raise Wrong(f"the replay node published {m and m.group(1)} messages, the log holds {count} to replay")
            return "accepted"
        plan = answer["plan"]
        if set(plan["channels"]) != set(chosen):
            raise Wrong(f"replays {sorted(plan['channels'])}, expected {sorted(chosen)}")
        if plan["remaps"] != remaps:
            raise Wrong(f"remaps {plan['remaps']}, expected {remaps}")
        if plan["count"] != count or plan["first"] != first or plan["last"] != last or not plan["ordered"]:
            raise Wrong(f"{plan['count']} messages {plan['first']}…{plan['last']} (ordered {plan['ordered']}), "
                        f"expected {count} {first}…{last}")
        if not same_number(plan["due_last"], (last - first) / 1e9 / values["rate"], rel=1e-12):
            raise Wrong(f"the last message is due at {plan['due_last']} s, expected {(last - first) / 1e9 / values['rate']}")
        for topic in chosen:
            d = hashlib.sha1()
            start = first
            for lt, data in wrote[topic]:
                if lt >= start:
                    d.update(lt.to_bytes(8, "little", signed=True) + hashlib.sha1(data).digest())
            if plan["digests"].get(topic) != d.hexdigest():
                raise Wrong(f"the bytes replayed on {topic} are not the log's")
        return "accepted"
    request = {"mode": "replay", "params": params}
    if real:
        request = {"mode": "process", "argv": [sys.executable, "-m", "pitch_sim.nodes.replay", "--ros-args"]
                   + [a for k, v in params.items() for a in ("-p", f"{k}:={v}")], "domain": domain, "timeout": 60,
                   "raw": True}
    return Case("replay parameters", ("real node: " if real else "") + f"{Path(path).name} " + " ".join(how), request,
                check, "the documented topics, remaps, offset and rate give exactly the log's messages in order, "
                "byte for byte, due at (t − t0)/rate; a value of the wrong type, out of range or naming nothing in "
                "the log is refused in one line", real=real)


# --- kind: scenario YAML -------------------------------------------------------------------------

YAML_SCENARIOS = ("pd", "pd_noisy", "step_c0.5", "validation")


def shipped_doc(name):
    import yaml
    return yaml.safe_load((ROOT / "config" / f"{name}.yaml").read_text())


def flat_params(doc):
    """{(node, dotted name): value} of a shipped params document."""
    out = {}
    for section, body in doc.items():
        node = "controller" if section.endswith("pd_controller") else "plant"

        def walk(d, prefix=""):
            for k, v in d.items():
                if isinstance(v, dict):
                    walk(v, f"{prefix}{k}.")
                else:
                    out[(node, f"{prefix}{k}")] = v
        walk(body["ros__parameters"])
    return out


def rcl_spelling(rng, value, integer):
    """A plain YAML scalar rcl reads as ``value`` (a double parameter also takes an integer)."""
    if isinstance(value, bool):
        return rng.choice(["true", "True", "yes", "on"] if value else ["false", "False", "no", "off"])
    if isinstance(value, str):
        return rng.choice([value, f"'{value}'", f'"{value}"'])
    if integer:
        v = int(value)
        return rng.choice([str(v), f"+{v}" if v >= 0 else str(v), hex(v) if v >= 0 else str(v)])
    v = float(value)
    options = [repr(v), f"{v:.16e}", f"{v:.17g}"]
    if v == int(v) and abs(v) < 1e15:
        options += [str(int(v)), f"{int(v)}.", f"{int(v)}.0e0"]
    if 0 < abs(v) < 1 and repr(v).startswith(("0.", "-0.")):
        options.append(repr(v).replace("0.", ".", 1))
    return rng.choice(options)


def emit(doc, rng, integers, key_style=None):
    """The params document as YAML text in a random but equivalent layout: section keys (/**/plant,
    plant, /plant or nested under /**), key order, block or flow style, indentation, number
    spellings, comments, blank lines, CRLF, document markers."""
    style = rng.choice(["block", "block", "flow params", "flow input"])
    indent = rng.choice([2, 4])
    key_style = key_style or rng.choice(["/**/", "", "/", "nested"])
    eol = "\r\n" if rng.random() < 0.15 else "\n"
    comment = rng.random() < 0.5

    def scalar(node, name, v):
        return rcl_spelling(rng, v, (node, name) in integers)

    def mapping(d, node, prefix, level, flow):
        items = list(d.items())
        if rng.random() < 0.5:
            rng.shuffle(items)
        if flow:
            parts = []
            for k, v in items:
                parts.append(f"{k}: " + (mapping(v, node, f"{prefix}{k}.", level + 1, True) if isinstance(v, dict)
                                         else scalar(node, f"{prefix}{k}", v)))
            return "{" + ", ".join(parts) + "}"
        lines = []
        pad = " " * (indent * level)
        for k, v in items:
            if isinstance(v, dict):
                if style == "flow input":
                    lines.append(f"{pad}{k}: {mapping(v, node, f'{prefix}{k}.', level + 1, True)}")
                else:
                    lines.append(f"{pad}{k}:")
                    lines.append(mapping(v, node, f"{prefix}{k}.", level + 1, False))
            else:
                tail = "  # value" if comment and rng.random() < 0.2 else ""
                lines.append(f"{pad}{k}: {scalar(node, prefix + k, v)}{tail}")
        return "\n".join(lines)

    out = ["---"] if rng.random() < 0.2 else []
    if comment:
        out.append("# an equivalent layout of a shipped scenario")
    sections = list(doc.items())
    if rng.random() < 0.3:
        sections.reverse()
    base_level = 1 if key_style == "nested" else 0
    if key_style == "nested":
        out.append("/**:")
    for section, body in sections:
        node_name = section.split("/")[-1]
        node = "controller" if node_name == "pd_controller" else "plant"
        key = {"/**/": f"/**/{node_name}", "": node_name, "/": f"/{node_name}", "nested": node_name}[key_style]
        pad = " " * (indent * base_level)
        out.append(f"{pad}{key}:")
        out.append(f"{pad}{' ' * indent}ros__parameters:" + (
            " " + mapping(body["ros__parameters"], node, "", 0, True) if style == "flow params" else ""))
        if style != "flow params":
            out.append(mapping(body["ros__parameters"], node, "", base_level + 2, False))
        if comment and rng.random() < 0.5:
            out.append("")
    if rng.random() < 0.1:
        out.append("...")
    return eol.join(out) + eol


AMBIGUOUS = [("'{v}'", "a quoted number is a string for rcl"), ('"{v}"', "a quoted number is a string for rcl"),
             ("0{i}", "a leading 0 is octal for rcl"), ("{i}:30", "sexagesimal for YAML 1.1, text for rcl"),
             ("{i}_000", "1_000 is a number for YAML 1.1, text for rcl"), ("!!str {v}", "!!str: a string"),
             ("0b101", "binary for YAML 1.1, text for rcl"), ("", "an empty value"),
             ("!!python/object:os.system x", "a python tag"), ("[{v}]", "a list for a number"),
             ("{{a: {v}}}", "a mapping for a number"), ("true", "a bool for a number"), ("x{v}", "text"),
             (".nan", "NaN"), (".inf", "infinite"), ("1e400", "beyond a double"), ("!!float {v}", "tagged float: fine")]


def gen_scenario_yaml(rng, box, refs):
    """A shipped scenario rewritten: equivalent (another layout, spelling, order, comments), with a
    value or section that changes its meaning in a known way, with an ambiguous or invalid value,
    or damaged at random."""
    name = rng.choice(YAML_SCENARIOS)
    doc = shipped_doc(name)
    params = flat_params(doc)
    table = parameter_table()
    integers = {k for k in params if k in table and isinstance(table[k].default, int)
                and not isinstance(table[k].default, bool)}
    mode = rng.choices(["equivalent", "meaning", "ambiguous", "damage"], [4, 3, 3, 2])[0]
    expect = dict(params)   # {(node, name): value} the run must use
    how = mode
    must = "same" if mode == "equivalent" else "echo"
    text = None
    if mode == "equivalent":
        text = emit(doc, rng, integers)
    elif mode == "meaning":
        choice = rng.choice(["value", "later section", "added", "removed"])
        doc2 = copy.deepcopy(doc)
        key = rng.choice(sorted(k for k in params if k[1] not in ("input.type", "command_publishers", "duration")))
        node, pname = key
        section = next(s for s in doc2 if (s.endswith("pd_controller")) == (node == "controller"))
        body = doc2[section]["ros__parameters"]
        parts = pname.split(".")
        if choice == "value":
            v = sensible_value(rng, pname, key in integers)
            v = int(v) if key in integers else float(v)
            d = body
            for p in parts[:-1]:
                d = d[p]
            d[parts[-1]] = v
            expect[key] = v
            text = emit(doc2, rng, integers)
            how += f": {pname} = {v!r}"
        elif choice == "later section":
            v = sensible_value(rng, pname, key in integers)
            v = int(v) if key in integers else float(v)
            text = emit(doc, rng, integers, key_style="/**/").rstrip("\r\n") + "\n"
            text = text.replace("\r\n", "\n").removesuffix("...\n")
            later = f"{rng.choice(['', '/'])}{section.split('/')[-1]}:\n  ros__parameters:\n    " + (
                f"{parts[0]}:\n      {parts[1]}: {v!r}\n" if len(parts) == 2 else f"{pname}: {v!r}\n")
            text += later
            expect[key] = v
            how += f": a later section sets {pname} = {v!r} (the last one wins)"
        elif choice == "added":
            extra = rng.choice([("plant", "theta0", 0.25), ("plant", "q0", -0.5), ("plant", "seed", 7),
                                ("plant", "input.magnitude", 2.0), ("plant", "sensor.delay_steps", 3)])
            node, pname, v = extra
            section = next(s for s in doc2 if s.endswith("plant"))
            body = doc2[section]["ros__parameters"]
            parts = pname.split(".")
            d = body
            for p in parts[:-1]:
                d = d.setdefault(p, {})
            d[parts[-1]] = v
            expect[(node, pname)] = v
            if pname.startswith("sensor.") or pname == "seed":
                integers.add((node, pname))
            text = emit(doc2, rng, integers)
            how += f": {pname} = {v!r} added"
        else:
            d = body
            for p in parts[:-1]:
                d = d[p]
            del d[parts[-1]]
            expect[key] = table[key].default if key in table else None
            text = emit(doc2, rng, integers)
            how += f": {pname} removed (the table default {expect[key]!r})"
    elif mode == "ambiguous":
        lines = (ROOT / "config" / f"{name}.yaml").read_text().splitlines()
        numeric = [i for i, line in enumerate(lines) if re.fullmatch(r"\s+\w+: -?[0-9.e+-]+", line)]
        choice = rng.choice(["token", "duplicate", "typo key", "typo section", "wrong type", "out of range",
                             "int param as float", "tab"])
        if choice == "token" and numeric:
            i = rng.choice(numeric)
            head, value = lines[i].split(":", 1)
            v = value.strip()
            token, why = rng.choice(AMBIGUOUS)
            iv = str(abs(int(float(v)))) if float(v) == int(float(v)) else "1"
            lines[i] = f"{head}: {token.format(v=v, i=iv)}"
            how += f": {head.strip()}: {lines[i].split(':', 1)[1].strip()} ({why})"
            must = "echo" if token == "!!float {v}" else "refuse"
        elif choice == "duplicate" and numeric:
            i = rng.choice(numeric)
            head, value = lines[i].split(":", 1)
            other = repr(float(value) + 1.5) if "." in value else str(int(value) + 2)
            lines.insert(i + 1, f"{head}: {other}")
            how += f": {head.strip()} twice ({value.strip()} then {other})"
            must = "refuse"
        elif choice == "typo key":
            i = rng.choice(numeric or [len(lines) - 1])
            head = lines[i].split(":", 1)[0]
            typo = rng.choice(["dnamping", "inertai", "stifness", "kpp", "Kp", "damping ", "theta_0", "dt_"])
            lines.insert(i, f"{' ' * (len(head) - len(head.lstrip()))}{typo}: 0.5")
            how += f": an unknown key {typo!r}"
            must = "refuse_or_note"
        elif choice == "typo section":
            i = next(i for i, line in enumerate(lines) if line.startswith("/**/"))
            lines[i] = lines[i].replace("plant", "plannt").replace("pd_controller", "pd_controler")
            how += f": section {lines[i]!r}"
            must = "refuse_or_note"
        elif choice == "wrong type":
            i = rng.choice(numeric or [0])
            head = lines[i].split(":", 1)[0]
            lines[i] = f"{head}: {rng.choice(['step', 'true', '[1, 2]', '{a: 1}', 'null', '~'])}"
            how += f": {lines[i].strip()}"
            must = "refuse"
        elif choice == "out of range":
            i = rng.choice(numeric or [0])
            head = lines[i].split(":", 1)[0]
            key = next((k for k in params if k[1].split(".")[-1] == head.strip()), None)
            p = table.get(key) if key else None
            if p is None or not math.isfinite(p.high):
                lines[i] = f"{head}: -1e300"
            else:
                lines[i] = f"{head}: {p.high * 10 + 1!r}"
            how += f": {lines[i].strip()} (out of range)"
            must = "refuse"
        elif choice == "int param as float":
            text0 = "\n".join(lines)
            if "command_publishers: 0" in text0:
                lines = [line.replace("command_publishers: 0", "command_publishers: 0.0") for line in lines]
                how += ": command_publishers: 0.0 (an integer parameter)"
            elif "delay_steps: 2" in text0:
                lines = [line.replace("delay_steps: 2", "delay_steps: 2.0") for line in lines]
                how += ": delay_steps: 2.0 (an integer parameter)"
            else:
                lines.insert(len(lines) - 4 if len(lines) > 6 else 1, "    seed: 1.5")
                how += ": seed: 1.5 inserted"
            must = "refuse"
        else:
            i = rng.choice(numeric or [1])
            lines[i] = "\t" + lines[i].lstrip()
            how += ": a tab for indentation"
            must = "refuse"
        text = "\n".join(lines) + "\n"
    else:
        lines = (ROOT / "config" / f"{name}.yaml").read_text().splitlines()
        for _ in range(rng.randint(1, 3)):
            i = rng.randrange(len(lines))
            action = rng.choice(["delete", "indent", "bytes", "duplicate line", "cut"])
            if action == "delete":
                del lines[i]
            elif action == "indent":
                lines[i] = " " * rng.randint(0, 7) + lines[i].lstrip()
            elif action == "bytes":
                lines[i] = lines[i][:rng.randint(0, len(lines[i]))] + "".join(chr(rng.randint(0, 0x2FF)) for _ in range(3))
            elif action == "duplicate line":
                lines.insert(i, lines[i])
            else:
                lines = lines[:i]
                break
            how += f" {action}@{i}"
        text = "\n".join(lines) + "\n"
        must = "any"
    path = box / "scenario.yaml"
    path.write_bytes(text.encode("utf-8", "surrogateescape"))
    out = box / "o"
    argv = ["simulate", str(path), "--no-plots", "--out", str(out)]

    def check(answer):
        v = basic(answer, "simulate")
        if v:
            if must == "same":
                raise Broken(f"refused an equivalent layout of {name}.yaml: {answer['err'].strip()}")
            if must == "echo" and mode == "meaning" and "unstable" not in answer["err"] and "stable" not in answer["err"] \
                    and "RK4" not in answer["err"] and "dt" not in answer["err"]:
                raise Broken(f"refused a valid scenario: {answer['err'].strip()}")
            return v
        if must == "refuse":
            raise Wrong(f"{how}: accepted (it must be refused: one file would mean two things)")
        check_written(answer)
        summary = json.loads((out / "metrics.json").read_text())
        got = summary["parameters"]
        if must in ("same", "echo"):
            for (node, pname), value in expect.items():
                if (node, pname) not in table or (node, pname)[1] == "command_publishers":
                    continue
                echoed = (got.get(node) or {}).get(pname)
                if echoed is None and node == "controller" and got.get("controller") is None:
                    raise Wrong(f"{how}: the pd_controller section was lost")
                if echoed is None and pname.startswith("input.") and got["plant"].get("input.type") == "none":
                    continue  # (an input's magnitude without an input: unused, as for the plant node)
                if echoed is None and (node, pname)[1] not in (got.get(node) or {}):
                    want_default = table[(node, pname)].default
                    if same_number(value, want_default):
                        continue
                    raise Wrong(f"{how}: {pname} = {value!r} in the file, not in metrics.json")
                if not same_number(echoed, value):
                    raise Wrong(f"{how}: {pname} = {value!r} in the file, metrics.json says {echoed!r}")
        if must == "same":
            ref, ref_traj = refs.simulate(name)
            diff = metric_differences(summary["metrics"], ref["metrics"])
            if diff:
                raise Wrong(f"an equivalent layout of {name}.yaml changed the metrics: {diff[:4]}")
            traj = read_table(out / "trajectory.csv")
            if not np.array_equal(traj["theta"], ref_traj["theta"]):
                raise Wrong(f"an equivalent layout of {name}.yaml changed θ")
        if must == "refuse_or_note":
            raise Wrong(f"{how}: accepted without a word (the value is silently the default)")
        for node in ("plant", "controller"):
            for pname, value in (got.get(node) or {}).items():
                p = table.get((node, pname))
                if p is not None and isinstance(value, (int, float)) and not isinstance(value, bool) and not in_range(p, value):
                    raise Wrong(f"{how}: ran with {pname} = {value!r}, outside [{p.low:g}, {p.high:g}]")
        return "accepted"
    return Case("scenario YAML", f"{name}.yaml {how}", {"mode": "cli", "argv": argv}, check,
                "an equivalent layout (section keys, order, flow/block, spellings rcl reads alike, comments, CRLF): "
                "the shipped file's metrics; a changed value, a later section, an added or removed key: that value "
                "in metrics.json; a value rcl and YAML 1.1 read differently, a duplicate key, a wrong type: refused; "
                "a typo'd key or section: refused or noted")


# --- kind: CSV for identify ----------------------------------------------------------------------

def plant_rows(I, c, k, b, dt, n, rng, excitation, amplitude=1.0):
    """θ, q, u of I θ'' = u + b − c q − k θ under a held moment u of the given amplitude (classic
    RK4, independent of pitch_sim's integrator), from θ = q = 0."""
    period = max(5, n // rng.randint(4, 12))
    moments, u = [], 0.0
    for j in range(n):
        if excitation == "square":
            u = amplitude if (j // period) % 2 else -amplitude
        elif excitation == "steps":
            if j % period == 0:
                u = amplitude * rng.uniform(-1, 1)
        else:  # chirp
            u = amplitude * math.sin(2 * math.pi * (0.5 + 3.0 * j / n) * j / max(n, 1) * 4.0)
        moments.append(u)
    return rk4_held(I, c, k, b, dt, moments)


def rk4_held(I, c, k, b, dt, moments):
    """(θ_n, q_n, u_n) of I θ'' = u + b − c q − k θ from θ = q = 0, each u_n held over one classic
    RK4 step of dt (written here, independent of pitch_sim's integrator)."""
    theta, q = 0.0, 0.0
    rows = []
    for u in moments:
        rows.append((theta, q, u))

        def f(th, qq):
            return qq, (u + b - c * qq - k * th) / I
        k1 = f(theta, q)
        k2 = f(theta + dt / 2 * k1[0], q + dt / 2 * k1[1])
        k3 = f(theta + dt / 2 * k2[0], q + dt / 2 * k2[1])
        k4 = f(theta + dt * k3[0], q + dt * k3[1])
        theta += dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        q += dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return rows


def gen_identify_csv(rng, box, refs):
    """A response of a known plant (I, c, k, b) sampled at Δt from 10 ms to 1 ns (the plant scaled
    so that a few of its periods fit in the record), at times from 0 or an epoch-like offset;
    then jittered, gapped, made non-monotone, given hostile cells, reordered columns, CRLF, or
    replaced by random numbers."""
    dt = rng.choice([1e-2, 1e-3, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-9])
    n = rng.choice([400, 1000, 2500])
    span = n * dt
    w = rng.uniform(4, 12) * 2 * math.pi / span  # ω_n: a few periods in the record
    I = 10 ** rng.uniform(-1, 1)
    k = I * w * w
    c = 2 * rng.uniform(0.1, 0.8) * math.sqrt(k * I)
    amplitude = 0.2 * k  # (θ of order 0.1 rad whatever the scale)
    b = rng.choice([0.0, 0.0, 0.05 * amplitude])
    excitation = rng.choice(["square", "steps", "chirp"])
    t0 = rng.choice([0.0, 0.0, 0.0, 5.0, 1.7e9, 2.1e9])
    rows = plant_rows(I, c, k, b, dt, n, rng, excitation, amplitude)
    times = [t0 + j * dt for j in range(n)]
    transform = rng.choices(["clean", "jitter", "gap", "non-monotone", "cells", "columns", "format", "noise", "few"],
                            [4, 2, 2, 2, 2, 2, 1, 1, 1])[0]
    header = ["t", "theta", "q", "moment"]
    table = [[times[j], *rows[j]] for j in range(n)]
    rule = "estimates"
    how = f"I={I:.3g} c={c:.3g} k={k:.3g} b={b:.3g} Δt={dt:g} n={n} t0={t0:g} {excitation}; {transform}"
    if transform == "jitter":
        s = rng.choice([1e-9, 1e-3, 0.05, 0.3])
        for r in table[1:]:
            r[0] += rng.gauss(0, s * dt)
        how += f" σ={s:g}Δt"
        rule = "estimates or refuse or note"
    elif transform == "gap":
        a = rng.randrange(10, n - 60)
        del table[a:a + rng.randint(1, 50)]
        rule = "estimates or refuse or note"
    elif transform == "non-monotone":
        j = rng.randrange(5, len(table) - 5)
        what = rng.choice(["swap", "repeat", "back"])
        if what == "swap":
            table[j][0], table[j + 1][0] = table[j + 1][0], table[j][0]
        elif what == "repeat":
            table[j + 1][0] = table[j][0]
        else:
            for r in table[j:]:
                r[0] -= 5 * dt
        how += f" {what}@{j}"
        rule = "refuse or note"
    elif transform == "cells":
        for _ in range(rng.randint(1, 4)):
            r = rng.choice(table)
            r[rng.randrange(4)] = rng.choice(["nan", "inf", "-inf", "1e308", "", "x", "NaN", "1e400", "0x10", "1,5"])
        rule = "refuse or note"
    elif transform == "columns":
        order = rng.sample(range(4), 4)
        header = [header[i] for i in order]
        table = [[r[i] for i in order] for r in table]
        if rng.random() < 0.5:
            header.append("theta_ref")
            table = [r + [0.0] for r in table]
        how += " " + ",".join(header)
    elif transform == "noise":
        table = [[times[j], rng.gauss(0, 1), rng.gauss(0, 1), rng.gauss(0, 1)] for j in range(n)]
        rule = "poor fit"
    elif transform == "few":
        table = table[:rng.choice([0, 1, 2, 5])]
        rule = "refuse"
    eol = "\r\n" if transform == "format" and rng.random() < 0.5 else "\n"
    sep = ", " if transform == "format" and eol == "\n" else ","
    text = sep.join(header) + eol + eol.join(sep.join(v if isinstance(v, str) else repr(v) for v in r) for r in table) + eol
    path = box / "series.csv"
    path.write_text(text)
    js = box / "r.json"
    argv = ["identify", str(path), "--json", str(js)] + (["--no-bias"] if b == 0 and rng.random() < 0.3 else [])

    def check(answer):
        v = basic(answer, "identify", must_name=str(path) if answer["code"] == 2 and rule == "refuse" else None)
        if v:
            return v
        check_written(answer)
        data = json.loads(js.read_text())
        noted = any(line.startswith("  ") for line in answer["out"].splitlines())
        if rule == "refuse":
            raise Wrong(f"identify fitted {len(table)} samples")
        if rule == "refuse or note" and not noted:
            raise Wrong(f"{transform}: identify accepted the series without a word "
                        f"(I = {data['estimates']['inertia']:.6g})")
        if rule == "poor fit":
            if data["fit"]["r2_theta"] >= 0.999:
                raise Wrong(f"random numbers fitted with R²(θ) = {data['fit']['r2_theta']}")
            return "accepted"
        truth = {"inertia": I, "damping": c, "stiffness": k, "bias": b}
        if "--no-bias" in argv:
            truth.pop("bias")
        try:
            check_estimates(data, truth, rel=2e-3, what="noise-free data")
        except Wrong as exc:
            se = data["standard_errors"]
            wide = all(abs(data["estimates"][n] - truth[n]) <= 3 * (se.get(n) or 0) for n in truth)
            if not wide:
                raise Wrong(f"{exc} (Δt = {data.get('dt')!r} s; interval does not cover it)") from None
        return "noted" if noted else "accepted"
    return Case("identify CSV", how, {"mode": "cli", "argv": argv}, check,
                "noise-free response of a known plant: accepted estimates within 0.2 % of I, c, k, b (or their stated "
                "3σ covers the truth); times not increasing, bad cells, too few rows: refused or noted; random "
                "numbers: a poor fit (R²(θ) < 0.999)")


# --- kind: MCAP content --------------------------------------------------------------------------

def gen_mcap_content(rng, box, refs):
    """A log written with the mcap and mcap_ros2 writers whose content is mutated (mcap_content.py):
    analyze, identify and the replay's reading of it, each judged by the mutation's rule."""
    names = sorted(mcap_content.MUTATIONS)
    name = rng.choice(names)
    apply, rules = mcap_content.MUTATIONS[name]
    base = refs.base()
    log = mcap_content.Log(base)
    apply(log, rng)
    path = box / "content.mcap"
    wrote = mcap_content.write(path, base, log)
    plots = rng.random() < 0.15
    out = box / "a"
    js = box / "id.json"
    requests = {"analyze": {"mode": "cli", "argv": ["analyze", str(path), "--out", str(out)] + ([] if plots else ["--no-plots"])},
                "identify": {"mode": "cli", "argv": ["identify", str(path), "--json", str(js)]},
                "replay": {"mode": "replay", "params": {"path": str(path)}}}

    def check(answer):
        parts = answer["parts"]
        ref, ref_out = refs.analyzed()
        verdicts = []
        # analyze
        a = parts["analyze"]
        rule = rules["analyze"]
        v = basic(a, "analyze")
        if v:
            if rule in ("same", "two_loops"):
                raise Broken(f"analyze refused a log that says what the intact one says: {a['err'].strip()}")
            verdicts.append(v)
        else:
            check_written(a)
            if rule == "two_loops":
                folders = sorted(p for p in out.iterdir() if p.is_dir())
                if len(folders) != 2:
                    raise Wrong(f"two loops in the log, analyze wrote {[p.name for p in folders]}")
                for f in folders:
                    diff = metric_differences(json.loads((f / "metrics.json").read_text())["metrics"], ref["metrics"])
                    if diff:
                        raise Wrong(f"loop {f.name}: metrics differ from the intact log: {diff[:3]}")
                verdicts.append("accepted")
            else:
                summary = json.loads((out / "metrics.json").read_text())
                m = summary["metrics"]
                noted = (bool(set(summary["notes"]) - set(ref["notes"])) or summary["problem"] or not summary["complete"]
                         or m.get("final_value_note") != ref["metrics"]["final_value_note"] or m.get("not_applicable"))
                bad = non_finite_metrics(m)
                if bad:
                    raise Wrong(f"analyze: exit 0 with non-finite metrics {bad}")
                if plots and not (out / "response.png").exists():
                    raise Broken("figures on, but no response.png")
                diff = metric_differences(m, ref["metrics"])
                if rule == "same" and diff:
                    raise Wrong(f"analyze: metrics differ from the intact log's: {diff[:3]}")
                if rule == "same_or_refuse" and metric_differences(m, ref["metrics"], rel=1e-9, abs_tol=1e-6) and not noted:
                    raise Wrong(f"analyze: metrics differ from the intact log's without a note: {diff[:3]}")
                if rule == "refuse_or_note" and not noted:
                    raise Wrong(f"analyze: {name} analysed without a word (θ_final {m['y_final']!r} from "
                                f"{m['final_value_source']}, OS {m['overshoot']!r} %)")
                verdicts.append("noted" if noted else "accepted")
        # identify
        i = parts["identify"]
        rule = rules["identify"]
        ref_id, ref_id_out = refs.cached("identify_full", lambda: _identify_ref(refs, refs.log()[0]))
        v = basic(i, "identify")
        if v:
            if rule == "same" and not ("namespace" in i["err"] and log.second_loop):
                raise Broken(f"identify refused a log that says what the intact one says: {i['err'].strip()}")
            verdicts.append(v)
        else:
            if rule == "refuse":
                raise Wrong("identify fitted one of two loops without --namespace")
            data = json.loads(js.read_text())
            extra_lines = set(line for line in i["out"].splitlines() if line.startswith("  ")) - set(
                line for line in ref_id_out.splitlines() if line.startswith("  "))
            noted = bool(extra_lines)
            if any(not math.isfinite(data["estimates"][n]) for n in ("inertia", "damping", "stiffness")):
                raise Wrong(f"identify: non-finite estimates {data['estimates']}")
            same = all(same_number(data["estimates"][n], ref_id["estimates"][n], rel=1e-9, abs_tol=1e-12)
                       for n in ("inertia", "damping", "stiffness"))
            if rule == "same" and not same:
                raise Wrong(f"identify: estimates differ from the intact log's: {data['estimates']} vs {ref_id['estimates']}")
            if rule == "same_or_refuse" and not same and not noted:
                raise Wrong(f"identify: estimates differ without a note: {data['estimates']}")
            if rule == "refuse_or_note" and not noted:
                raise Wrong(f"identify: {name} fitted without a word (I = {data['estimates']['inertia']:.6g}, "
                            f"c = {data['estimates']['damping']:.6g}, k = {data['estimates']['stiffness']:.6g})")
            verdicts.append("noted" if noted else "accepted")
        # replay
        r = parts["replay"]
        rule = rules["replay"]
        v = basic(r, "replay")
        if v:
            if rule == "same":
                raise Broken(f"the replay refused a readable log: {r['err'].strip()}")
            verdicts.append(v)
        else:
            plan = r["plan"]
            total = sum(len(v) for v in wrote.values())
            mismatched = log.state_schema[0] != log.state_schema[1] or log.moment_schema[0] != log.moment_schema[1]
            if rule == "refuse_or_note" and mismatched and not plan["note"]:
                raise Wrong(f"the replay would publish {sorted(plan['channels'].items())} with schema names that are "
                            "not their definitions, without a word")
            left_out = set(wrote) - set(plan["channels"])
            unsaid = [t for t in left_out if not (plan["note"] and t in plan["note"])]
            if unsaid:
                raise Wrong(f"the replay leaves out {sorted(unsaid)} without a word")
            total = sum(len(wrote[t]) for t in plan["channels"] if t in wrote)
            if plan["count"] != total:
                raise Wrong(f"the replay plans {plan['count']} messages, its channels hold {total}")
            if not plan["ordered"]:
                raise Wrong("the replay's messages are not in log-time order")
            verdicts.append("noted" if plan["note"] else "accepted")
        return "refused" if "refused" in verdicts and "noted" not in verdicts else (
            "noted" if "noted" in verdicts or "refused" in verdicts else "accepted")
    return Case("MCAP content", f"{name}" + (" (figures)" if plots else ""), {"mode": "multi", "requests": requests},
                check, "per mutation (mcap_content.MUTATIONS): same → the intact log's metrics and estimates; "
                "refuse_or_note → refused or a note; two loops → one row per loop, identify needs --namespace; the "
                "replay plans every message written, in order, and says so when a schema is not its definition")


# --- kind: output paths --------------------------------------------------------------------------

class Targets:
    """Output targets made in ``box``: a file, a folder, a path under a file, device nodes (mknod
    c 1 3 and c 1 7: like /dev/null and /dev/full, but ours, under /tmp), a FIFO, symlinks (to a
    file, a folder, a device node of ours, nowhere, a loop), a 300-character name, a read-only
    mount and a full one (``References.mounts``), a /proc path that cannot exist."""

    def __init__(self, box):
        self.box = Path(box)
        (self.box / "file").write_text("x")
        (self.box / "folder").mkdir(exist_ok=True)
        self.special = {}
        for name, minor in (("null", 3), ("full", 7)):
            try:
                os.mknod(self.box / name, 0o644 | stat.S_IFCHR, os.makedev(1, minor))
                self.special[name] = self.box / name
            except OSError:
                pass
        os.mkfifo(self.box / "fifo")
        self.special["fifo"] = self.box / "fifo"
        for name, to in (("link_file", "file"), ("link_folder", "folder"), ("link_null", "null"),
                         ("dangling", "nowhere"), ("loop_a", "loop_b"), ("loop_b", "loop_a"), ("link_fifo", "fifo")):
            os.symlink(self.box / to, self.box / name)
            self.special[name] = self.box / name

    def snapshot(self):
        out = {}
        for name, p in self.special.items():
            try:
                st = p.lstat()
                out[name] = (stat.S_IFMT(st.st_mode), st.st_rdev, st.st_ino, os.readlink(p) if p.is_symlink() else None)
            except OSError as exc:
                out[name] = exc.errno
        return out


FOLDER_WRITERS = ("simulate", "sweep", "study", "analyze", "layouts", "run --out")
FILE_WRITERS = ("identify --json", "identify --plot", "run --record")


def gen_output_paths(rng, box, refs):
    """Every writer at every kind of target (Targets); figures on for a third of simulate's."""
    t = Targets(box)
    writer = rng.choice(FOLDER_WRITERS + FILE_WRITERS)
    names = ["file", "folder", "file/under", "new/deep/er", "null", "full", "fifo", "link_file", "link_folder",
             "link_null", "dangling", "loop_a", "link_fifo", "a" * 300, "..", "ünï", "ro", "ro/sub", "full_disk",
             "full_disk/sub", "/proc/fz17_nope/x", "/proc/self/fz17_nope", ""]
    if refs.mounts is None:
        names = [n for n in names if not n.startswith(("ro", "full_disk"))]
    choice = rng.choice(names)
    if choice.startswith("/proc"):
        target = choice
    elif choice.startswith("ro"):
        target = "{RO}" + choice[2:]
    elif choice.startswith("full_disk"):
        target = "{FULL}" + choice[len("full_disk"):]
    elif choice == "":
        target = ""
    else:
        target = str(t.box / choice)
    log, _ = refs.log()
    csv_path = refs.folder / "sim_pd" / "trajectory.csv"
    refs.simulate("pd")
    plots = writer == "simulate" and rng.random() < 0.35
    argv = {"simulate": ["simulate", "validation", "--duration", "0.5", "--out", target] + ([] if plots else ["--no-plots"]),
            "sweep": ["sweep", "pd", "--kp", "2,4", "--duration", "3", "--no-plots", "--scheduler", "sync", "--out", target],
            "study": ["study", "scenarios", "--quick", "--out", target],
            "analyze": ["analyze", str(log), "--no-plots", "--out", target],
            "layouts": ["layouts", "--out", target],
            "run --out": ["run", "pd", "--duration", "0.5", "--no-record", "--out", target],
            "identify --json": ["identify", str(csv_path), "--json", target],
            "identify --plot": ["identify", str(csv_path), "--plot", target],
            "run --record": ["run", "pd", "--duration", "0.5", "--record", target]}[writer]
    command = argv[0]
    file_writer = writer in FILE_WRITERS
    before = t.snapshot()
    full_disk = "{FULL}" in target
    special_target = choice in ("null", "full", "fifo", "link_null", "link_fifo", "dangling", "loop_a", "file/under",
                                "a" * 300) or choice.startswith(("/proc", "ro"))
    if not file_writer and choice in ("file", "link_file"):
        special_target = True
    if file_writer and choice in ("folder", "link_folder", ".."):
        special_target = True
    if writer == "identify --plot" and choice in ("null", "full", "fifo", "link_null", "link_fifo", "dangling", "loop_a",
                                                  "link_file", "file"):
        special_target = False  # (--plot PATH writes PATH.png and PATH.svg beside it)
    anything = choice == ""  # (an empty path: the option unset, or refused)
    if writer == "run --record" and choice in ("file", "link_file"):
        special_target = True  # (never overwritten)
    if writer == "run --record" and choice == "dangling":
        special_target = False  # (the recorder may create the link's target, or refuse)

    def check(answer):
        after = t.snapshot()
        changed = {k: (before[k], after[k]) for k in before if before[k] != after[k]}
        if changed:
            raise Broken(f"{writer} {choice!r}: replaced or changed {sorted(changed)} (a device node, FIFO or symlink "
                         f"must be refused or written through, never replaced)")
        for p in t.box.rglob(".*.partial-*"):
            raise Broken(f"partial file left: {p}")
        v = basic(answer, command)
        if v:
            for p in t.box.rglob("*"):
                if p.is_file() and not p.is_symlink() and p.suffix in (".csv", ".json", ".png", ".svg", ".xml", ".md"):
                    problem = complete_file(p)
                    if problem:
                        raise Broken(f"after the refusal: {problem}")
            return v
        if anything:
            return "accepted"
        if answer["code"] == "started":
            # (a 0.5 s run: about 55 kB of log or 65 kB of trajectory.csv; less free space must be refused)
            if special_target or (full_disk and case_request.get("free_bytes", 0) < 70 << 10):
                raise Wrong(f"{writer} {choice!r}: run would start with an output it cannot write "
                            f"({case_request.get('free_bytes')} bytes free)" if full_disk else
                            f"{writer} {choice!r}: run would start with an output it cannot write")
            return "accepted"
        if special_target and choice not in ("null", "full", "link_null", "fifo", "link_fifo"):
            raise Wrong(f"{writer} {choice!r}: exit 0 for an output that cannot be written there")
        check_written(answer)
        if not written(answer["out"]):
            raise Wrong(f"{writer} {choice!r}: exit 0 and nothing written")
        if choice in ("null", "full", "link_null") and writer != "identify --plot":
            raise Wrong(f"{writer} {choice!r}: exit 0 writing 'through' a device node: the output is lost")
        return "accepted"
    case_request = {"mode": "cli", "argv": argv, "fifo_reader": str(t.box / "fifo")}
    return Case("output paths", f"{writer} → {choice[:40]!r}" + (" (figures)" if plots else ""), case_request, check,
                "exit 0 with every reported output whole and regular (not written 'through' a device node), or one "
                "line; a device node, FIFO or symlink is never replaced (lstat before and after), no partial file, "
                "nothing incomplete after a refusal; a folder writer refuses a file, device, FIFO, read-only mount, "
                "/proc; run never starts into an output it cannot write (a full tmpfs with less than the run's "
                "~70 kB free)")


KINDS = {"simulate flags": gen_simulate_flags, "run flags": gen_run_flags, "analyze flags": gen_analyze_flags,
         "identify flags": gen_identify_flags, "sweep flags": gen_sweep_flags, "sweep grammar": gen_sweep_grammar,
         "study flags": gen_study_flags, "layouts flags": gen_layouts_flags, "replay parameters": gen_replay_params,
         "scenario YAML": gen_scenario_yaml, "identify CSV": gen_identify_csv, "MCAP content": gen_mcap_content,
         "output paths": gen_output_paths}


# --- running a case (the campaign's driver; the tests in this process) --------------------------

class Mounts:
    """A read-only tmpfs and ``n`` small ones to fill, under ``folder`` (root only); ``close()``
    unmounts them."""

    SIZE = 256 << 10

    def __init__(self, folder, n=2):
        import subprocess
        import threading
        self.folder = Path(folder)
        self.ro = self.folder / "ro"
        self.full = [self.folder / f"full{k}" for k in range(n)]
        self.free = list(self.full)
        self.lock = threading.Lock()
        self.mounted = []
        for path, opts in [(self.ro, "ro,size=64k")] + [(p, f"size={self.SIZE}") for p in self.full]:
            path.mkdir(parents=True, exist_ok=True)
            subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], check=True)
            self.mounted.append(path)

    def acquire(self, rng_free):
        with self.lock:
            path = self.free.pop()
        import shutil
        for p in path.iterdir():
            shutil.rmtree(p) if p.is_dir() and not p.is_symlink() else p.unlink()
        try:
            with open(path / "filler", "wb") as fh:
                fh.write(bytes(max(0, self.SIZE - rng_free)))
        except OSError:
            pass
        return path

    def release(self, path):
        with self.lock:
            self.free.append(path)

    def close(self):
        import subprocess
        for path in reversed(self.mounted):
            subprocess.run(["umount", "-l", str(path)])
        self.mounted = []


class FifoReader:
    """Drains a FIFO while a case runs (a writer that opens it does not block for want of a reader)."""

    def __init__(self, path):
        import threading
        self.fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        self.stop = False
        self.thread = threading.Thread(target=self._drain, daemon=True)
        self.thread.start()

    def _drain(self):
        import select
        while not self.stop:
            ready, _, _ = select.select([self.fd], [], [], 0.1)
            if ready:
                try:
                    os.read(self.fd, 1 << 16)
                except BlockingIOError:
                    pass

    def close(self):
        self.stop = True
        self.thread.join(2)
        os.close(self.fd)


def prepare(case, refs, seed):
    """Put the shared resources into a case's request (a full mount, the read-only one, a FIFO
    reader); returns the function that releases them."""
    import random
    request = case.request
    held, reader = None, None
    argv = request.get("argv", [])
    if any("{FULL}" in str(a) for a in argv):
        request["free_bytes"] = random.Random(seed).choice([0, 4096, 8192, 65536, 160 << 10])
        held = refs.mounts.acquire(request["free_bytes"])
    if any("{RO}" in str(a) or "{FULL}" in str(a) for a in argv):
        request["argv"] = [str(a).replace("{RO}", str(refs.mounts.ro)).replace("{FULL}", str(held)) for a in argv]
    if request.get("fifo_reader") and Path(request["fifo_reader"]).exists():
        reader = FifoReader(request["fifo_reader"])

    def release():
        if reader is not None:
            reader.close()
        if held is not None:
            refs.mounts.release(held)
    return release


def run_process(request, marker):
    """A real process case: ``pitch-sim ARGV`` (or ARGV itself with "raw") on its ROS domain;
    the answer also lists the processes it left behind (found by ``marker`` in their environment;
    they are stopped)."""
    import signal
    import subprocess
    env = {**os.environ, "ROS_DOMAIN_ID": str(request["domain"]), "FZ17_CASE": marker,
           "OPENBLAS_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    argv = request["argv"] if request.get("raw") else [str(ROOT / ".venv" / "bin" / "pitch-sim"), *request["argv"]]
    try:
        done = subprocess.run(argv, capture_output=True, text=True, timeout=request["timeout"], env=env, cwd=request.get("cwd"))
        answer = {"code": done.returncode, "out": done.stdout, "err": done.stderr, "plan": None}
    except subprocess.TimeoutExpired as exc:
        answer = None
        _ = exc
    left = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            if f"FZ17_CASE={marker}".encode() in Path(f"/proc/{pid}/environ").read_bytes().split(b"\0"):
                left.append(int(pid))
        except OSError:
            pass
    for pid in left:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    if answer is not None and left:
        answer["err"] += f"\n[campaign] {len(left)} process(es) left running after exit: {left}"
        answer["leftover"] = left
    return answer
