"""A log's content checked as strictly as a parameter (issue 17 §5, issue 18 §1): the joint by
name, time that goes backwards, values beyond ±1e100, a scenario whose plant did not fly the
run, several loops in one log (namespaces), the scenario the nodes announced, and the replay's
reading of the same files without a ROS graph."""

import json
from dataclasses import replace
import subprocess
import sys

import numpy as np
import pytest
from test_analyze import engine_log

from pitch_sim.analysis import recorded_run
from pitch_sim.base.resources import config_path
from pitch_sim.base.validation import LogError, ParameterError
from pitch_sim.core.scenario import Scenario
from pitch_sim.logs import rosbag_schema
from pitch_sim.logs.replay_plan import due, load_messages, parse_remaps, plan

pytest.importorskip("rclpy")  # (rclpy's serializer writes the test logs; the code under test never imports it)

PD = Scenario.from_yaml(config_path("pd"))
JS, F64 = "sensor_msgs/msg/JointState", "std_msgs/msg/Float64"


def cli(*args):
    """pitch-sim in a subprocess without rclpy (the analysis must not need it)."""
    code = "import sys; sys.modules['rclpy'] = None\nfrom pitch_sim.cli import main\nsys.exit(main(sys.argv[1:]))"
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True, timeout=120)


def write_log(path, states, namespace="", moments=None, announcements=(), scenario=None, schemas=None):
    """A log of JointState ``states`` [(stamp_ns, names, positions, velocities, efforts)] on
    ``<namespace>/pitch/state`` (in that order; state k published at 1 s + 2k ns), optional
    Float64 moments, pitch/parameters announcements [(node, {name: value}[, publish time ns])]
    and the scenario in the metadata record. ``schemas``: {type: (schema name, type whose
    definition it holds)} to write other schemas than the types' own."""
    from mcap.writer import CompressionType, Writer
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64, String

    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=16384, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="test")
        if scenario is not None:
            w.add_metadata("pitch_sim", {"scenario_yaml": scenario.to_yaml(), "scenario_file": "pd.yaml"})
        ids = {}
        for name, type_name in (("pitch/state", "sensor_msgs/msg/JointState"), ("pitch/moment", "std_msgs/msg/Float64"),
                                ("pitch/parameters", "std_msgs/msg/String")):
            schema_name, defined = (schemas or {}).get(type_name, (type_name, type_name))
            sid = w.register_schema(schema_name, "ros2msg", rosbag_schema.full_definition(defined).encode())
            ids[name] = w.register_channel(f"{namespace}/{name}", "cdr", sid,
                                           rosbag_schema.channel_metadata([rosbag_schema.qos_dict()]))
        for k, (node, values, *when) in enumerate(announcements):
            data = json.dumps({"node": node, "params_files": ["/x/pd.yaml"], "parameters": values})
            at = when[0] if when else k + 1
            w.add_message(ids["pitch/parameters"], log_time=at, data=serialize_message(String(data=data)),
                          publish_time=at)
        for k, (stamp, names, pos, vel, eff) in enumerate(states):
            m = JointState(name=names, position=pos, velocity=vel, effort=eff)
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            w.add_message(ids["pitch/state"], log_time=10**9 + 2 * k, data=serialize_message(m), publish_time=10**9 + 2 * k)
            if moments is not None:
                w.add_message(ids["pitch/moment"], log_time=10**9 + 2 * k + 1,
                              data=serialize_message(Float64(data=float(moments[k]))), publish_time=10**9 + 2 * k + 1)
        w.finish()
    return path


def pd_states(joint=("pitch",), extra=None):
    """The PD scenario's trajectory as states of the given joint names (the pitch values where
    the joint 'pitch' is; ``extra`` for the others)."""
    from pitch_sim.sim.engine import simulate_scenario

    tr = simulate_scenario(PD)
    out = []
    for n in range(tr.t.size):
        values = {"pitch": (tr.theta[n], tr.q[n], tr.moment[n - 1] if n else 0.0)}
        row = [values.get(j, extra or (99.0, 0.0, 0.0)) for j in joint]
        out.append((n * 1_000_000, list(joint), [r[0] for r in row], [r[1] for r in row], [r[2] for r in row]))
    return tr, out


