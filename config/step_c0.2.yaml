# Open-loop step moment U0 = 1 N·m at t = 2 s, damping c = 0.2 N·m·s/rad (no controller).
# Study case (uav-pitch-dynamics-study): I = 1 kg·m², k = 2 N·m/rad, dt = 1 ms, T = 6 s.
# ROS 2 params file; /**/ = the node of that name in any namespace (-r __ns:=/uav1 works).
# ros2 run pitch_sim plant --ros-args --params-file <this file>; also read by pitch-sim.
/**/plant:
  ros__parameters:
    inertia: 1.0
    damping: 0.2
    stiffness: 2.0
    dt: 0.001
    duration: 6.0
    theta0: 0.0
    q0: 0.0
    input:
      type: step
      time: 2.0
      magnitude: 1.0
    command_publishers: 0
