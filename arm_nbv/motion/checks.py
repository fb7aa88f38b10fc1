"""The check before execution: limits, collisions and rest, sample by sample."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from .settings import SIM_DT, MotionInputError, MotionSettings, load_motion_settings
from .sweep import _EdgeValidator, _sweep_times
from .trajectory import Trajectory


class FailureKind(enum.Enum):
    """What a trajectory sample violated."""

    POSITION = "position"
    VELOCITY = "velocity"
    ACCELERATION = "acceleration"
    JERK = "jerk"
    COLLISION = "collision"
    NOT_AT_REST = "not_at_rest"


_UNITS = {FailureKind.POSITION: "rad", FailureKind.VELOCITY: "rad/s", FailureKind.ACCELERATION: "rad/s²",
          FailureKind.JERK: "rad/s³", FailureKind.NOT_AT_REST: "rad/s"}


@dataclass(frozen=True)
class CheckFailure:
    """The worst violation of one kind (for a collision: the first one in time)."""

    kind: FailureKind
    time: float
    """[s] from the trajectory's start."""
    joint: str = ""
    """Joint concerned ('' for a collision)."""
    value: float = 0.0
    """The offending value (units of the kind); for a collision 0."""
    limit: float = 0.0
    """The limit it exceeded."""
    detail: str = ""
    """For a collision, the two geometries in contact."""

    def __str__(self) -> str:
        return self.describe()

    def describe(self) -> str:
        """One line: what, where, by how much."""
        if self.kind is FailureKind.COLLISION:
            return f"collision at t={self.time:.3f} s: {self.detail}"
        unit = _UNITS[self.kind]
        if self.kind is FailureKind.NOT_AT_REST:
            return f"not at rest at t={self.time:.3f} s: {self.joint} moves at {self.value:.3g} {unit}"
        if self.kind is FailureKind.POSITION:
            return (f"position of {self.joint} {self.value:.4f} {unit} outside its limit {self.limit:.4f} {unit}"
                    f" at t={self.time:.3f} s")
        return (f"{self.kind.value} of {self.joint} {abs(self.value):.4g} {unit} exceeds its limit "
                f"{self.limit:.4g} {unit} at t={self.time:.3f} s")


@dataclass(frozen=True)
class CheckReport:
    """Result of :func:`check`."""

    ok: bool
    """No failure of any kind."""
    failures: tuple[CheckFailure, ...]
    """At most one per kind: the worst (collisions: the first)."""
    duration: float
    """[s] of the trajectory checked."""
    dt: float
    """[s] step of the finite differences (the requested rate × ``check_oversample``)."""
    samples: int
    """Samples taken for the finite differences."""
    collision_checks: int
    """Configurations collision-checked (sim-rate samples plus refinements)."""
    peak_ratios: dict[str, float] = field(default_factory=dict)
    """Largest finite-difference |velocity|, |acceleration|, |jerk| as fractions of the limits."""

    def summary(self) -> str:
        """One line for a person: why it failed, or that it passed and how close to the limits."""
        if self.ok:
            peaks = ", ".join(f"{100 * v:.0f}% {k}" for k, v in self.peak_ratios.items())
            return (f"ok: {self.duration:.3f} s, collision-free over {self.collision_checks} checks, "
                    f"peaks {peaks} of the limits")
        first = self.failures[0].describe()
        more = len(self.failures) - 1
        return first + (f" (and {more} more: {', '.join(f.kind.value for f in self.failures[1:])})" if more else "")


