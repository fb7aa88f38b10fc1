"""Motion settings (``planners/motion.yaml``), the error every motion verb raises for a
malformed input (its checks are :mod:`arm_nbv.validation`'s), and the limits a trajectory
is timed with."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Literal

from ..errors import ConfigError, InputError
from ..presets import load_preset


PLANNERS = ("rrt_connect", "rrt", "rrt_star", "bit_star", "prm")
"""OMPL planners :attr:`MotionSettings.planner` can name."""

SIM_DT = 1.0 / 240.0
"""PyBullet's default step [s]: the rate :func:`~arm_nbv.motion.check` samples at least at."""


@dataclass(frozen=True)
class MotionSettings:
    """Motion-planning and timing settings (``planners/motion.yaml``)."""

    planner: Literal["rrt_connect", "rrt", "rrt_star", "bit_star", "prm"] = "rrt_connect"
    """OMPL planner used when the straight line collides: ``rrt_connect`` (bidirectional,
    returns the first path), ``rrt``, ``rrt_star`` and ``bit_star`` (asymptotically
    optimal: they use the whole time limit), ``prm`` (roadmap)."""
    time_limit: float = 1.0
    """Planner budget [s]; no exact solution within it is :attr:`PlanStatus.NO_PATH`."""
    range: float = 0.0
    """Tree extension step [rad] of the RRT planners; 0 lets OMPL choose (20 % of the
    joint space's extent)."""
    try_direct: bool = True
    """Check the straight joint-space line first and return it when it is free."""
    shortcut_rounds: int = 3
    """Rounds of OMPL's random partial shortcuts after the deterministic ones."""
    shortcut_checks: int = 1500
    """Collision checks the shortcutting may spend after its first greedy pass; once spent,
    every further shortcut is refused (the path stays valid). A count rather than a time
    budget, so that a seed gives the same path on any machine."""
    collision_resolution: float = 0.01
    """Largest motion [m] of any point of the arm between two checked states (see
    :mod:`arm_nbv.motion.sweep`): nothing at least this thick is passed through unnoticed."""
    velocity_scale: float = 1.0
    """Fraction (0, 1] of the robot's velocity limits the trajectory may use."""
    acceleration_scale: float = 1.0
    """Fraction (0, 1] of the robot's acceleration limits the trajectory may use."""
    jerk_scale: float = 1.0
    """Fraction (0, 1] of the robot's jerk limits the trajectory may use."""
    blend: bool = True
    """Pass through interior waypoints with a chosen velocity instead of stopping."""
    blend_attempts: int = 3
    """Halvings of a colliding blend's velocities before stopping at that waypoint."""
    check_oversample: int = 4
    """:func:`~arm_nbv.motion.check` takes finite differences at ``1 / (dt · check_oversample)`` [Hz]."""
    limit_tolerance: float = 1e-6
    """Relative tolerance of :func:`~arm_nbv.motion.check` on velocity, acceleration and jerk limits."""
    seed: int = 0
    """Seed of planning when :func:`~arm_nbv.motion.plan` is given no generator."""
    source: str = ""
    """File the settings were read from (filled in by the loader)."""

    def __post_init__(self):
        src = self.source or "<motion settings>"
        for key in ("time_limit", "collision_resolution"):
            if not getattr(self, key) > 0:
                raise ConfigError(src, key, f"must be positive, got {getattr(self, key)}")
        if self.range < 0:
            raise ConfigError(src, "range", f"must be 0 (OMPL's choice) or positive [rad], got {self.range}")
        for key in ("velocity_scale", "acceleration_scale", "jerk_scale"):
            if not 0.0 < getattr(self, key) <= 1.0:
                raise ConfigError(src, key, f"must be in (0, 1], got {getattr(self, key)}")
        if self.shortcut_checks < 0:
            raise ConfigError(src, "shortcut_checks", f"must be 0 or more, got {self.shortcut_checks}")
        if self.shortcut_rounds < 0:
            raise ConfigError(src, "shortcut_rounds", f"must be 0 or more, got {self.shortcut_rounds}")
        if self.blend_attempts < 0:
            raise ConfigError(src, "blend_attempts", f"must be 0 or more, got {self.blend_attempts}")
        if self.check_oversample < 1:
            raise ConfigError(src, "check_oversample", f"must be 1 or more, got {self.check_oversample}")
        if not 0.0 <= self.limit_tolerance < 0.1:
            raise ConfigError(src, "limit_tolerance", f"must be in [0, 0.1), got {self.limit_tolerance}")


def load_motion_settings(path_or_name: str | os.PathLike = "motion", **overrides) -> MotionSettings:
    """Read motion settings by preset name (``motion``) or path; ``overrides`` replace keys
    (``time_limit=0.2``) and are checked like the file's own."""
    return load_preset(MotionSettings, "motion settings", path_or_name, overrides)


class MotionInputError(InputError):
    """A configuration, path or trajectory handed to :mod:`arm_nbv.motion` is malformed
    (wrong shape, not finite, for another robot); ``argument`` names it."""


def _limits(robot, settings: MotionSettings):
    return (robot.velocity_limits * settings.velocity_scale,
            robot.acceleration_limits * settings.acceleration_scale,
            robot.jerk_limits * settings.jerk_scale)
