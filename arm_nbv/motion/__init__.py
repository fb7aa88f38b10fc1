"""Joint-space motion: OMPL paths, Ruckig timing, and the checks before execution.

Three verbs, one per step of getting the arm from the current view to the next:

* :func:`plan` — a collision-free joint-space path from ``q_start`` to ``q_goal``. The
  straight joint-space line is checked first (most moves between neighbouring hemisphere
  views are free, and a line is the shortest path there is); only if it collides does an
  OMPL planner (RRTConnect by default) search, followed by shortcutting. Failures are
  values (:class:`PlanStatus`), never exceptions.
* :func:`time_parametrize` — a jerk-limited :class:`Trajectory` along that path with
  Ruckig, within the robot YAML's velocity, acceleration and jerk limits times the speed
  scales of :class:`MotionSettings`.
* :func:`check` — every sample at the simulator's rate (and finer) within position
  limits and collision-free, finite-difference velocity, acceleration and jerk within
  limits, at rest at both ends. Execution refuses a trajectory that fails it.

The modules, in the order a motion goes through them:

* :mod:`~arm_nbv.motion.settings` — :class:`MotionSettings` and the checks of every input.
* :mod:`~arm_nbv.motion.sweep` — how finely a joint-space motion must be collision-checked
  (the lever bound), and the culled checker that does it.
* :mod:`~arm_nbv.motion.planning` — :func:`plan`: the straight line, OMPL, shortcutting.
* :mod:`~arm_nbv.motion.timing` — one Ruckig problem per segment, and the pass-through
  velocities at the waypoints.
* :mod:`~arm_nbv.motion.trajectory` — :class:`Trajectory` and :func:`time_parametrize`.
* :mod:`~arm_nbv.motion.checks` — :func:`check` and its :class:`CheckReport`.
"""

from .checks import CheckFailure, CheckReport, FailureKind, check
from .planning import PlanResult, PlanStatus, plan
from .settings import PLANNERS, SIM_DT, MotionInputError, MotionSettings, load_motion_settings
from .sweep import first_collision_on_segment, segment_steps, sweep_radii
from .timing import BLEND_FRACTIONS
from .trajectory import Trajectory, straight_durations, time_parametrize

__all__ = [
    "MotionSettings",
    "load_motion_settings",
    "MotionInputError",
    "PlanStatus",
    "PlanResult",
    "plan",
    "sweep_radii",
    "segment_steps",
    "first_collision_on_segment",
    "Trajectory",
    "time_parametrize",
    "straight_durations",
    "FailureKind",
    "CheckFailure",
    "CheckReport",
    "check",
    "PLANNERS",
]
