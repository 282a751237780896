"""analysis: what is made of a run or a log (ROS-free).

A recorded log read back as a run with its metrics (``recorded_run``; its missing states are
counted on the Δt grid by ``stamp_grid``), the θ, q, u series of a log or CSV
(``recorded_series``), identification of I, c, k (``identification``; its start values:
``start_estimates``), exact CSV (``exact_csv``), metric tables (``tables``) and figures
(``plots``). May import ``base``, ``core``, ``response``, ``sim`` and ``logs``.
"""
