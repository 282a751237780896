"""What a pitch_sim process sets before rclpy and numpy load (base.threads, base.message_codegen):
one OpenBLAS thread unless the environment says otherwise, and ROS's message code generator
(rosidl_parser.parser and lark) left unloaded while message types still get their type support."""

import os
import subprocess
import sys

import pytest

#: Loads a message type's C type support as a publisher does, then reports what is loaded.
PROBE = ("import os, sys\n"
         "from sensor_msgs.msg import JointState\n"
         "JointState.__class__.__import_type_support__()\n"
         "assert JointState._TYPE_SUPPORT is not None\n"
         "print(os.environ.get('OPENBLAS_NUM_THREADS'), 'lark' in sys.modules, 'rosidl_parser.parser' in sys.modules)\n")


def probe(first, **env):
    environ = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    done = subprocess.run([sys.executable, "-c", first + PROBE], capture_output=True, text=True,
                          env={**environ, **env})
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


@pytest.mark.parametrize("first", ["import pitch_sim.nodes\n", "import pitch_sim.cli\n"])
def test_node_and_cli_processes_set_one_blas_thread_and_skip_the_code_generator(first):
    assert probe(first) == ["1", "False", "False"]
    assert probe(first, OPENBLAS_NUM_THREADS="2")[0] == "2"  # a value the user set is kept


def test_without_pitch_sim_first_rclpy_loads_the_code_generator():
    """The cost the skip removes is real in these wheels (if rosidl stops loading it, drop the skip)."""
    assert probe("") == ["None", "True", "True"]