def check(trajectory: Trajectory, robot, obstacles=(), dt: float = SIM_DT,
          settings: MotionSettings | None = None) -> CheckReport:
    """Check ``trajectory`` before execution against ``robot``'s own limits and ``obstacles``.

    * Collisions and position limits at every ``dt`` [s] (the simulator's step) and finer,
      so that nothing moves more than ``settings.collision_resolution`` between checks.
    * Finite-difference velocity, acceleration and jerk at ``dt / check_oversample``, over
      the trajectory padded with rest before and after (a jump at either end shows), each
      within the robot's limit × (1 + ``limit_tolerance``) plus the rounding error of the
      difference. Differences of a trajectory within its limits never exceed them (they are
      averages of the derivative), so a pass is exact up to rounding.
    * At rest at both ends.
    """
    settings = settings or load_motion_settings()
    if not isinstance(trajectory, Trajectory):
        raise MotionInputError("trajectory", f"check needs a motion.Trajectory, got {type(trajectory).__name__}")
    if trajectory.nq != robot.nq:
        raise MotionInputError("trajectory", f"trajectory has {trajectory.nq} joints, {robot!r} has {robot.nq}")
    if not dt > 0:
        raise MotionInputError("dt", f"must be positive [s], got {dt}")
    dt = min(dt, SIM_DT)
    names = robot.joint_names
    failures: list[CheckFailure] = []
    duration = trajectory.duration

    # -- derivatives by finite differences
    h = dt / settings.check_oversample
    k_end = int(math.ceil(duration / h - 1e-9))
    t = np.arange(-3, k_end + 4) * h
    q = trajectory.sample(t)[0]
    tol = settings.limit_tolerance
    rounding = 4.0 * np.finfo(float).eps * max(1.0, float(np.max(np.abs(q))))
    peaks = {}
    for order, (kind, lim) in enumerate(((FailureKind.VELOCITY, robot.velocity_limits),
                                         (FailureKind.ACCELERATION, robot.acceleration_limits),
                                         (FailureKind.JERK, robot.jerk_limits)), start=1):
        deriv = np.diff(q, n=order, axis=0) / h**order
        allowed = lim * (1 + tol) + rounding * 2**order / h**order
        ratio = np.abs(deriv) / lim
        peaks[kind.value] = float(ratio.max()) if ratio.size else 0.0
        excess = np.abs(deriv) - allowed
        if excess.size and excess.max() > 0:
            k, i = np.unravel_index(int(np.argmax(excess)), excess.shape)
            t_at = float(t[k] + order * h / 2)
            failures.append(CheckFailure(kind, min(max(t_at, 0.0), duration), names[i], float(deriv[k, i]), float(lim[i])))

    # -- at rest at both ends
    for t_end in (0.0, duration):
        _, qd, qdd = trajectory.sample(t_end)
        moving = np.abs(qd) > 1e-9 * robot.velocity_limits
        if np.any(moving):
            i = int(np.argmax(np.abs(qd)))
            failures.append(CheckFailure(FailureKind.NOT_AT_REST, t_end, names[i], float(qd[i]), 0.0))
            break

    # -- position limits and collisions, at the sim rate and finer
    edge = _EdgeValidator(robot, obstacles, settings.collision_resolution)
    times = _sweep_times(trajectory, 0.0, duration, dt, robot.acceleration_limits, edge.radii,
                         edge.resolution) if duration > 0 else np.zeros(1)
    qs = trajectory.sample(times)[0]
    below = robot.lower - 1e-9 - qs
    above = qs - robot.upper - 1e-9
    excess = np.maximum(below, above)
    if excess.max() > 0:
        k, i = np.unravel_index(int(np.argmax(excess)), excess.shape)
        limit = robot.lower[i] if below[k, i] > above[k, i] else robot.upper[i]
        failures.append(CheckFailure(FailureKind.POSITION, float(times[k]), names[i], float(qs[k, i]), float(limit)))
    hit = edge.first_collision_among(qs)
    if hit is not None:
        contact = edge.report(qs[hit])
        pair = " touches ".join(contact.pair) if contact.pair else "contact"
        failures.append(CheckFailure(FailureKind.COLLISION, float(times[hit]), detail=f"{contact.kind}: {pair}"))
    n_checks = edge.n_checks

    order = [FailureKind.COLLISION, FailureKind.POSITION, FailureKind.VELOCITY, FailureKind.ACCELERATION,
             FailureKind.JERK, FailureKind.NOT_AT_REST]
    failures.sort(key=lambda f: order.index(f.kind))
    return CheckReport(not failures, tuple(failures), duration, h, len(t), n_checks, peaks)
