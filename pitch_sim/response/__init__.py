"""response: judging a response (ROS-free).

Step metrics with their definitions (``metrics``), the one final-value rule model → estimated
→ last sample (``final_value``, with the tail fit of ``tail_fit``) and the evaluation every
command uses (``evaluation.evaluate``/``judge``). May import ``base`` and ``core``.
"""
