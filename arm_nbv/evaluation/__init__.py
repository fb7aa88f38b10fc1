"""The paper's experiments (``arm-nbv eval calibration | planners``: :mod:`arm_nbv.commands.eval`).

- :mod:`.calibration`, :mod:`.calibration_methods`: uncertainty calibration on held-out
  objects, SRCC and AUSE per method (Table I);
- :mod:`.planner_comparison`: NBV planners compared by how well their images render the
  object (Fig. 5/6), with :mod:`.metrics`, :mod:`.coverage` and :mod:`.paired`.
"""
