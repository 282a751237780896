"""base: what every other layer stands on (ROS-free).

The errors that name a parameter, its value and the rule (``validation``), where the shipped
files are, installed or in a source tree (``resources``), and the Fast DDS profile the loop's
processes load (``dds``, environment variables only), one BLAS thread per process
(``threads``) and no ROS message code generator loaded at run time (``message_codegen``). Imports nothing of pitch_sim.
"""
