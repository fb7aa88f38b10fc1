"""Which candidate views the arm can reach: multi-start damped-least-squares IK and collision checks.

For every candidate ``camera_to_world`` pose, :func:`filter` returns a :class:`ReachResult`:
either a reachable view (the configuration ``q``, the roll about the optical axis that was
used, and the pose actually reached) or a typed reason why not (:class:`Reason`).

The modules, from the arm's geometry to the verdict:

* :mod:`~arm_nbv.reach.kinematics` — :class:`BatchKinematics`: the camera's pose and
  Jacobian over a batch of configurations, in numpy.
* :mod:`~arm_nbv.reach.ik` — the batched damped-least-squares solver, :class:`ReachOptions`,
  :class:`Reason`, and :func:`solve_ik` for one pose.
* :mod:`~arm_nbv.reach.filtering` — :func:`filter`: the three passes that give every
  candidate its :class:`ReachResult`; :func:`sample_reachable`: views drawn over the
  hemisphere until enough are reachable (the comparison's test views, the reachable probes).
"""

from .filtering import ReachResult, filter, reachable_fraction, roll_values, sample_reachable
from .ik import IkResult, Reason, ReachOptions, solve_ik
from .kinematics import BatchKinematics, UnsupportedJointError

__all__ = [
    "Reason",
    "ReachOptions",
    "ReachResult",
    "IkResult",
    "BatchKinematics",
    "filter",
    "solve_ik",
    "reachable_fraction",
    "roll_values",
    "sample_reachable",
]
