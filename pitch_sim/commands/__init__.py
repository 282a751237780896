"""commands: the ``pitch-sim`` subcommands, one module each (``simulate``, ``run``,
``analyze``, ``identify``, ``study``, ``sweep``), each with ``add_arguments(parser)`` and
``main(args)``. The top of the tree: may import ``base``, ``core``, ``response``, ``sim``,
``logs``, ``analysis``, ``sweep``, ``runs``, ``studies`` and ``nodes`` (heavy and ROS modules
inside ``main`` only, so ``pitch-sim --help`` works anywhere).
"""
