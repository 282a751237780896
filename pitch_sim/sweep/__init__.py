"""Sweeps of a scenario over grids and distributions of its parameters (``pitch-sim sweep``).

``space`` (what varies), ``run`` (members, final values from ``final_value``, results),
``kernel`` (the loop, compiled) with ``law`` (the controller's law), ``running`` (its running
metrics), ``sample_pair`` (two samples of the ideal loop in one pass), ``flight_kernel`` (the
flight-like models) and ``normals`` (their seeded normals, vectorised), ``scheduler`` (blocks
on Dask), ``spec`` (acceptance, summary, best member) and ``report`` (tables, figures).
ROS-free; may import ``base``, ``core``, ``response``, ``sim`` and ``analysis``.
"""
