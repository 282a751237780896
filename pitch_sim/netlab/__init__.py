"""netlab: test hosts for the loop across a network (ROS-free, Linux, root).

``hosts`` makes network namespaces on a bridge (one per host, veth pairs, multicast across the
bridge); ``relay`` is a user-space frame relay that delays, drops and cuts a host's link. Used
by the network tests and benchmarks; imports nothing of pitch_sim.
"""
