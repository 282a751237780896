"""The plant and PD controller nodes as real processes over DDS (isolated domain, see conftest).

The probe is an rclpy node in the test process: it records ``pitch/state``, reads
``/diagnostics``, calls the plant's parameter and pitch services, and in some tests is
itself the controller, so every lockstep step is under the test's control.
"""

import math
import py_compile
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import DOMAIN_ID, Streams

ROOT = Path(__file__).resolve().parent.parent
PD = ROOT / "config" / "pd.yaml"


class Probe:
    """Test-side node: state log, diagnostics, optional command publisher, service clients."""

    def __init__(self, context, name="probe", command=False):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.srv import GetParameters, SetParameters
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64
        from std_srvs.srv import SetBool, Trigger

        from pitch_sim.nodes import topics

        self.node = rclpy.create_node(name, context=context, start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.states, self.diagnostics, self.status = [], {}, None
        self.state_sub = self.node.create_subscription(JointState, topics.STATE, self._on_state,
                                                       topics.observer_qos(100000))
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diagnostics, 10)
        self.command = self.node.create_publisher(Float64, topics.MOMENT, topics.qos()) if command else None
        # states in batches; a probe that is the controller takes each at once
        self.streams = Streams(self.node, [self.state_sub], gather=0.0 if command else None)
        self.Float64 = Float64
        self.set_client = self.node.create_client(SetParameters, "/plant/set_parameters")
        self.get_client = self.node.create_client(GetParameters, "/plant/get_parameters")
        self.reset_client = self.node.create_client(Trigger, "/" + topics.RESET)
        self.pause_client = self.node.create_client(SetBool, "/" + topics.PAUSE)

    def _on_state(self, msg):
        from pitch_sim.nodes.topics import from_state

        self.states.append(from_state(msg))

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.hardware_id == "pitch_sim":
                self.status = status
                self.diagnostics = {kv.key: kv.value for kv in status.values}

    def spin_until(self, predicate, timeout=20.0):
        return self.streams.spin_until(self.executor, predicate, timeout)

    def spin_for(self, seconds):
        self.streams.spin_until(self.executor, lambda: False, seconds)

    def send(self, value):
        self.command.publish(self.Float64(data=float(value)))

    def call(self, client, request, timeout=10.0):
        assert client.wait_for_service(timeout_sec=timeout), client.srv_name
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout)
        return future.result()

    def set_parameter(self, name, value, node="plant"):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.set_client if node == "plant" else self.node.create_client(
            SetParameters, f"/{node}/set_parameters")
        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self.call(client, request).results[0]

    def get_parameter(self, name):
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        result = self.call(self.get_client, GetParameters.Request(names=[name]))
        return parameter_value_to_python(result.values[0])

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def probe(ros):
    p = Probe(ros)
    yield p
    p.close()


@pytest.fixture
def controlling_probe(ros):
    p = Probe(ros, name="test_controller", command=True)
    yield p
    p.close()


def offline(scenario_path=PD, controller=None, open_loop=False, **plant):
    """Offline engine run of a scenario with plant overrides (and an optional law object)."""
    from pitch_sim.core.scenario import Scenario, load_params
    from pitch_sim.sim.engine import simulate

    plant_values, controller_values = load_params(scenario_path)
    scenario = Scenario.from_params({**plant_values, **plant}, None if open_loop else controller_values)
    law = controller if controller is not None else scenario.controller
    return scenario, simulate(scenario.plant, scenario.inputs, law, scenario.theta0, scenario.q0,
                              scenario.dt, scenario.duration)


def received(states):
    """(t, θ, q, effort) arrays of the states received, a re-sent state once: the plant publishes
    the run's first state again, same stamp, when its answer was lost to a writer that had not
    matched yet (``states_resent``; pitch-sim run's collector keeps it once the same way)."""
    kept = [s for i, s in enumerate(states) if i == 0 or s[0] != states[i - 1][0]]
    t, theta, q, effort = (np.array(v) for v in zip(*kept))
    return t, theta, q, effort


