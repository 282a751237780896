"""pitch_sim: UAV pitch-axis simulation and control, I·θ'' + c·θ' + k·θ = u.

Units everywhere: SI, angles in rad, θ in rad, q = θ' in rad/s, moment u in N·m;
a positive moment increases θ. The numerical core (model, integrator, inputs, control,
metrics, engine, studies) imports no ROS; the nodes in ``pitch_sim.nodes`` adapt it to ROS 2.
"""

__version__ = "0.1.0"
