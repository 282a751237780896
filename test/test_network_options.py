"""Bad input to the network and command-input options is one line naming what, the value and
the rule, exit 2, no traceback: command_inputs, pitch-sim run --external, the Fast DDS profile
choice, the link relay's flags. Real processes; no ROS graph needed."""

import subprocess
import sys

import pytest
from conftest import ros_environment

from pitch_sim.base import dds


def run(argv, env=None):
    return subprocess.run([sys.executable, "-m", *argv], capture_output=True, text=True, timeout=60,
                          env={**ros_environment(), **(env or {})})


def one_line(out):
    text = (out.stdout + out.stderr).strip()
    assert out.returncode == 2, text
    assert "Traceback" not in text and len(text.splitlines()) == 1, text
    return text


@pytest.mark.parametrize("value, message", [
    ("[pitch/input/pd, pitch/moment@0]", "command_inputs[1]='pitch/moment@0' is invalid: timeout after '@' "
                                          "must be a number > 0 [s]"),
    ("[a, a]", "command_inputs[1]='a' is invalid: topic a is listed twice"),
])
def test_plant_refuses_bad_command_inputs(value, message):
    assert message in one_line(run(["pitch_sim.nodes.plant", "--ros-args", "-p", f"command_inputs:={value}"]))


@pytest.mark.parametrize("flags, message", [
    (["--external", "joystick"], "external='joystick' is invalid: must be one of pd_controller, recorder"),
    (["--composed", "--external", "pd_controller"], "external='pd_controller' is invalid: cannot be used with composed"),
])
def test_pitch_sim_run_refuses_bad_network_flags(flags, message):
    assert message in one_line(run(["pitch_sim.cli", "run", "pd", "--no-record", *flags]))


def test_a_missing_dds_profile_is_refused_by_the_nodes_and_pitch_sim_run(tmp_path):
    missing = str(tmp_path / "nowhere.xml")
    rule = f"PITCH_SIM_DDS_PROFILE='{missing}' is invalid: must be an existing Fast DDS XML file (or 'none')"
    env = {dds.CHOICE_ENV: missing}
    assert rule in one_line(run(["pitch_sim.nodes.plant"], env))
    assert rule in one_line(run(["pitch_sim.cli", "run", "pd", "--no-record"], env))
    assert dds.resolve(None, {dds.CHOICE_ENV: "none", dds.PROFILE_ENV: missing}) == ""  # 'none': defaults
    assert dds.resolve(None, {}) == str(dds.shipped_profile())


@pytest.mark.parametrize("flags, message", [
    (["--loss", "150%"], "'150%' must be in [0, 1] (0 %–100 %)"),
    (["--delay", "soon"], "'soon' is not a duration (e.g. 2ms, 0.002)"),
])
def test_relay_refuses_bad_flags(flags, message):
    out = run(["pitch_sim.netlab.relay", "a0", "b0", *flags])
    assert out.returncode == 2 and message in out.stderr and "Traceback" not in out.stderr
