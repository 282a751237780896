"""No ROS message code generator in a running pitch_sim process.

The first use of a ROS message type (a publisher, a subscription) imports ``rosidl_generator_py``
for its ``import_type_support``; that package's ``__init__`` also imports, optionally, its code
generator ``generate_py_impl`` (rosidl_parser and lark, a grammar parser), which is for building
message packages and never runs here: 0.02–0.05 CPU-s of the 0.35–0.41 CPU-s that each node
process cost to start with it on this 2-core machine (``bench/node_start.py``). ``skip_message_codegen()``
marks that one module as absent (``sys.modules[name] = None``, Python's documented way to block
an import), which rosidl_generator_py catches as an ImportError and goes on without it. It acts
only before the package is first imported — the node executables (``pitch_sim.nodes``) and
``pitch-sim`` call it first — and never where the package is already loaded.
"""

import sys

#: The optional module of rosidl_generator_py that is blocked, and its package.
MODULE, PACKAGE = "rosidl_generator_py.generate_py_impl", "rosidl_generator_py"


def skip_message_codegen():
    """Block ``rosidl_generator_py.generate_py_impl`` unless rosidl_generator_py is loaded (module doc)."""
    if PACKAGE not in sys.modules:
        sys.modules.setdefault(MODULE, None)
