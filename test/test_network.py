"""The loop across hosts: plant, controller and recorder in separate network namespaces joined
by a bridge (``pitch_sim.netlab``), the plant's link delayed, lossy or cut by the user-space
relay. Each host runs what a user types on that machine (``pitch-sim run --discovery subnet
--external ...``, ``python -m pitch_sim.nodes.<node>``). Needs root and ``ip netns``; skipped
with the reason elsewhere. A few seconds of simulated time each."""

import os
import sys
import time

import numpy as np
import pytest
import yaml
from conftest import DOMAIN_ID, wait_for
from loop_checks import assert_in_phase, recorded

from pitch_sim.base import dds
from pitch_sim.base.validation import LogError
from pitch_sim.commands.run import SELF_CHECK
from pitch_sim.core.scenario import Scenario
from pitch_sim.logs.reader import read_log
from pitch_sim.netlab import hosts
from pitch_sim.runs.plan import node_command, recorder_params, ros_environment
from pitch_sim.sim.engine import simulate_scenario

REASON = hosts.unavailable()
pytestmark = pytest.mark.skipif(REASON is not None, reason=f"needs network namespaces: {REASON}")

KP, KD = 4.0, 1.0
STEP_TIME = 0.05


def scenario_file(tmp_path, duration, mode="lockstep", **plant):
    """PD from θ0 = 0.2 rad with a 1 N·m step at STEP_TIME: moves from the first step."""
    values = {"inertia": 1.0, "damping": 0.5, "stiffness": 2.0, "dt": 0.001, "duration": duration,
              "theta0": 0.2, "mode": mode, "input": {"type": "step", "time": STEP_TIME, "magnitude": 1.0},
              **plant}
    path = tmp_path / "net.yaml"
    path.write_text(yaml.safe_dump({"plant": {"ros__parameters": values},
                                    "pd_controller": {"ros__parameters": {"kp": KP, "kd": KD, "theta_ref": 0.0}}}))
    return path


@pytest.fixture
def lab():
    lab = hosts.Lab(prefix=f"pt{DOMAIN_ID}x{os.getpid() % 1000}")
    yield lab
    lab.close()


def environment():
    """What every host's processes get: the test domain, subnet discovery, the shipped profile."""
    return ros_environment(DOMAIN_ID, "subnet", dds.shipped_profile())


def start_node(processes, host, module, scenario, params=None, name=None):
    return processes.start(host.command(node_command(module, scenario, params)),
                           name=name or module, env=environment())


def start_run(processes, host, scenario, *options):
    argv = [sys.executable, "-m", "pitch_sim.cli", "run", str(scenario), "--domain", str(DOMAIN_ID),
            "--discovery", "subnet", "--timeout", "120", *options]
    return processes.start(host.command(argv), name="run", env=environment())


def finished_run(proc, timeout=150):
    """pitch-sim run's output once it exited 0."""
    proc.wait(timeout)
    text = proc.log_path.read_text()
    assert proc.returncode == 0, text
    return text


def counters(text):
    """The self-check line's numbers: max |θ_ros − θ_offline| and the timeouts."""
    match = SELF_CHECK.search(text)
    assert match, text
    return float(match["deviation"]), int(match["timeouts"])


def wait_for_steps(log, steps, timeout=90):
    """Block until the run's log holds ``steps`` states and ``steps`` commands: the loop is
    closed (the recorder flushes every second). A count of the link's frames is no such sign:
    on a slow box discovery alone sent 400 of them and the cut fell before the first step; nor
    are states alone: a realtime plant steps on its schedule, and once, on a loaded box, the
    controller's side of the match came 3 s late, after the cut had begun."""
    def counts():
        try:
            log_ = read_log(log)
            return (len(log_.columns("pitch/state").get("position", ())),
                    len(log_.columns("pitch/moment").get("data", ())))
        except LogError:  # not created or still empty
            return 0, 0
    assert wait_for(lambda: min(counts()) >= steps, timeout=timeout, period=0.1), \
        f"{log}: (states, commands) {counts()}"


