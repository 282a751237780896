"""Plant + PD controller closed loop from one scenario file (a ROS 2 params file).

    ros2 launch pitch_sim pitch_sim.launch.py
    ros2 launch pitch_sim pitch_sim.launch.py scenario:=/path/to/scenario.yaml use_sim_time:=true
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    scenario = LaunchConfiguration('scenario')
    use_sim_time = LaunchConfiguration('use_sim_time')
    return LaunchDescription([
        DeclareLaunchArgument(
            'scenario',
            default_value=PathJoinSubstitution([FindPackageShare('pitch_sim'), 'config', 'pd.yaml']),
            description='Scenario: ROS 2 params file with plant and pd_controller sections'),
        DeclareLaunchArgument(
            'use_sim_time', default_value='false',
            description='Controller follows the /clock published by the plant'),
        Node(
            package='pitch_sim',
            executable='plant',
            name='plant',
            parameters=[scenario],
            output='screen',
            emulate_tty=True,
        ),
        Node(
            package='pitch_sim',
            executable='pd_controller',
            name='pd_controller',
            parameters=[scenario, {'use_sim_time': use_sim_time}],
            output='screen',
            emulate_tty=True,
        ),
    ])