def test_the_joint_is_taken_by_name(tmp_path):
    tr, states = pd_states(joint=("roll", "pitch"))  # 'roll' = 99 first
    run = recorded_run.load_run(write_log(tmp_path / "two.mcap", states, scenario=PD))
    np.testing.assert_array_equal(run.theta, tr.theta)
    _, roll = pd_states(joint=("roll",))
    done = cli("analyze", write_log(tmp_path / "roll.mcap", roll, scenario=PD), "--no-plots", "--out", tmp_path / "o")
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1, done.stderr
    assert "have no joint named 'pitch'" in done.stderr and "joints ['roll']" in done.stderr


def test_a_joint_named_twice_is_not_taken_for_the_pitch(tmp_path):
    """name = ['pitch', 'pitch'] with the first = 99: which one is the pitch? Neither is taken
    (issue 17 audit 9: analyze gave θ_final 99, exit 0); the refusal says so in one line."""
    _, states = pd_states()
    twice = [(stamp, ["pitch", "pitch"], [99.0, *pos], [0.0, *vel], [0.0, *eff])
             for stamp, _, pos, vel, eff in states]
    done = cli("analyze", write_log(tmp_path / "twice.mcap", twice, scenario=PD), "--no-plots", "--out", tmp_path / "o")
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1, done.stderr
    assert "6001 message(s) have no joint named 'pitch', or more than one (joints ['pitch', 'pitch'])" in done.stderr
    some = states[:3000] + twice[3000:3010] + states[3010:]  # ten such states among good ones: dropped, said
    run = recorded_run.load_run(write_log(tmp_path / "some.mcap", some, scenario=PD))
    assert run.t.size == 5991 and float(np.max(run.theta)) < 1.0
    assert "10 message(s) lack what the topic contract needs (e.g. joints ['pitch', 'pitch']" in recorded_run.salvage_note(run)


def test_time_going_backwards_is_refused_and_a_restart_is_a_new_run(tmp_path):
    _, states = pd_states()
    shuffled = states[:100] + states[300:200:-1] + states[301:]
    done = cli("analyze", write_log(tmp_path / "back.mcap", shuffled, scenario=PD), "--no-plots", "--out", tmp_path)
    assert done.returncode == 2 and "time goes backwards at state 101" in done.stderr, done.stderr
    done = cli("identify", tmp_path / "back.mcap")
    assert done.returncode == 2 and "time goes backwards" in done.stderr and "Traceback" not in done.stderr
    restarted = states[:500] + states  # the stamps go back to the first one: a restarted plant
    run = recorded_run.load_run(write_log(tmp_path / "restart.mcap", restarted, scenario=PD))
    assert run.t.size == 6001 and any("2 runs in the log" in n for n in run.notes)


def test_values_beyond_the_bound_are_refused_naming_the_state(tmp_path):
    _, states = pd_states()
    states[2500] = (states[2500][0], ["pitch"], [1e308], [0.0], [0.0])
    done = cli("analyze", write_log(tmp_path / "big.mcap", states, scenario=PD), "--no-plots", "--out", tmp_path)
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1
    assert "state 2500 (t = 2.5 s) has position θ = 1e+308; a state must be finite and within ±1e+100" in done.stderr
    csv = tmp_path / "big.csv"
    csv.write_text("t,theta,q,moment\n" + "".join(f"{k * 0.01},{1e308 if k == 50 else 0.001 * k},0,1\n" for k in range(100)))
    done = cli("identify", csv)
    assert done.returncode == 2 and "must be within ±1e+100" in done.stderr and "Traceback" not in done.stderr


