"""ROS 2 nodes of pitch_sim: plant, controllers, recorder and their shared topic contract."""
