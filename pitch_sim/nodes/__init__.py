"""nodes: the ROS 2 nodes and their executables (``ros2 run pitch_sim <name>``).

Each node is a thin shell over named ROS-free parts: ``plant`` (over ``sim.plant``,
``sim.command_gate``, ``sim.command_mux``, with the timing policies ``lockstep`` and
``realtime``), ``pd_controller`` (over ``core.control``), ``recorder`` (over ``logs.writer`` and
``logs.completeness``), ``replay`` (over ``logs.reader``), ``composed`` (the loop's nodes in one
process) and ``collector`` (what pitch-sim run receives). ``topics`` is the topic contract, ``wire`` its
messages as CDR bytes on the loop's hot path,
``ros_params`` declares the parameter tables of ``core.parameters``, ``spin``/``stop``/``entry``
are the common main. May import ``base``, ``core``, ``response``, ``sim`` and ``logs``.
Importing it sets one BLAS thread for the process (``base.threads``), before rclpy and numpy,
and leaves ROS's message code generator unloaded (``base.message_codegen``).
"""

from ..base.message_codegen import skip_message_codegen
from ..base.threads import single_blas_thread

single_blas_thread()
skip_message_codegen()
