"""pitch_sim: UAV pitch-axis simulation and control, I·θ'' + c·θ' + k·θ = u.

Units everywhere: SI, angles in rad, θ in rad, q = θ' in rad/s, moment u in N·m; a positive
moment increases θ. The layers, each a folder whose ``__init__`` says what it holds and what it
may import (doc/architecture.md draws the picture):

    base      errors, shipped files, the DDS profile              ROS-free
    core      model, RK4, inputs, PD law, sampled loop, tables     ROS-free
    response  metrics, the final-value rule, evaluation           ROS-free
    sim       offline engine, the plant's simulation and commands ROS-free
    logs      the MCAP format: read, salvage, write, account       ROS-free
    analysis  recorded runs, identification, tables, figures       ROS-free
    sweep     sweeps on Dask with a compiled kernel                ROS-free
    studies   the study, with one command                         ROS-free (but --via-ros)
    nodes     the ROS 2 nodes: shells over the parts above
    runs      a scenario through the nodes: plan, two layouts
    commands  the pitch-sim command line
"""

__version__ = "0.1.0"