@pytest.mark.parametrize("schemas", [
    {JS: (F64, JS), F64: (JS, F64)},  # the names swapped, each with its definition
    {JS: (JS, F64), F64: (F64, JS)},  # the definitions swapped under the right names
])
def test_a_channel_whose_schema_is_not_of_its_name_is_refused(tmp_path, schemas):
    """A schema named Float64 that defines JointState (or the reverse) would be decoded as one
    type and read as the other: the channel is refused with the rule, in one line, by analyze,
    identify and the replay's reading (an AttributeError traceback before)."""
    tr, states = pd_states()
    log = write_log(tmp_path / "swap.mcap", states, moments=tr.moment, scenario=PD, schemas=schemas)
    for command in (["analyze", log, "--no-plots", "--out", tmp_path / "o"], ["identify", log]):
        done = cli(*command)
        assert done.returncode == 2 and len(done.stderr.splitlines()) == 1, done.stderr
        assert "channel /pitch/state: its schema is named" in done.stderr, done.stderr
        assert "(a channel's definition must declare its type's fields); the channel and its 6001 message(s) " \
               "not used" in done.stderr
    with pytest.raises(LogError, match="no message to replay .*channel /pitch/moment: its schema is named"):
        load_messages(log)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 1e308])
def test_commands_that_are_no_finite_number_are_not_used_and_said(tmp_path, bad):
    """/pitch/moment values were never checked (issue 17 audit, lesser gaps): NaN, inf or 1e308
    commands (which a plant refuses, applying its policy) are not used, with a note; the
    metrics are those of the states, as with clean commands; the last command NaN holds the last
    applied moment."""
    tr, states = pd_states()
    clean = recorded_run.load_run(write_log(tmp_path / "clean.mcap", states, moments=tr.moment, scenario=PD))
    moments = np.array(tr.moment, float)
    moments[[4000, 6000]] = bad
    run = recorded_run.load_run(write_log(tmp_path / "bad.mcap", states, moments=moments, scenario=PD))
    note = next(n for n in run.notes if n.startswith("/pitch/moment: 2 of 6001 commands are not finite numbers "
                                                     "within ±1e+100 (first: message 4000 = "))
    assert note.endswith("not used (the states carry the moment the plant applied)")
    np.testing.assert_array_equal(run.moment[:-1], clean.moment[:-1])
    assert np.isfinite(run.moment[-1]) and run.moment[-1] == run.moment[-2]
    assert recorded_run.run_metrics(run).as_dict() == recorded_run.run_metrics(clean).as_dict()


def test_a_scenario_whose_plant_did_not_fly_the_run_is_not_trusted(tmp_path):
    """The log was flown with k = 2; analysed under a file that says k = 5 the model's θ_final
    would give an overshoot of 104.67 %: the plant check refuses the model and says why."""
    log = tmp_path / "pd.mcap"
    engine_log(log, PD)
    other = tmp_path / "other.yaml"
    other.write_text(config_path("pd").read_text().replace("stiffness: 2.0", "stiffness: 5.0"))
    done = cli("analyze", log, "--scenario", other, "--no-plots", "--out", tmp_path / "a")
    assert done.returncode == 0, done.stderr
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())["metrics"]
    assert m["final_value_source"] != "model"
    assert "the scenario's plant (I=1, c=0.5, k=5, Δt=0.001 s) does not reproduce the recorded states" \
        in m["final_value_note"]
    same = cli("analyze", log, "--scenario", "pd", "--no-plots", "--out", tmp_path / "b")
    assert json.loads((tmp_path / "b" / "metrics.json").read_text())["metrics"]["final_value_source"] == "model", same.stderr


@pytest.mark.parametrize("name", ["step_c0.5", "validation"])
def test_an_open_loop_scenario_is_checked_against_the_recorded_moments(tmp_path, name):
    """A PD log analysed under an open-loop scenario of the same plant: the plant check passes,
    but the recorded moments are the controller's, not the scenario's input, so the model's
    θ_final (0.5 rad for step_c0.5, 0 for validation: the data settle at 1/6) is not used and
    the note says why (issue 17 audit 5); the open-loop log under its own scenario keeps it."""
    log = tmp_path / "pd.mcap"
    engine_log(log, PD)
    done = cli("analyze", log, "--scenario", name, "--no-plots", "--out", tmp_path / "a")
    assert done.returncode == 0, done.stderr
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())["metrics"]
    assert m["final_value_source"] != "model" and m["y_final"] == pytest.approx(1 / 6, abs=0.01)
    assert "the recorded moments are not the open-loop scenario's input" in m["final_value_note"]
    assert "a controller or another input drove this run" in done.stdout
    own = Scenario.from_yaml(config_path(name))
    engine_log(tmp_path / "open.mcap", own)
    done = cli("analyze", tmp_path / "open.mcap", "--scenario", name, "--no-plots", "--out", tmp_path / "b")
    m = json.loads((tmp_path / "b" / "metrics.json").read_text())["metrics"]
    assert m["final_value_source"] == "model" and "drove this run" not in done.stdout, done.stdout


