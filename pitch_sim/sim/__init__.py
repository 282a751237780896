"""sim: running the model (ROS-free).

The offline engine (``engine``: single runs through ``Stepper.step``, batch runs), the sampled
run it returns (``trajectory``), the plant node's state and step (``plant.PlantSimulation``,
the engine's step function and convention), the plant's command path (``command_gate``:
validation, limits, timeout policy; ``command_mux``: inputs by priority, which state a
lockstep answer belongs to) and RK4's measured order (``convergence``). May import ``base``,
``core`` and ``response``.
"""