def test_lockstep_pd_matches_offline_engine(processes, probe):
    """Study PD case through plant + pd_controller processes: trajectory equals the engine's."""
    plant = processes.node("plant", params_file=PD, params={"state_subscribers": 2, "qos_depth": 7000})
    processes.node("pd_controller", params_file=PD)
    assert probe.spin_until(lambda: len(probe.states) >= 6001 and probe.diagnostics.get("mode") == "finished",
                            timeout=90), (len(probe.states), plant.log_path.read_text())
    _, ref = offline()
    t, theta, q, effort = received(probe.states)
    assert len(t) == 6001
    assert np.max(np.abs(t - ref.t)) < 1e-12
    assert np.max(np.abs(theta - ref.theta)) <= 1e-12
    assert np.max(np.abs(q - ref.q)) <= 1e-12
    # effort of state n+1 is the moment applied from t_n (PD command + step disturbance).
    assert np.max(np.abs(effort[1:] - ref.moment[:-1])) <= 1e-12
    assert effort[0] == 0.0
    assert probe.diagnostics["steps"] == "6000"
    assert probe.diagnostics["command_timeouts"] == "0"


def test_open_loop_step_steady_state_and_overshoot(processes):
    """Open-loop step U0 = 1 N·m, c = 2 (ζ = 0.707) for 20 s: θ → U0/k, overshoot = engine's metric."""
    from pitch_sim.response.evaluation import evaluate
    from pitch_sim.runs.loop import run_loop

    scenario, ref = offline(ROOT / "config" / "step_c2.yaml", duration=20.0)
    result = run_loop(ROOT / "config" / "step_c2.yaml", domain_id=DOMAIN_ID, extra_plant_params={"duration": 20.0})
    assert result.complete, result.logs
    traj = result.trajectory
    assert np.max(np.abs(traj.theta - ref.theta)) <= 1e-12
    assert traj.theta[-1] == pytest.approx(1.0 / 2.0, abs=1e-6)
    traj.moment[-1] = traj.moment[-2]
    ros_metrics, offline_metrics = evaluate(scenario, traj), evaluate(scenario, ref)
    assert ros_metrics.overshoot == pytest.approx(offline_metrics.overshoot, abs=1e-9)
    zeta = scenario.plant.damping_ratio
    assert ros_metrics.overshoot == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2)), abs=0.01)
    assert result.returncodes == {"plant": 0}


EXTERNAL_CONTROLLER = '''
"""A controller that is not pitch_sim's: u = -6 tanh(3 θ) - 2 q, on the same topics."""
import math
import rclpy
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from rclpy.qos import QoSProfile, ReliabilityPolicy

rclpy.init()
node = rclpy.create_node("saturating_controller")
qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(Float64, "pitch/moment", qos)
node.create_subscription(JointState, "pitch/state",
    lambda m: pub.publish(Float64(data=-6.0 * math.tanh(3.0 * m.position[0]) - 2.0 * m.velocity[0])), qos)
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
'''


class SaturatingLaw:
    def reset(self):
        pass

    def moment(self, theta, q, dt):
        return -6.0 * math.tanh(3.0 * theta) - 2.0 * q


def test_external_controller_replaces_pd_controller(processes, probe, tmp_path):
    """A different law in its own process drives the unchanged plant through the topic contract."""
    script = tmp_path / "saturating_controller.py"
    script.write_text(EXTERNAL_CONTROLLER)
    processes.node("plant", params_file=PD, params={"state_subscribers": 2, "qos_depth": 7000,
                                                    "theta0": 0.3, "duration": 3.0})
    processes.start([sys.executable, str(script)], name="external")
    assert probe.spin_until(lambda: probe.diagnostics.get("mode") == "finished" and len(probe.states) >= 3001,
                            timeout=90)
    _, ref = offline(controller=SaturatingLaw(), theta0=0.3, duration=3.0)
    t, theta, q, effort = received(probe.states)
    assert np.max(np.abs(theta - ref.theta)) <= 1e-12
    assert np.max(np.abs(effort[1:] - ref.moment[:-1])) <= 1e-12
    # The law differs from the PD one: the first command is -6 tanh(0.9), not -Kp·θ0.
    assert effort[1] == pytest.approx(-6.0 * math.tanh(0.9))


def _step_once(probe, value, timeout=10.0):
    n = len(probe.states)
    probe.send(value)
    assert probe.spin_until(lambda: len(probe.states) > n, timeout)
    return probe.states[-1]