def test_several_loops_in_one_log_each_analysed_or_chosen_by_namespace(tmp_path):
    """Two vehicles recorded into one file (uav1, uav2): analyze gives a row and a folder for
    each; --namespace chooses one; identify and the replay need it, and say so."""
    from mcap.writer import CompressionType, Writer
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    tr, states = pd_states()
    path = tmp_path / "fleet.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh, chunk_size=16384, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("sensor_msgs/msg/JointState", "ros2msg",
                                rosbag_schema.full_definition("sensor_msgs/msg/JointState").encode())
        ids = {ns: w.register_channel(f"/{ns}/pitch/state", "cdr", sid, {}) for ns in ("uav1", "uav2")}
        for k, (stamp, names, pos, vel, eff) in enumerate(states):
            for j, ns in enumerate(ids):
                m = JointState(name=names, position=[pos[0] * (j + 1)], velocity=[vel[0] * (j + 1)], effort=eff)
                m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
                w.add_message(ids[ns], log_time=10**9 + 2 * k + j, data=serialize_message(m), publish_time=10**9 + 2 * k)
        w.finish()
    done = cli("analyze", path, "--scenario", "pd", "--no-plots", "--out", tmp_path / "all")
    assert done.returncode == 0, done.stderr
    assert "loop /uav1: 6001 states" in done.stdout and "loop /uav2: 6001 states" in done.stdout
    assert {p.name for p in (tmp_path / "all").iterdir()} == {"fleet_uav1", "fleet_uav2"}
    one = recorded_run.load_run(path, namespace="uav2", scenario=PD)
    np.testing.assert_array_equal(one.theta, 2 * tr.theta)
    with pytest.raises(LogError, match="holds 2 loops, in /uav1, /uav2: choose one with --namespace NS"):
        recorded_run.load_run(path)
    with pytest.raises(LogError, match="no loop in namespace /uav3; the log has /uav1, /uav2"):
        recorded_run.load_run(path, namespace="/uav3")
    # --compare of two loops of one log: LOG@NS chooses each file's loop, the runs are named after both
    done = cli("analyze", "--compare", f"{path}@/uav1", f"{path}@uav2", "--scenario", "pd", "--no-plots",
               "--out", tmp_path / "cmp")
    assert done.returncode == 0, done.stderr
    compared = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    assert (compared["a"], compared["b"]) == ("fleet_uav1", "fleet_uav2")
    a, b = compared["metrics"]["fleet_uav1"], compared["metrics"]["fleet_uav2"]
    assert b["peak"] == pytest.approx(2 * a["peak"], rel=1e-9) and a["peak"] > 0
    assert compared["difference_b_minus_a"]["peak"] == pytest.approx(b["peak"] - a["peak"])
    done = cli("analyze", "--compare", path, path, "--no-plots", "--out", tmp_path / "cmp2")
    assert done.returncode == 2 and "choose one with --namespace NS, or per log with LOG.mcap@NS" in done.stderr
    done = cli("analyze", "--compare", f"{path}@/uav1", f"{path}@/uav3", "--no-plots", "--out", tmp_path / "cmp3")
    assert done.returncode == 2 and "no loop in namespace /uav3; the log has /uav1, /uav2" in done.stderr
    done = cli("identify", path)
    assert done.returncode == 2 and "--namespace" in done.stderr
    assert cli("identify", path, "--namespace", "uav1").returncode == 0
    with pytest.raises(ParameterError, match="relative and the log holds the loops /uav1, /uav2"):
        load_messages(path, topics=["pitch/state"])
    channels, messages, _ = load_messages(path, topics=["/uav2/pitch/state"])
    with pytest.raises(ParameterError, match=r"remap='pitch/state:=/x' is invalid: is relative and the log holds "
                                             r"the loops /uav1, /uav2: give the absolute name"):
        plan(path, remap=["pitch/state:=/x"])
    assert list(channels) == ["/uav2/pitch/state"] and len(messages) == 6001