def test_three_hosts_over_a_lossy_link_match_the_engine(lab, processes, tmp_path):
    """5 % loss each way and 2 ms delay on the plant's link: no timeout, the exact trajectory
    in pitch-sim run's self-check and in the log of a recorder on a third host."""
    plant = lab.add_host("plant", delay=0.002, loss=0.05, seed=9)
    control, logger = lab.add_host("control"), lab.add_host("logger")
    scenario = scenario_file(tmp_path, 0.5)
    out = tmp_path / "remote.mcap"
    start_node(processes, control, "pd_controller", scenario)
    recorder = start_node(processes, logger, "recorder", scenario, recorder_params(out, scenario))
    run = start_run(processes, plant, scenario, "--external", "pd_controller,recorder")
    deviation, timeouts = counters(finished_run(run))
    assert deviation == 0.0 and timeouts == 0
    processes.stop(recorder)
    offline = simulate_scenario(Scenario.from_yaml(scenario))
    t, theta, q, effort, diagnostics = recorded(out)
    np.testing.assert_array_equal(theta, offline.theta)
    np.testing.assert_array_equal(q, offline.q)
    np.testing.assert_array_equal(effort[1:], offline.moment[:-1])
    assert diagnostics["command_timeouts"] == "0" and diagnostics["commands_stale"] == "0"
    assert diagnostics["copies in log"] == int(diagnostics["states_resent"])  # each re-sent first state, once
    assert len(read_log(out).columns("/clock")["sec"]) == offline.t.size  # one /clock a step, re-sent state or not
    stats = plant.link.stats()
    for direction in ("a>b", "b>a"):  # the loop crossed the link and lost frames both ways
        assert stats[direction]["forwarded"] > 500 and stats[direction]["dropped"] > 5, stats


def run_with_a_cut(lab, processes, tmp_path, steps, duration, loss=0.0, **plant_values):
    """pitch-sim run with the controller on a second host; once its log holds ``steps`` states
    and as many commands the link is cut for 2 s. Returns (deviation, timeouts, the relay's counters at the
    restore, the recorder's (t, θ, q, effort, diagnostics))."""
    plant = lab.add_host("plant", delay=0.002, loss=loss, seed=3, impaired=True)
    control = lab.add_host("control")
    scenario = scenario_file(tmp_path, duration, **plant_values)
    out = tmp_path / "cut.mcap"
    start_node(processes, control, "pd_controller", scenario)
    run = start_run(processes, plant, scenario, "--external", "pd_controller", "--record", str(out))
    wait_for_steps(out, steps)
    plant.link.cut()
    time.sleep(2.0)
    restored = plant.link.restore()
    deviation, timeouts = counters(finished_run(run))
    return deviation, timeouts, restored, recorded(out)


def test_link_cut_lockstep_waits_and_stays_exact(lab, processes, tmp_path):
    """A 2 s cut mid-run with command_timeout 5 s: lockstep waits it out; every step, exact."""
    deviation, timeouts, cut, (_, theta, _, _, diagnostics) = run_with_a_cut(
        lab, processes, tmp_path, 100, 0.6, command_timeout=5.0)
    assert deviation == 0.0 and timeouts == 0
    assert cut["a>b"]["cut"] > 0  # the cut dropped the plant's repair attempts
    assert theta.size == 601 and diagnostics["commands_stale"] == "0"
    assert float(diagnostics["wall_time"]) > 2.0


def test_link_cut_lockstep_timeout_policy_keeps_the_loop_in_phase(lab, processes, tmp_path):
    """A 2 s cut with command_timeout 0.5 s: the hold policy answers the timed-out steps; the
    late answers to those states arrive after the cut and are discarded as stale, so every
    later step uses the answer to its own state (u_n − input = PD(θ_n, q_n)), not an older one."""
    _, timeouts, _, (t, theta, q, effort, diagnostics) = run_with_a_cut(
        lab, processes, tmp_path, 100, 0.6, command_timeout=0.5)
    assert theta.size == 601  # no step lost
    assert timeouts >= 3 and int(diagnostics["commands_stale"]) == timeouts
    assert assert_in_phase(t, theta, q, effort, KP, KD, STEP_TIME) == timeouts


