"""runs: a scenario run through the real ROS nodes.

``plan`` (ROS-free) says what to start, with which arguments and how to judge the result;
``processes`` executes a plan as one process per node, ``in_process`` as nodes composed in
this process; ``loop.run_loop`` plans and executes. May import ``base``, ``core``,
``response``, ``sim``, ``logs``, ``analysis`` and ``nodes``; rclpy only inside the layouts.
"""