def test_the_scenario_is_what_the_nodes_announced(tmp_path):
    """A by-hand log (no metadata record) analysed with the parameters the plant and
    pd_controller announced on pitch/parameters; a live change during the recording is noted;
    with only the plant's announcement and no controller, the loop was closed from outside."""
    tr, states = pd_states()
    plant = {**PD.plant_params(), "command_publishers": 1}
    controller = {**PD.controller_params(), "qos_depth": 100000, "allow_unstable": False}
    after_the_run = 10**9 + 2 * len(states)  # (announced after the last state: noted, no part of the run)
    path = write_log(tmp_path / "hand.mcap", states, moments=tr.moment - PD.inputs(tr.t),
                     announcements=[("/plant", plant), ("/pd_controller", controller),
                                    ("/pd_controller", {**controller, "kd": 1.5}, after_the_run)])
    run = recorded_run.load_run(path)
    assert run.scenario is not None and run.scenario.name == "pd" and run.scenario.controller.kd == 1.0
    assert run.scenario_source == "pd: plant announced, pd_controller announced" and run.scenario.retunes == ()
    assert any("pd_controller parameters changed during the recording: kd 1.0 → 1.5" in n for n in run.notes)
    engine_log(tmp_path / "file.mcap", PD)
    reference = recorded_run.load_run(tmp_path / "file.mcap")
    assert recorded_run.run_metrics(run).as_dict() == recorded_run.run_metrics(reference).as_dict()
    outside = recorded_run.load_run(write_log(tmp_path / "ext.mcap", states, announcements=[("/plant", plant)]))
    assert outside.scenario.external_controller and recorded_run.run_metrics(outside).final_value_source != "model"


def test_a_live_retune_is_analysed_piecewise(tmp_path):
    """A pd_controller retuned during the run (kp 4 → 6 at t = 3 s, announced between the states it
    came between): the commands are checked against the gains in effect at each step, so the run is
    no "other controller", and θ_final is the model's with the last gains, 1/(k + 6)."""
    from pitch_sim.core.control import PDController
    from pitch_sim.sim.engine import simulate

    class Retuned(PDController):  # kp 6 from the command answering the state at t = 3 s
        def moment(self, theta, q, dt=0.0):
            self.calls = getattr(self, "calls", 0) + 1
            if self.calls == 3001:
                self.configure(kp=6.0)
            return super().moment(theta, q, dt)

    law = Retuned(**{k: v for k, v in PD.controller_params().items()})
    tr = simulate(PD.plant, PD.inputs, law, PD.theta0, PD.q0, PD.dt, PD.duration)
    states = [(n * 1_000_000, ["pitch"], [tr.theta[n]], [tr.q[n]], [tr.moment[n - 1] if n else 0.0])
              for n in range(tr.t.size)]
    plant = {**PD.plant_params(), "command_publishers": 1}
    controller = {**PD.controller_params(), "qos_depth": 100000, "allow_unstable": False}
    retune_at = 10**9 + 2 * 3000 - 1  # between the publications of the states at 2.999 and 3 s
    path = write_log(tmp_path / "retuned.mcap", states, moments=tr.moment - PD.inputs(tr.t),
                     announcements=[("/plant", plant), ("/pd_controller", controller),
                                    ("/pd_controller", {**controller, "kp": 6.0}, retune_at)])
    run = recorded_run.load_run(path)
    assert [(t_from, law.kp) for t_from, _, law in run.scenario.retunes] == [(3.0, 6.0)]
    assert any(n.startswith("pd_controller retuned during the run (from t = 3 s)") for n in run.notes), run.notes
    m = recorded_run.run_metrics(run)
    assert m.final_value_source == "model", m.final_value_note
    assert m.y_final == pytest.approx(1.0 / (PD.plant.stiffness + 6.0), rel=1e-9)
    # the same log read as if the retune had not been announced: another controller, as before
    alone = recorded_run.load_run(write_log(tmp_path / "unannounced.mcap", states, moments=tr.moment - PD.inputs(tr.t),
                                            announcements=[("/plant", plant), ("/pd_controller", controller)]))
    assert "another controller closed the loop" in recorded_run.run_metrics(alone).final_value_note


