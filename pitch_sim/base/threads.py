"""One BLAS thread per pitch_sim process, unless the environment says otherwise.

pitch_sim computes scalar RK4 steps and matrices of a few rows, where the thread pool of
numpy's OpenBLAS (one thread per core) never helps: its threads start and spin as numpy is
imported, 0.1 CPU-s of the 0.5 CPU-s that each node process costs to start on this 2-core
machine (``bench/node_start.py``), and spin again after BLAS calls, taking a core from the
loop's other processes. ``single_blas_thread()`` sets ``OPENBLAS_NUM_THREADS=1`` where it is not
set. It acts only before numpy is first imported — the node executables (``pitch_sim.nodes``)
and ``pitch-sim`` call it first — and the processes started from there inherit it.
"""

import os

#: The variable and the value set when absent.
VARIABLE, VALUE = "OPENBLAS_NUM_THREADS", "1"


def single_blas_thread():
    """Set ``OPENBLAS_NUM_THREADS=1`` in this process's environment unless it is set (module doc)."""
    os.environ.setdefault(VARIABLE, VALUE)