def answer_ages(command, theta, q, steps):
    """For each step k of ``steps``: k − j for the newest state j ≤ k whose PD answer
    Kp(0 − θ_j) − Kd·q_j is the command applied over step k (the run's length when none is)."""
    pd = KP * (0.0 - theta[:-1]) - KD * q[:-1]
    ages = []
    for k in steps:
        match = np.flatnonzero(np.abs(pd[:k + 1] - command[k]) <= 1e-12)
        ages.append(int(k - match[-1]) if match.size else command.size)
    return ages


def test_link_cut_realtime_applies_the_timeout_policy_and_recovers(lab, processes, tmp_path):
    """Real time at 1 kHz across a link with 1 % loss, cut for 2 s: the schedule keeps going
    (every step), the hold policy applies once the input timed out, commands are used again
    after the cut, and they answer fresh states again: from 2 s to 3 s after the hold ended each
    applied command is the PD answer to a state at most 0.5 s old. (While pd_controller answered
    every state, it answered the 2 000 states DDS repaired after the restore one by one: the
    plant applied answers to states 2 s old for 1.5 s after the restore on an idle box, and for
    the rest of a 5 s run in three runs at once; against a realtime plant it now answers the
    newest state waiting, and the age was back to 30–90 ms within 0.75–1 s on an idle box,
    1.25–2 s in three runs at once beside two busy loops: the repair through the relay.)"""
    # 12 s: the cut comes once the log holds 100 states and commands, after discovery, which took
    # ~2.5 s beside the whole suite on 4 workers (a 7 s run then ended inside the cut); the cut,
    # the hold's end and the window 2–3 s after it must all fit after that
    duration = 12.0
    _, timeouts, _, (t, theta, q, effort, diagnostics) = run_with_a_cut(
        lab, processes, tmp_path, 100, duration, loss=0.01, mode="realtime", command_timeout=0.5)
    steps = round(duration * 1000)
    command = effort[1:] - np.where(t[:-1] >= STEP_TIME, 1.0, 0.0)
    changes = np.flatnonzero(np.diff(command) != 0)
    held = np.argmax(np.diff(changes))
    resumed = changes[held + 1]
    ages = answer_ages(command, theta, q, range(resumed + 2000, min(resumed + 3000, command.size)))
    run = (f"{theta.size} states, {timeouts} timeouts, the command held from step {changes[held]} to {resumed} "
           f"of {command.size}, {diagnostics['steps_without_command']} steps without a command, sim − wall "
           f"{diagnostics['sim_minus_wall']} s, answers 2–3 s after the hold to states up to "
           f"{max(ages, default=None)} steps old")  # what a failure reports: which phase went wrong
    assert theta.size == steps + 1 and np.array_equal(np.diff(np.round(t * 1000)), np.ones(steps)), run
    assert timeouts >= 1, run
    assert int(diagnostics["steps_without_command"]) > 1000, run  # the cut's steps held the last command
    assert resumed - changes[held] >= 1500, run  # held through the cut: the last command, then the policy's
    # the controller's commands are used again: after the hold (which ends when the restored link
    # delivers again, at a time that depends on the load of the machine: the test cuts once the
    # log holds 100 states and commands, at whatever step the loop has reached by then) the command changes
    # whenever an answer gets through, how often depending on the link's round trip against the
    # 1 ms step
    assert resumed < command.size - 300, run
    assert np.unique(command[resumed + 1:]).size > 5, run
    assert ages and max(ages) <= 500, run  # fresh: not the backlog of states the cut held back
    # kept the schedule through the 2 s cut (waiting it out would leave sim time 2 s behind the wall);
    # the bound leaves room for a loaded machine catching up on its last steps
    assert abs(float(diagnostics["sim_minus_wall"])) < 0.5, run