def _plant_changed_at(scenario, changed, at, measure=lambda n, th, q: (th, q)):
    """(t, θ, q, moment) of ``scenario``'s PD loop whose plant is ``changed`` (a Scenario) from the
    step into the state at step ``at`` on; the law acts on ``measure(n, θ, q)``, which is returned."""
    from pitch_sim.core.control import PDController
    from pitch_sim.core.integrator import Stepper

    law = PDController(**scenario.controller_params())
    steppers = Stepper(scenario.plant, scenario.dt), Stepper(changed.plant, changed.dt)
    n_steps = scenario.steps
    t = np.arange(n_steps + 1) * scenario.dt
    u_in = np.asarray(scenario.inputs(t), float)
    theta, q, seen_theta, seen_q, moment = (np.empty(n_steps + 1) for _ in range(5))
    theta[0], q[0] = scenario.theta0, scenario.q0
    for n in range(n_steps + 1):
        seen_theta[n], seen_q[n] = measure(n, theta[n], q[n])
        moment[n] = law.moment(seen_theta[n], seen_q[n], scenario.dt if n else 0.0) + u_in[n]
        if n < n_steps:
            theta[n + 1], q[n + 1] = steppers[n + 1 >= at].step(theta[n], q[n], moment[n])
    return t, seen_theta, seen_q, moment


def test_a_live_plant_change_is_analysed_piecewise(tmp_path):
    """The plant's damping and stiffness changed live at t = 3 s (announced between the states they
    came between): each step is checked against the plant in effect then, so the run is no "other
    plant"; θ_final is the model's with the last plant, 1/(k' + Kp); a one-line note says what
    changed and when. Unannounced, the same states are "another plant", as before."""
    plant = {**PD.plant_params(), "command_publishers": 1}
    changed = {**plant, "damping": 1.5, "stiffness": 3.0}
    t, theta, q, moment = _plant_changed_at(PD, Scenario.from_params(changed, PD.controller_params()), 3000)
    states = [(n * 1_000_000, ["pitch"], [theta[n]], [q[n]], [moment[n - 1] if n else 0.0]) for n in range(t.size)]
    controller = {**PD.controller_params(), "qos_depth": 100000, "allow_unstable": False}
    retune_at = 10**9 + 2 * 3000 - 1  # between the publications of the states at 2.999 and 3 s
    path = write_log(tmp_path / "changed.mcap", states, moments=moment - PD.inputs(t),
                     announcements=[("/plant", plant), ("/pd_controller", controller),
                                    ("/plant", changed, retune_at)])
    run = recorded_run.load_run(path)
    assert [(t_from, s.plant.damping, s.plant.stiffness) for t_from, _, s in run.scenario.plant_retunes] == [
        (3.0, 1.5, 3.0)]
    note = next(n for n in run.notes if n.startswith("the plant was retuned"))
    assert note == ("the plant was retuned at t = 3 s: damping 0.5 → 1.5, stiffness 2.0 → 3.0: each step is checked "
                    "against the plant in effect then; θ_final from the last (I=1, c=1.5, k=3, Δt=0.001 s)"), note
    m = recorded_run.run_metrics(run)
    assert m.final_value_source == "model", m.final_value_note
    assert m.y_final == pytest.approx(1.0 / (3.0 + 4.0), rel=1e-9)
    alone = recorded_run.load_run(write_log(tmp_path / "unannounced.mcap", states, moments=moment - PD.inputs(t),
                                            announcements=[("/plant", plant), ("/pd_controller", controller)]))
    assert "another plant flew this run" in recorded_run.run_metrics(alone).final_value_note
    assert alone.scenario.plant_retunes == () and not any("retuned" in n for n in alone.notes)


