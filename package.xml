<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pitch_sim</name>
  <version>0.1.0</version>
  <description>UAV pitch-axis simulation and control: RK4 plant, PD controller, MCAP recorder, replay, offline analysis and the pitch-dynamics study.</description>
  <maintainer email="pitch-sim@example.com">pitch_sim maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- MCAP Python library: rosdistro's pip key, which installs mcap and mcap-ros2-support. -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- pitch-sim sweep (offline tool, not the nodes): compiled kernel, blocks on Dask, progress
       bar. Debian/Ubuntu package these (python3-numba, python3-dask, python3-distributed,
       python3-tqdm). pyarrow (Parquet tables) has no Debian/Ubuntu package and so no rosdep
       key here: `pip install pyarrow`; without it the sweep writes members.csv only and says so. -->
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
