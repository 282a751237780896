"""launch_testing: the package's launch file with a recorder ends by itself after the scenario,
every process exits 0, and the plant says every subscriber acknowledged the 6001 states.

    launch_test test/launch/launch_testing_loop.py output:=/tmp/loop.mcap

Run by test/test_ros_cli.py where launch_testing is installed (a ROS 2 install or the ros2-cli
test tool); CI has none.
"""

import os
import unittest

import launch_testing
import launch_testing.asserts
from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration

from launch import LaunchDescription


def generate_test_description():
    loop = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(os.path.join(get_package_share_directory("pitch_sim"), "launch",
                                                   "pitch_sim.launch.py")),
        launch_arguments={"record": "true", "output": LaunchConfiguration("output")}.items())
    return LaunchDescription([
        DeclareLaunchArgument("output", default_value="loop.mcap"),
        loop,
        launch_testing.actions.ReadyToTest(),
    ])


class TestTheRun(unittest.TestCase):

    def test_plant_finishes_and_reports_acknowledgement(self, proc_output):
        proc_output.assertWaitFor("every subscriber acknowledged the 6001 states", timeout=60, stream="stderr")


@launch_testing.post_shutdown_test()
class TestAfterShutdown(unittest.TestCase):

    def test_every_process_exited_cleanly(self, proc_info):
        launch_testing.asserts.assertExitCodes(proc_info)