def test_a_live_plant_or_noise_change_of_measured_states_is_checked_piecewise():
    """Measured states only (no truth): the damping changed at t = 3 s and the sensor noise grew five
    times; the check with the plant and noise in effect at each step passes, the start values alone
    call it another plant (the plant change) or too noisy for the sensor (the noise change)."""
    from types import SimpleNamespace

    from pitch_sim.response.evaluation import plant_deviation

    noisy = {**PD.plant_params(), "sensor.theta_noise": 0.0005, "sensor.q_noise": 0.005}
    start = Scenario.from_params(noisy, PD.controller_params())
    for change in ({"damping": 1.5}, {"sensor.theta_noise": 0.0025, "sensor.q_noise": 0.025}):
        later = Scenario.from_params({**noisy, **change}, PD.controller_params())
        rng = np.random.default_rng(1)

        def measure(n, th, q):
            s = (later if n >= 3000 else start).flight
            return th + s["sensor.theta_noise"] * rng.standard_normal(), q + s["sensor.q_noise"] * rng.standard_normal()

        t, theta, q, moment = _plant_changed_at(start, later, 3000, measure)
        run = SimpleNamespace(t=t, theta=theta, q=q, moment=moment)
        assert plant_deviation(start, run, measured=True) is not None, change
        piecewise = replace(start, plant_retunes=((3.0, 2.999, later),))
        assert plant_deviation(piecewise, run, measured=True) is None, change


