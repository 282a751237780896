"""Sweeps of a scenario over grids and distributions of its parameters (``pitch-sim sweep``).

``space`` (what varies), ``equilibrium`` (each member's final value), ``kernel`` (the loop
and its metrics, compiled), ``run`` (blocks on Dask), ``spec`` (acceptance, summary, best
member) and ``report`` (tables and figures).
"""