def test_live_parameters_reset_and_pause(processes, controlling_probe):
    """The probe is the controller: every step is checked against Stepper.step with live values."""
    from pitch_sim.core.integrator import Stepper
    from pitch_sim.core.model import PitchPlant

    probe = controlling_probe
    processes.node("plant", params_file=PD, params={"theta0": 0.1, "duration": 0.0, "input.type": "none",
                                                    "command_timeout": 60.0})
    assert probe.spin_until(lambda: len(probe.states) >= 1)
    t0, theta, q, _ = probe.states[0]
    assert (t0, theta, q) == (0.0, 0.1, 0.0)
    t, theta1, q1, u = _step_once(probe, 0.5)
    assert (theta1, q1) == Stepper(PitchPlant(1.0, 0.5, 2.0), 0.001).step(0.1, 0.0, 0.5) and u == 0.5

    result = probe.set_parameter("inertia", 2.5)
    assert result.successful, result.reason
    _, theta2, q2, _ = _step_once(probe, -0.25)
    assert (theta2, q2) == Stepper(PitchPlant(2.5, 0.5, 2.0), 0.001).step(theta1, q1, -0.25)

    for name, value, words in (("inertia", -1.0, "inertia"), ("inertia", math.nan, "inertia"),
                               ("dt", 0.0, "dt"), ("damping", "soft", "damping")):
        result = probe.set_parameter(name, value)
        assert not result.successful and words in result.reason, (name, value, result.reason)
    assert probe.set_parameter("stiffness", 1e6).successful
    result = probe.set_parameter("dt", 0.01)
    assert not result.successful and "RK4" in result.reason and "dt" in result.reason
    assert probe.get_parameter("dt") == 0.001 and probe.get_parameter("inertia") == 2.5
    assert probe.set_parameter("stiffness", 2.0).successful
    _, theta3, q3, _ = _step_once(probe, 0.0)
    assert (theta3, q3) == Stepper(PitchPlant(2.5, 0.5, 2.0), 0.001).step(theta2, q2, 0.0)

    from std_srvs.srv import SetBool, Trigger

    response = probe.call(probe.pause_client, SetBool.Request(data=True))
    assert response.success
    n = len(probe.states)
    probe.send(1.0)
    probe.spin_for(0.5)
    assert len(probe.states) == n, "a paused plant must not step"
    assert probe.call(probe.pause_client, SetBool.Request(data=False)).success
    assert probe.spin_until(lambda: len(probe.states) == n + 1)
    assert probe.states[-1][3] == 1.0 and probe.states[-1][0] == pytest.approx(0.004)

    assert probe.call(probe.reset_client, Trigger.Request()).success
    assert probe.spin_until(lambda: probe.states[-1][0] == 0.0)
    assert probe.states[-1][1:] == (0.1, 0.0, 0.0)
    _, theta_r, q_r, _ = _step_once(probe, 0.5)
    assert (theta_r, q_r) == Stepper(PitchPlant(2.5, 0.5, 2.0), 0.001).step(0.1, 0.0, 0.5)


def test_controller_gains_and_reference_are_live(processes, ros):
    """kp set through the parameter service and θ_ref on pitch/reference change the next commands."""
    from std_msgs.msg import Float64

    from pitch_sim.nodes import topics

    probe = Probe(ros, name="gain_probe")
    try:
        processes.node("plant", params_file=PD, params={"state_subscribers": 2, "duration": 0.0, "theta0": 0.3,
                                                        "input.type": "none", "qos_depth": 100000})
        processes.node("pd_controller", params_file=PD)
        assert probe.spin_until(lambda: len(probe.states) > 100, timeout=30)

        def follows(kp, kd, theta_ref, last=50):
            s = probe.states[-last - 1:]
            return all(b[3] == kp * (theta_ref - a[1]) - kd * a[2] for a, b in zip(s, s[1:]))

        assert follows(4.0, 1.0, 0.0)
        result = probe.set_parameter("kp", 10.0, node="pd_controller")
        assert result.successful, result.reason
        # The probe may still be taking states computed before the change: wait for new ones.
        assert probe.spin_until(lambda: follows(10.0, 1.0, 0.0), timeout=15)
        result = probe.set_parameter("ki", -1.0, node="pd_controller")
        assert not result.successful and "ki" in result.reason
        reference = probe.node.create_publisher(Float64, topics.REFERENCE, topics.qos())
        assert probe.spin_until(lambda: reference.get_subscription_count() > 0)
        reference.publish(Float64(data=0.2))
        # Reliable delivery may repair a sample sent during discovery only at the next heartbeat.
        assert probe.spin_until(lambda: follows(10.0, 1.0, 0.2), timeout=15)
    finally:
        probe.close()