def test_replay_reads_hostile_files_without_a_ros_graph(tmp_path):
    """The replay's reading is ROS-free and as strict as analyze's: a cut log is replayed as far
    as it goes with a note, no log is one LogError, a topic not in it one ParameterError; the
    schedule keeps the recorded spacing divided by the rate."""
    log = tmp_path / "pd.mcap"
    engine_log(log, PD)
    channels, messages, note = load_messages(log)
    assert set(channels) == {"/pitch/state", "/pitch/moment"} and len(messages) == 12002 and note is None
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[:log.stat().st_size // 2])
    _, partial, note = load_messages(cut)
    assert 0 < len(partial) < len(messages) and note.startswith("file incomplete (")
    assert [m[0] for m in partial] == sorted(m[0] for m in partial)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    with pytest.raises(LogError):
        load_messages(junk)
    with pytest.raises(ParameterError, match="not in the log"):
        load_messages(log, topics=["/nope"])
    _, some, _ = load_messages(log, topics=["pitch/moment"], start_offset=1000e-9)  # (the test log spans 12 µs)
    assert len(some) == 6001 - 500 and all(topic == "/pitch/moment" for _, topic, _ in some)
    assert due(messages[:3], 2.0) == [0.0, 0.5e-9, 1.0e-9]
    assert parse_remaps(["pitch/moment:=other", ""]) == {"pitch/moment": "/other"}
    with pytest.raises(ParameterError, match="from:=to"):
        parse_remaps(["nonsense"])


def test_replay_remaps_resolve_like_topics_and_none_is_ignored(tmp_path):
    """On a log of /uav1 a relative remap source is /uav1's topic, as a relative ``topics`` entry
    is; a source the replay would not publish is refused in one line naming it."""
    tr, states = pd_states()
    log = write_log(tmp_path / "uav1.mcap", states, namespace="/uav1", moments=tr.moment)
    channels, remaps, messages, _ = plan(log, topics=["pitch/moment"], remap=["pitch/moment:=/uav3/pitch/moment"])
    assert list(channels) == ["/uav1/pitch/moment"] and remaps == {"/uav1/pitch/moment": "/uav3/pitch/moment"}
    assert len(messages) == 6001
    assert plan(log, remap=["/uav1/pitch/state:=/x/state"])[1] == {"/uav1/pitch/state": "/x/state"}
    cases = [({"remap": ["nothere:=/x"]}, "remap='nothere:=/x' is invalid: /uav1/nothere is not in the log (it has: "
                                          "/uav1/pitch/moment, /uav1/pitch/parameters, /uav1/pitch/state)"),
             ({"topics": ["pitch/moment"], "remap": ["pitch/state:=/x"]},
              "remap='pitch/state:=/x' is invalid: /uav1/pitch/state is not replayed (replayed: /uav1/pitch/moment)"),
             ({"remap": ["pitch/state:=/a", "/uav1/pitch/state:=/b"]},
              "remap='/uav1/pitch/state:=/b' is invalid: /uav1/pitch/state is remapped twice")]
    for options, message in cases:
        with pytest.raises(ParameterError) as refused:
            plan(log, **options)
        assert str(refused.value) == message


def test_identify_says_which_commands_it_left_out(tmp_path):
    """identify fits the moment the states carry; NaN/inf commands on /pitch/moment are left out
    with analyze's note (recorded_run.bounded), not fitted without a word."""
    from pitch_sim.analysis.recorded_series import read_series
    tr, states = pd_states()
    moments = np.array(tr.moment, float)
    moments[[4000, 6000]] = [float("nan"), float("inf")]
    series = read_series(write_log(tmp_path / "bad.mcap", states, moments=moments, scenario=PD))
    assert "/pitch/moment: 2 of 6001 commands are not finite numbers within ±1e+100 (first: message 4000 = " \
        in (series.note or "")
    clean = read_series(write_log(tmp_path / "clean.mcap", states, moments=tr.moment, scenario=PD))
    assert not clean.note or "not finite" not in clean.note


def test_the_replay_leaves_out_a_channel_named_another_type_and_says_so(tmp_path):
    """/pitch/state's schema named sensor_msgs/msg/Joy holding JointState's definition (issue 17
    campaign, case 1827): the replay would publish JointState bytes as Joy without a word. The
    channel is left out, named with the rule in the note; the other is replayed."""
    tr, states = pd_states()
    log = write_log(tmp_path / "joy.mcap", states, moments=tr.moment, scenario=PD,
                    schemas={JS: ("sensor_msgs/msg/Joy", JS)})
    channels, messages, note = load_messages(log)
    assert "/pitch/state" not in channels and channels["/pitch/moment"] == F64
    assert "/pitch/state" not in {t for _, t, _ in messages}
    assert note == ("not replayed: /pitch/state: its schema is named sensor_msgs/msg/Joy but its definition "
                    "declares header, name, position, velocity, effort, not header, axes, buttons (a channel's "
                    "definition must declare its type's fields)")
    channels, _, note = load_messages(write_log(tmp_path / "ok.mcap", states, moments=tr.moment, scenario=PD))
    assert channels["/pitch/state"] == JS and channels["/pitch/moment"] == F64 and note is None


@pytest.mark.parametrize("namespace", [None, "", "/"])
def test_a_noise_free_log_analysed_as_pd_noisy_is_not_given_its_model(tmp_path, namespace):
    """The pd log (no actuator, no air: applied moment = command + input) under --scenario
    pd_noisy (same plant and gains; actuator delay and lag, gusts) got the model's θ_final
    0.16522 without a note, with or without --namespace '' / '/' (issue 17 campaign, cases
    3538, 3433): the actuator check says the run was not flown with them; under pd the model."""
    tr, states = pd_states()
    command = np.asarray(tr.moment, float) - np.asarray(PD.inputs(tr.t), float)  # (as the controller sent it)
    log = write_log(tmp_path / "pd.mcap", states, moments=command, scenario=PD)
    noisy = Scenario.from_yaml(config_path("pd_noisy"))
    m = recorded_run.run_metrics(recorded_run.load_run(log, scenario=noisy, namespace=namespace))
    assert m.final_value_source != "model"
    assert "the applied moments are the commands as sent at 100.0% of" in m.final_value_note
    assert recorded_run.run_metrics(recorded_run.load_run(log, namespace=namespace)).final_value_source == "model"