def test_nan_inf_and_over_limit_commands_are_refused(processes, controlling_probe):
    """Refused commands answer the step with the timeout policy (hold) and are counted."""
    probe = controlling_probe
    processes.node("plant", params_file=PD, params={"duration": 0.0, "input.type": "none",
                                                    "moment_limit": 5.0, "command_timeout": 60.0})
    assert probe.spin_until(lambda: len(probe.states) >= 1)
    assert _step_once(probe, 0.75)[3] == 0.75
    for bad in (math.nan, math.inf, -math.inf, 7.0):
        assert _step_once(probe, bad)[3] == 0.75, bad   # held last accepted command
    assert _step_once(probe, -0.5)[3] == -0.5
    # the diagnostics after the sixth step (one published between the fifth and the sixth already
    # counts the 4 refusals, with 5 steps: it failed so once on a loaded box)
    assert probe.spin_until(lambda: probe.diagnostics.get("steps") == "6", timeout=5), probe.diagnostics
    assert probe.diagnostics["commands_rejected"] == "4"
    assert probe.diagnostics["commands_over_limit"] == "1"


def test_command_timeout_policy_and_recovery(processes, probe):
    """Kill the controller mid-run: the plant applies 'zero', counts timeouts, resumes on restart."""
    plant = processes.node("plant", params_file=PD, params={
        "state_subscribers": 2, "duration": 0.0, "command_timeout": 0.05, "timeout_policy": "zero",
        "input.type": "step", "input.time": 0.0, "input.magnitude": 0.25, "qos_depth": 100000})
    controller = processes.node("pd_controller", params_file=PD)
    assert probe.spin_until(lambda: len(probe.states) >= 500, timeout=60), plant.log_path.read_text()
    processes.stop(controller, signal.SIGKILL)
    assert probe.spin_until(lambda: int(probe.diagnostics.get("command_timeouts", 0)) >= 5, timeout=30)
    # While no controller answers, the moment is the policy's zero plus the input profile (the
    # probe may still be taking states from before the kill: wait for the policy's).
    assert probe.spin_until(lambda: probe.states[-1][3] == 0.25, timeout=30), probe.states[-1]
    n_dead = len(probe.states)
    processes.node("pd_controller", params_file=PD, name="pd_controller_2")
    assert probe.spin_until(lambda: len(probe.states) >= n_dead + 2000, timeout=60)
    timeouts = int(probe.diagnostics["command_timeouts"])
    assert probe.states[-1][3] != 0.25          # PD commands again
    n_back = len(probe.states)
    probe.spin_for(1.5)
    answered = [s[3] != 0.25 for s in probe.states[n_back:]]
    # The PD answers (almost) every step again; a rare late answer on a busy box may still time out.
    assert len(answered) > 100 and sum(answered) >= 0.99 * len(answered)
    assert int(probe.diagnostics["command_timeouts"]) - timeouts <= 1 + 0.01 * len(answered)
    assert probe.diagnostics["mode"] == "lockstep"


def test_two_command_publishers_are_reported_and_allowed_controllers_enforced(processes, controlling_probe):
    probe = controlling_probe
    processes.node("plant", params_file=PD, params={"duration": 0.0, "command_timeout": 0.05,
                                                    "allowed_controllers": "[pd_controller]",
                                                    "state_subscribers": 2, "qos_depth": 100000})
    processes.node("pd_controller", params_file=PD)
    assert probe.spin_until(lambda: probe.status is not None and "2 publishers" in probe.status.message, timeout=30)
    assert probe.diagnostics["blocked_publishers"] == "pitch/moment: test_controller"
    probe.send(1.0)
    assert probe.spin_until(lambda: int(probe.diagnostics.get("commands_blocked", 0)) > 0, timeout=10)
    probe.node.destroy_publisher(probe.command)
    assert probe.spin_until(lambda: probe.diagnostics.get("blocked_publishers") == ""
                            and probe.diagnostics.get("command_publishers") == "1", timeout=30)
    n = len(probe.states)
    assert probe.spin_until(lambda: len(probe.states) > n + 1000, timeout=30)


def test_pitch_sim_run_prints_metrics_and_exact_self_check(tmp_path_factory):
    from conftest import recorded_run

    out = recorded_run(tmp_path_factory, "pd")  # pitch-sim run pd --record … --domain N (shared)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "ROS_DOMAIN_ID=" in out.stdout and "localhost discovery" in out.stdout
    assert "pd (ros)" in out.stdout and "pd (offline)" in out.stdout
    assert "max |θ_ros − θ_offline| = 0 rad over 6001 states" in out.stdout


def test_parameter_declarations_follow_the_tables(ros):
    """Descriptors carry unit, range and start-up only from pitch_sim.core.parameters; bad values name the rule."""
    from pitch_sim.base.validation import ParameterError
    from pitch_sim.core import parameters
    from pitch_sim.nodes.ros_params import coerce, descriptor

    table = {p.name: p for p in parameters.PLANT}
    d = descriptor(table["dt"])
    assert "[s]" in d.description and d.floating_point_range[0].from_value == 1e-7
    mode = descriptor(table["mode"])  # (start-up only: refused by ParameterSet in the one format, not rclpy read-only)
    assert not mode.read_only and "Start-up only: read-only while the node runs (restart it with -p mode:=VALUE)" \
        in mode.description and "lockstep" in mode.additional_constraints
    assert descriptor(table["command_publishers"]).integer_range[0].to_value == 100
    assert coerce(table["inertia"], 2) == 2.0
    with pytest.raises(ParameterError, match="mode"):
        coerce(table["mode"], "fast")
    with pytest.raises(ParameterError, match="dt"):
        coerce(table["dt"], 5.0)


def test_launch_file_compiles_and_declares_its_arguments():
    """Without launch installed (CI): it compiles and declares the arguments the README names;
    test_ros_cli.py runs it where ros2 launch exists."""
    import ast

    path = ROOT / "launch" / "pitch_sim.launch.py"
    py_compile.compile(str(path), doraise=True)
    tree = ast.parse(path.read_text())
    arguments = next(ast.literal_eval(node.value) for node in tree.body if isinstance(node, ast.Assign)
                     and getattr(node.targets[0], "id", None) == "ARGUMENTS")
    defaults = {name: default for name, default, _ in arguments}
    assert defaults == {"scenario": "pd", "controller": "auto", "mode": "", "namespace": "", "record": "false",
                        "output": "", "use_sim_time": "false", "publish_clock": "true", "stay_up": "false",
                        "duration": "", "live": "false", "live_port": "8765", "live_rate": "auto",
                        "end_with_plant": "true"}


@pytest.mark.parametrize("layout", ["processes", "composed"])
def test_realtime_mode_steps_on_the_schedule_without_gaps(layout, tmp_path):
    """1 s at 1 kHz in real time: every step published once, stamps k·Δt, loop closed by the PD;
    composed, the in-process collector and recorder take every state too (the plant's turn once
    outlasted their history)."""
    from pitch_sim.logs.reader import read_log
    from pitch_sim.runs.loop import run_loop

    composed = layout == "composed"
    log = tmp_path / "realtime.mcap"
    result = run_loop(PD, domain_id=DOMAIN_ID, extra_plant_params={"mode": "realtime", "duration": 1.0,
                                                                   "input.time": 0.2},
                      composed=composed, record=log if composed else None)
    assert result.complete, result.logs
    if composed:
        assert read_log(log).columns("pitch/state")["sec"].size == 1001
    t = result.trajectory.t
    assert np.array_equal(np.round(t * 1e3), np.arange(1001))
    assert result.diagnostics["steps"] == "1000" and result.diagnostics["mode"] == "finished"
    # Closed loop: after the disturbance at 0.2 s the PD moment opposes θ > 0.
    theta, moment = result.trajectory.theta, result.trajectory.moment
    assert theta[-1] > 0 and moment[-2] < 1.0
    assert math.isfinite(float(result.diagnostics["sim_minus_wall"]))  # reported (how far behind: load-dependent)
    assert result.returncodes == ({"composed": 0} if composed else {"pd_controller": 0, "plant": 0})


def test_lockstep_paced_by_real_time_factor_stays_exact():
    from pitch_sim.runs.loop import run_loop

    result = run_loop(PD, domain_id=DOMAIN_ID, extra_plant_params={"real_time_factor": 4.0, "duration": 2.5})
    assert result.complete, result.logs
    _, ref = offline(duration=2.5)
    assert np.max(np.abs(result.trajectory.theta - ref.theta)) <= 1e-12


def test_real_time_factor_is_live_and_the_run_stays_exact(processes, probe):
    """Paced at 0.5× real time, then set free-running: the run finishes and equals the engine's."""
    processes.node("plant", params_file=PD, params={"state_subscribers": 2, "qos_depth": 7000,
                                                    "duration": 4.0, "real_time_factor": 0.5})
    processes.node("pd_controller", params_file=PD)
    assert probe.spin_until(lambda: len(probe.states) >= 20, timeout=30)
    assert probe.set_parameter("real_time_factor", 0.0).successful
    assert probe.spin_until(lambda: probe.diagnostics.get("mode") == "finished" and len(probe.states) >= 4001,
                            timeout=60)
    _, ref = offline(duration=4.0)
    _, theta, _, effort = received(probe.states)
    assert np.max(np.abs(theta - ref.theta)) <= 1e-12
    assert np.max(np.abs(effort[1:] - ref.moment[:-1])) <= 1e-12
