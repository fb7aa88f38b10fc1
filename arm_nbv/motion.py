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

Collision-check resolution (how "fine enough" is derived)
---------------------------------------------------------
For a revolute joint i, every point of a collision geometry g it carries lies within a
lever L_gi [m] of its axis, for *every* configuration: the bounding sphere of g (around
its parent joint's origin) plus the fixed joint-to-joint offsets up the chain to joint i
(triangle inequality; prismatic joints: lever 1, their travel adds to the offsets).
Moving from q to q' therefore moves no point of g more than Σ_i L_gi |q'_i - q_i| [m].
A straight segment is checked at ``n = ceil(max_g Σ_i L_gi |Δq_i| / d)`` equally spaced
states, with d = ``collision_resolution``: between two checked states nothing moves more
than d, so no obstacle, and no link, at least d thick can be passed through unnoticed.
Relative motion of two links is caused only by the joints between them, so the same
bound covers self-collisions. :func:`sweep_radii` gives r_i = max_g L_gi (a UR5:
1.30, 1.16, 0.72, 0.33, 0.24, 0.14 m/rad, so ~130 checks per radian of the base at
d = 1 cm). OMPL's planners and shortcutting use the same rule through a motion validator
(:class:`_OmplMotionValidator`); timed (curved) trajectories use it between samples with
a velocity bound (:func:`_sweep_times`).

The same levers make the checks cheap: a group of consecutive states is checked with
only the collision pairs whose bounding boxes, inflated by how far each geometry can
move within the group, overlap; the other pairs are provably apart at every state of
the group, so the verdicts equal the robot's full check (:class:`_CulledChecker`).

Timing through waypoints (the community Ruckig has no intermediate waypoints)
-----------------------------------------------------------------------------
Each path segment W_k → W_k+1 is one Ruckig problem with prescribed boundary states
(W_k, V_k, 0) → (W_k+1, V_k+1, 0), concatenated exactly. The ends are at rest. With
zero velocity at both ends of a segment, Ruckig's Phase synchronization keeps it on its
straight line (the one collision-checked by :func:`plan`). At an interior waypoint the
pass-through velocity V_k points along the bisector of the two adjacent unit directions;
a joint that changes direction there (or does not move on one side) gets zero velocity;
each joint is capped by its velocity limit and by the speed from which it could still
stop, jerk-limited, within either adjacent segment's share of its travel; of that
largest admissible velocity, the fraction (0, ¼, ½, ¾, 1) that makes the two adjacent
Ruckig segments shortest is taken, waypoint by waypoint from stop-and-go, in two
sweeps (so the duration never exceeds stopping at every waypoint; on OMPL paths in the
``car`` scene it comes within ~1.07× of TOPPRA's, against ~1.35× when stopping).
Blended segments leave the straight lines, so each is re-checked densely (same
resolution rule, with a velocity bound between samples); a segment that collides or
leaves the position limits halves the blend velocities at its two ends, and after
``blend_attempts`` halvings stops there (zero velocity: straight and already checked).
The result can only be as slow as stopping at every waypoint, which is the floor.

The :class:`Trajectory` keeps Ruckig's piecewise-constant-jerk pieces (per joint: start
time, position, velocity, acceleration, jerk) and evaluates them itself, vectorized;
:meth:`Trajectory.save` writes exactly those numbers, so a loaded trajectory reproduces
every sample bit for bit.
"""

from __future__ import annotations

import enum
import logging
import math
import os
import time
import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from . import config as config_io
from .errors import ArmNbvError, ConfigError
from .presets import preset_path

log = logging.getLogger(__name__)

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
    "FailureKind",
    "CheckFailure",
    "CheckReport",
    "check",
    "PLANNERS",
]

PLANNERS = ("rrt_connect", "rrt", "rrt_star", "bit_star", "prm")
"""OMPL planners :attr:`MotionSettings.planner` can name."""

SIM_DT = 1.0 / 240.0
"""PyBullet's default step [s]: the rate :func:`check` samples at least at."""


# =============================================================================== settings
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
    budget, so that a seed gives the same path on any machine (~20 µs per check)."""
    collision_resolution: float = 0.01
    """Largest motion [m] of any point of the arm between two checked states (see the
    module docstring): nothing at least this thick is passed through unnoticed."""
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
    """:func:`check` takes finite differences at ``1 / (dt · check_oversample)`` [Hz]."""
    limit_tolerance: float = 1e-6
    """Relative tolerance of :func:`check` on velocity, acceleration and jerk limits."""
    seed: int = 0
    """Seed of planning when :func:`plan` is given no generator."""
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
    path = Path(path_or_name)
    if path.suffix not in (".yaml", ".yml"):
        path = preset_path("planners", str(path_or_name), "motion settings")
    data = config_io.load_yaml(path)
    data.update(overrides)
    data["source"] = str(path)
    return config_io.from_dict(MotionSettings, data, source=str(path))


class MotionInputError(ArmNbvError, ValueError):
    """A configuration, path or trajectory handed to :mod:`arm_nbv.motion` is malformed
    (wrong shape, not finite, for another robot)."""


def _as_configuration(robot, q, name: str) -> np.ndarray:
    try:
        arr = np.asarray(q, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise MotionInputError(f"{name} must be {robot.nq} joint values [rad], got {q!r}") from None
    if arr.shape != (robot.nq,):
        raise MotionInputError(f"{name} must have {robot.nq} joint values ({', '.join(robot.joint_names)}), "
                               f"got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise MotionInputError(f"{name} must be finite, got {list(arr)}")
    return arr


def _limit_violation(robot, q: np.ndarray, tol: float = 1e-9) -> str:
    """'' when ``q`` is within the position limits, else which joint is out and by how much."""
    for i, name in enumerate(robot.joint_names):
        if q[i] < robot.lower[i] - tol:
            return f"{name} = {q[i]:.4f} rad is below its lower limit {robot.lower[i]:.4f} rad"
        if q[i] > robot.upper[i] + tol:
            return f"{name} = {q[i]:.4f} rad is above its upper limit {robot.upper[i]:.4f} rad"
    return ""


# ===================================================================== collision sweeping
@dataclass(frozen=True, eq=False)
class _Levers:
    """Configuration-independent motion bounds of the robot's collision geometries.

    ``levers[g, i]`` [m/rad] bounds the distance of every point of geometry ``g`` from
    the axis of joint ``i`` (0 when joint ``i`` does not move ``g``): the bounding sphere
    of ``g``'s local AABB around its parent joint's origin, plus the fixed translations of
    the joint placements up to joint ``i`` (triangle inequality; a prismatic joint adds
    its largest travel and has lever 1 for itself). Moving from ``q`` to ``q'`` therefore
    moves every point of ``g`` by at most ``levers[g] @ |q' - q|`` [m].
    """

    levers: np.ndarray  # (n_geoms, nq)
    radii: np.ndarray  # (nq,) = levers.max(axis=0)


_LEVER_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _levers(robot) -> _Levers:
    cached = _LEVER_CACHE.get(robot)
    if cached is not None:
        return cached
    model = robot.model
    if model.nq != model.nv:
        raise MotionInputError(f"{robot!r} has joints with nq != nv (continuous or free joints); "
                               "joint-space planning supports revolute and prismatic joints only")
    for j in range(1, model.njoints):
        if model.joints[j].nq not in (0, 1):
            raise MotionInputError(f"joint '{model.names[j]}' has {model.joints[j].nq} coordinates; "
                                   "only one-coordinate joints are supported")
    geoms = robot.geom_model.geometryObjects
    levers = np.zeros((robot.n_robot_geoms, robot.nq))
    for k in range(robot.n_robot_geoms):
        g = geoms[k]
        shape = g.geometry
        shape.computeLocalAABB()
        centre = g.placement.act(np.asarray(shape.aabb_center, float))
        d = float(np.linalg.norm(centre) + shape.aabb_radius)
        j = g.parentJoint
        while j > 0:
            joint = model.joints[j]
            prismatic = _is_prismatic(joint)
            if joint.nq == 1:
                levers[k, joint.idx_q] = 1.0 if prismatic else d
            d += float(np.linalg.norm(model.jointPlacements[j].translation))
            if prismatic:
                iq = joint.idx_q
                d += float(max(abs(robot.lower[iq]), abs(robot.upper[iq])))
            j = model.parents[j]
    # A joint that carries no collision geometry still moves the camera: never a 0 radius.
    radii = np.maximum(levers.max(axis=0) if len(levers) else np.zeros(robot.nq), 1e-3)
    out = _Levers(levers, radii)
    _LEVER_CACHE[robot] = out
    return out


def sweep_radii(robot) -> np.ndarray:
    """Per joint, how far [m per rad] any point of the links it moves can be from its axis.

    ``(nq,)`` [m/rad] (1 for a prismatic joint [m/m]): configuration-independent bounds
    (see the module docstring), so that a joint step Δq moves no point of the arm more than
    ``sweep_radii(robot) @ |Δq|`` [m].
    """
    return _levers(robot).radii


def _is_prismatic(joint) -> bool:
    name = joint.shortname()
    return "Prismatic" in name or name.startswith("JointModelP")


def segment_steps(levers: np.ndarray, q_a: np.ndarray, q_b: np.ndarray, resolution: float) -> int:
    """Number of equal steps of the line ``q_a`` → ``q_b`` that keeps every point's motion
    per step ≤ ``resolution`` [m]. ``levers``: :func:`sweep_radii` ``(nq,)`` or per-geometry
    ``(n_geoms, nq)`` bounds (the largest geometry sweep counts)."""
    sweep = float(np.max(np.asarray(levers) @ np.abs(np.asarray(q_b, float) - np.asarray(q_a, float))))
    return max(1, int(math.ceil(sweep / resolution - 1e-12)))


_ORDER_CACHE: dict[int, np.ndarray] = {}


def _bisection_order(n: int) -> np.ndarray:
    """Indices 0..n-1, the last first, then midpoints of ever finer halvings (collisions in
    the middle of a segment are found after a few checks rather than half of them)."""
    order = _ORDER_CACHE.get(n)
    if order is None:
        seen = np.zeros(n, bool)
        out = [n - 1]
        seen[n - 1] = True
        intervals = [(-1, n - 1)]
        while intervals:
            nxt = []
            for lo, hi in intervals:
                if hi - lo < 2:
                    continue
                mid = (lo + hi) // 2
                if not seen[mid]:
                    seen[mid] = True
                    out.append(mid)
                nxt += [(lo, mid), (mid, hi)]
            intervals = nxt
        order = np.array(out, int)
        if len(_ORDER_CACHE) < 4096:
            _ORDER_CACHE[n] = order
    return order


_BOX_CORNERS = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)  # (8, 3)


def _aabb_corners(shape) -> np.ndarray:
    """(8, 3) corners of a coal shape's local AABB."""
    shape.computeLocalAABB()
    lo = np.asarray(shape.aabb_local.min_, float)
    hi = np.asarray(shape.aabb_local.max_, float)
    return lo + _BOX_CORNERS * (hi - lo)


class _CulledChecker:
    """The robot's collision model, with pairs that provably cannot touch switched off.

    A private :class:`~arm_nbv.robot.CollisionChecker` (same geometries, pairs and
    narrow phase as ``robot.collision_checker``), whose pair activation this class owns.
    Before checking a group of states, :meth:`window` computes each robot geometry's
    world AABB at a reference state, inflated by the most any of its points moves to any
    state of the group (:class:`_Levers`), and activates only the pairs whose boxes
    overlap (obstacles: their fixed AABBs). Pairs left off are separated at every state
    of the group, so the verdicts equal the full check's; only faster.
    """

    def __init__(self, robot, obstacles: tuple):
        import pinocchio as pin

        from .robot import CollisionChecker

        self._pin = pin
        self.robot = robot
        self.full = CollisionChecker(robot, obstacles)
        self.model = robot.model
        self.data = self.full.model_data
        self.gm = self.full.geom_model
        self.gd = self.full.geom_data
        self.levers = _levers(robot).levers
        n_robot = robot.n_robot_geoms
        self.n_robot = n_robot
        objs = self.gm.geometryObjects
        self.corners = np.stack([_aabb_corners(objs[k].geometry) for k in range(n_robot)])  # (n_r, 8, 3)
        self.fixed = np.array([objs[k].parentJoint == 0 for k in range(n_robot)])
        pairs = [(cp.first, cp.second) for cp in self.gm.collisionPairs]
        self.first = np.array([min(p) for p in pairs], int)
        self.second = np.array([max(p) for p in pairs], int)
        n_geoms = self.gm.ngeoms
        # Static AABBs of obstacles (base frame), (n_geoms, 2, 3); robot rows filled per window.
        self.boxes = np.zeros((n_geoms, 2, 3))
        for k in range(n_robot, n_geoms):
            pts = _se3_apply(objs[k].placement, _aabb_corners(objs[k].geometry))
            self.boxes[k] = pts.min(axis=0), pts.max(axis=0)
        margins = [float(getattr(r, "security_margin", 0.0)) for r in self.gd.collisionRequests]
        self.half_margin = (max([0.0] + margins) + 1e-6) / 2  # [m] coal counts contact within the margin
        self.pair_mask = np.zeros((n_geoms, n_geoms), bool)  # upper triangle: the model's pairs
        self.pair_mask[self.first, self.second] = True

    def window(self, q_ref: np.ndarray, sweep: np.ndarray | None = None) -> int:
        """Activate the pairs that may touch at states whose geometry ``g`` lies within
        ``sweep[g]`` [m] of its placement at ``q_ref``; returns how many are active."""
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, q_ref)
        pin.updateGeometryPlacements(self.model, self.data, self.gm, self.gd)
        boxes = self.boxes
        oMg = self.gd.oMg
        placements = [oMg[k] for k in range(self.n_robot)]
        R = np.array([M.rotation for M in placements])  # (n_r, 3, 3)
        t = np.array([M.translation for M in placements])  # (n_r, 3)
        pts = np.einsum("gij,gcj->gci", R, self.corners) + t[:, None, :]
        boxes[: self.n_robot, 0] = pts.min(axis=1)
        boxes[: self.n_robot, 1] = pts.max(axis=1)
        lo = boxes[:, 0] - self.half_margin
        hi = boxes[:, 1] + self.half_margin
        if sweep is not None:
            lo[: self.n_robot] -= sweep[:, None]
            hi[: self.n_robot] += sweep[:, None]
        active = self.pair_mask.copy()
        for axis in range(3):
            below = np.less_equal.outer(lo[:, axis], hi[:, axis])  # lo_a <= hi_b
            active &= below
            active &= below.T
        self.gd.setActiveCollisionPairs(self.gm, active, True)
        return int(active.sum())

    def free(self, q: np.ndarray) -> bool:
        """Collision-free at ``q`` among the active pairs (call :meth:`window` first)."""
        return not self._pin.computeCollisions(self.model, self.data, self.gm, self.gd, q, True)

    def sweep_between(self, q_ref: np.ndarray, qs: np.ndarray) -> np.ndarray:
        """``(n_robot,)`` [m] the most any point of each geometry moves from ``q_ref`` to any of ``qs``."""
        return np.max(np.abs(qs - q_ref) @ self.levers.T, axis=0)


def _se3_apply(M, pts: np.ndarray) -> np.ndarray:
    return pts @ np.asarray(M.rotation).T + np.asarray(M.translation)


_CHECKERS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _culled_checker(robot, obstacles: tuple) -> _CulledChecker:
    per_robot = _CHECKERS.setdefault(robot, {})
    checker = per_robot.get(obstacles)
    if checker is None:
        if len(per_robot) > 8:
            per_robot.clear()
        checker = per_robot[obstacles] = _CulledChecker(robot, obstacles)
    return checker


class _EdgeValidator:
    """State and straight-segment validity of one robot among fixed obstacles."""

    GROUP = 32
    """States checked per culling window (more: fewer windows, more pairs left on)."""

    def __init__(self, robot, obstacles, resolution: float):
        self.robot = robot
        self.obstacles = tuple(obstacles)
        self.culled = _culled_checker(robot, self.obstacles)
        self.levers = self.culled.levers
        self.radii = sweep_radii(robot)
        self.resolution = float(resolution)
        self.lower = robot.lower - 1e-9
        self.upper = robot.upper + 1e-9
        self.n_checks = 0
        self.budget = math.inf  # segment checks beyond this count are refused (see _simplify)
        self.full = robot.collision_checker(self.obstacles)
        # Culling one state costs about as much as narrow-phase checking ~60 far-apart
        # pairs (~1.5 µs each); below that, single states are checked in full.
        self.window_single = len(self.culled.first) > 60

    def report(self, q: np.ndarray):
        """The robot's own :class:`~arm_nbv.robot.CollisionResult` at ``q`` (which pair)."""
        return self.robot.collision_checker(self.obstacles).check(q)

    def state_free(self, q: np.ndarray) -> bool:
        self.n_checks += 1
        if self.window_single:
            self.culled.window(q)
            return self.culled.free(q)
        return self.full.is_free(q)

    def state_valid(self, q: np.ndarray) -> bool:
        if np.any(q < self.lower) or np.any(q > self.upper):
            return False
        return self.state_free(q)

    def segment_free(self, q_a: np.ndarray, q_b: np.ndarray) -> bool:
        """Every state on the line from ``q_a`` (assumed valid) to ``q_b`` inclusive is free
        (False, without checking, once :attr:`budget` checks were spent)."""
        if self.n_checks >= self.budget:
            return False
        return self.first_collision(q_a, q_b) is None

    def first_collision(self, q_a: np.ndarray, q_b: np.ndarray) -> float | None:
        """Fraction of the way from ``q_a`` to ``q_b`` of a colliding state, or None.

        The ``n`` states ``q_a + (k/n)(q_b - q_a)``, k = 1..n, are checked in groups of
        :attr:`GROUP` consecutive ones, the groups in bisection order.
        """
        if np.any(q_b < self.lower) or np.any(q_b > self.upper):  # lines are convex: ends suffice
            return 1.0
        n = segment_steps(self.levers, q_a, q_b, self.resolution)
        dq = q_b - q_a
        size = self.GROUP
        n_groups = -(-n // size)
        step_sweep = (self.levers @ np.abs(dq)) / n  # (n_robot,) [m] per step
        culled = self.culled
        free = culled.free
        for g in _bisection_order(n_groups):
            k0, k1 = g * size + 1, min(n, (g + 1) * size)
            mid = 0.5 * (k0 + k1)
            culled.window(q_a + dq * (mid / n), step_sweep * (0.5 * (k1 - k0)))
            ks = np.arange(k0, k1 + 1)
            states = q_a + np.outer(ks / n, dq)
            for k, q in zip(ks, states):
                self.n_checks += 1
                if not free(q):
                    return int(k) / n
        return None

    def first_collision_among(self, qs: np.ndarray) -> int | None:
        """Index of the first colliding configuration of ``qs`` ``(K, nq)``, or None."""
        size = self.GROUP
        culled = self.culled
        for g0 in range(0, len(qs), size):
            group = qs[g0: g0 + size]
            ref = group[len(group) // 2]
            culled.window(ref, culled.sweep_between(ref, group))
            for k, q in enumerate(group):
                self.n_checks += 1
                if not culled.free(q):
                    return g0 + k
        return None


def first_collision_on_segment(robot, q_a, q_b, obstacles=(), resolution: float = 0.01) -> float | None:
    """Where the straight joint-space line ``q_a`` → ``q_b`` first hits something.

    Returns the fraction in (0, 1] of a colliding (or out-of-limits) state found at the
    resolution of the module docstring, or None when the whole line is free. ``q_a``
    itself is not checked.
    """
    q_a = _as_configuration(robot, q_a, "q_a")
    q_b = _as_configuration(robot, q_b, "q_b")
    return _EdgeValidator(robot, obstacles, resolution).first_collision(q_a, q_b)


# ================================================================================ planning
class PlanStatus(enum.Enum):
    """Outcome of :func:`plan`."""

    SUCCESS = "success"
    """A collision-free path from start to goal."""
    START_INVALID = "start_invalid"
    """The start is outside the position limits or in collision."""
    GOAL_INVALID = "goal_invalid"
    """The goal is outside the position limits or in collision."""
    NO_PATH = "no_path"
    """The planner found no exact solution within the time limit."""


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A joint-space path, or why there is none."""

    status: PlanStatus
    """What happened; branch on it (or on :attr:`ok`)."""
    path: np.ndarray
    """``(M, nq)`` [rad] waypoints, ``path[0] == q_start`` and ``path[-1] == q_goal`` exactly,
    consecutive waypoints joined by checked straight segments; ``(0, nq)`` on failure."""
    plan_s: float
    """Time [s] spent finding a path (the direct-line check included)."""
    simplify_s: float
    """Time [s] spent shortcutting it."""
    message: str = ""
    """One line for a person: what collided, which planner ran, how many waypoints."""
    planner: str = ""
    """``direct`` when the straight line was free, else the OMPL planner's name."""
    collision_checks: int = 0
    """States collision-checked in all."""

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.SUCCESS


class _OmplMotionValidator:
    """Factory of an OMPL ``MotionValidator`` subclass bound to an :class:`_EdgeValidator`."""

    _cls = None

    @classmethod
    def make(cls, si, edge: _EdgeValidator, nq: int):
        if cls._cls is None:
            from ompl import base as ob

            class MotionValidator(ob.MotionValidator):
                def __init__(self, si, edge, nq):
                    super().__init__(si)
                    self._edge = edge
                    self._nq = nq

                def checkMotion(self, s1, s2, *_):  # noqa: N802 (OMPL's name)
                    n = self._nq
                    return self._edge.segment_free(np.array([s1[i] for i in range(n)]),
                                                   np.array([s2[i] for i in range(n)]))

            cls._cls = MotionValidator
        return cls._cls(si, edge, nq)


def _seed_ompl(seed: int) -> None:
    """Re-seed OMPL's seed generator: every RNG created afterwards (samplers, planner,
    simplifier) is then a deterministic function of ``seed``. OMPL logs an error when this
    happens after its first RNG was made; that message is expected here and silenced."""
    from ompl import util as ou

    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed))
    finally:
        ou.setLogLevel(level)


def _ompl():
    """OMPL's base and geometric modules, its console output limited to warnings (its
    progress messages go to this module's debug log instead of stdout)."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    if not log.isEnabledFor(logging.DEBUG) and int(ou.getLogLevel().value) < int(ou.LOG_WARN.value):
        ou.setLogLevel(ou.LOG_WARN)
    return ob, og


def _make_planner(og, si, settings: MotionSettings):
    name = settings.planner
    if name == "rrt_connect":
        planner = og.RRTConnect(si)
    elif name == "rrt":
        planner = og.RRT(si)
    elif name == "rrt_star":
        planner = og.RRTstar(si)
    elif name == "bit_star":
        planner = og.BITstar(si)
    elif name == "prm":
        planner = og.PRM(si)
    else:  # MotionSettings' Literal type refuses other names when loading from YAML
        raise ConfigError(settings.source or "<motion settings>", "planner",
                          f"unknown planner '{name}'; known: {', '.join(PLANNERS)}")
    if settings.range > 0 and hasattr(planner, "setRange"):
        planner.setRange(settings.range)
    return planner


def plan(robot, q_start, q_goal, obstacles=(), settings: MotionSettings | None = None,
         rng: np.random.Generator | None = None) -> PlanResult:
    """A collision-free joint-space path from ``q_start`` to ``q_goal`` [rad].

    The robot's self- and environment collision checks (``obstacles``: a tuple of
    :class:`~arm_nbv.geometry.Box` / :class:`~arm_nbv.geometry.Mesh`) decide validity; the
    position limits bound the space. Order: the start and goal are checked (typed failures
    :attr:`PlanStatus.START_INVALID` / :attr:`PlanStatus.GOAL_INVALID`), then the straight
    line (``settings.try_direct``), then the OMPL planner within ``settings.time_limit``
    (:attr:`PlanStatus.NO_PATH` if it finds no exact solution), then shortcutting.

    Args:
        rng: Seeds OMPL's random choices (one draw, only when OMPL runs);
            ``np.random.default_rng(settings.seed)`` when None. With ``rrt_connect`` and
            ``rrt``, which stop at their first solution, a seed gives the same path on any
            machine; the anytime planners (``rrt_star``, ``bit_star``, ``prm``) return what
            they reached when the time limit ran out.
    """
    settings = settings or load_motion_settings()
    q_start = _as_configuration(robot, q_start, "q_start")
    q_goal = _as_configuration(robot, q_goal, "q_goal")
    rng = rng if rng is not None else np.random.default_rng(settings.seed)
    empty = np.zeros((0, robot.nq))
    t0 = time.perf_counter()
    edge = _EdgeValidator(robot, obstacles, settings.collision_resolution)

    for status, name, q in ((PlanStatus.START_INVALID, "start", q_start), (PlanStatus.GOAL_INVALID, "goal", q_goal)):
        why = _limit_violation(robot, q)
        if not why and not edge.state_free(q):
            hit = edge.report(q)
            pair = " and ".join(hit.pair) if hit.pair else "two bodies"
            why = f"{hit.kind} collision: {pair} touch"
        if why:
            return PlanResult(status, empty, time.perf_counter() - t0, 0.0, f"{name} is invalid: {why}",
                              "", edge.n_checks)

    if np.array_equal(q_start, q_goal):
        return PlanResult(PlanStatus.SUCCESS, np.stack([q_start, q_goal]), time.perf_counter() - t0, 0.0,
                          "start equals goal", "direct", edge.n_checks)
    if settings.try_direct:
        hit_at = edge.first_collision(q_start, q_goal)
        if hit_at is None:
            return PlanResult(PlanStatus.SUCCESS, np.stack([q_start, q_goal]), time.perf_counter() - t0, 0.0,
                              "the straight joint-space line is free", "direct", edge.n_checks)
        log.debug("straight line collides at %.0f%% of the way; planning with %s", 100 * hit_at, settings.planner)

    ob, og = _ompl()
    n = robot.nq
    _seed_ompl(int(rng.integers(1, 2**31 - 1)))
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(robot.lower[i]))
        bounds.setHigh(i, float(robot.upper[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    is_free = edge.state_free
    si.setStateValidityChecker(lambda s: is_free(np.array([s[i] for i in range(n)])))
    validator = _OmplMotionValidator.make(si, edge, n)
    si.setMotionValidator(validator)
    si.setup()
    start, goal = si.allocState(), si.allocState()
    for i in range(n):
        start[i] = float(q_start[i])
        goal[i] = float(q_goal[i])
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(start, goal)
    planner = _make_planner(og, si, settings)
    planner.setProblemDefinition(pdef)
    planner.setup()
    planner.solve(float(settings.time_limit))
    plan_s = time.perf_counter() - t0
    if not pdef.hasExactSolution():
        return PlanResult(PlanStatus.NO_PATH, empty, plan_s, 0.0,
                          f"{settings.planner} found no collision-free path in {settings.time_limit:g} s",
                          settings.planner, edge.n_checks)
    path = pdef.getSolutionPath()
    n_raw = path.getStateCount()

    t1 = time.perf_counter()
    waypoints = _simplify(og, si, path, edge, n, settings.shortcut_rounds, settings.shortcut_checks,
                          _limits(robot, settings), settings.blend)
    waypoints[0], waypoints[-1] = q_start, q_goal
    simplify_s = time.perf_counter() - t1
    return PlanResult(PlanStatus.SUCCESS, waypoints, plan_s, simplify_s,
                      f"{settings.planner}: {n_raw} states, {len(waypoints)} after shortcutting",
                      settings.planner, edge.n_checks)


def _path_array(path, n: int) -> np.ndarray:
    return np.array([[path.getState(k)[i] for i in range(n)] for k in range(path.getStateCount())])


def _greedy_shortcut(q: np.ndarray, edge: _EdgeValidator) -> np.ndarray:
    """From each kept waypoint, jump to the farthest later one the straight line reaches."""
    keep = [0]
    i = 0
    while i < len(q) - 1:
        j = len(q) - 1
        while j > i + 1 and not edge.segment_free(q[i], q[j]):
            j -= 1
        keep.append(j)
        i = j
    return q[keep]


def _to_ompl_path(og, si, q: np.ndarray, n: int):
    path = og.PathGeometric(si)
    for row in q:
        s = si.allocState()
        for i in range(n):
            s[i] = float(row[i])
        path.append(s)
    return path


def _simplify(og, si, path, edge: _EdgeValidator, n: int, rounds: int, checks: int, limits,
              blend: bool) -> np.ndarray:
    """Shortcut ``path`` into few waypoints.

    Greedy vertex shortcuts first (deterministic; removes most waypoints of an RRT path),
    then OMPL's rope shortcutting (deterministic: pulls the path taut through segment
    interiors) and ``rounds`` rounds of its partial shortcuts (seeded), then vertex
    shortcuts again, all within ``checks`` collision checks. The shortcut path is kept if it is faster to traverse, blending or
    stopping at the waypoints as :func:`time_parametrize` will (Ruckig): the measure that
    matters here, rather than joint-space length.
    """
    q = _greedy_shortcut(_path_array(path, n), edge)
    if len(q) > 2:
        edge.budget = edge.n_checks + checks
        candidate = _to_ompl_path(og, si, q, n)
        simplifier = og.PathSimplifier(si)
        simplifier.ropeShortcutPath(candidate)
        for _ in range(rounds):
            simplifier.partialShortcutPath(candidate, 4, 4)
        shorter = _greedy_shortcut(_path_array(candidate, n), edge)
        edge.budget = math.inf
        if _estimated_duration(shorter, limits, blend) < _estimated_duration(q, limits, blend):
            q = shorter
    keep = [0] + [k for k in range(1, len(q)) if np.any(q[k] != q[k - 1])]
    return np.array(q[keep], float)


def _estimated_duration(q: np.ndarray, limits, blend: bool) -> float:
    """[s] to traverse waypoints ``q`` as :func:`time_parametrize` would before its
    collision re-check (blending through the waypoints, or stopping at each)."""
    v = _blend_velocities(q, *limits) if blend else np.zeros_like(q)
    return sum(_segment_duration(q[k], v[k], q[k + 1], v[k + 1], *limits) for k in range(len(q) - 1))


# ================================================================================= timing
@dataclass(frozen=True)
class _Segment:
    """One Ruckig problem's solution: per joint, pieces (start time from the segment start
    [s], position [rad], velocity [rad/s], acceleration [rad/s²], jerk [rad/s³])."""

    duration: float
    pieces: tuple[np.ndarray, ...]  # per joint (P, 5)
    straight: bool


class Trajectory:
    """A jerk-limited joint trajectory: piecewise cubic in time, per joint.

    Built by :func:`time_parametrize`; evaluated by :meth:`sample` (any time [s]; before 0
    and after :attr:`duration` it holds the end states, at rest) and
    :meth:`sample_uniform`. :meth:`save` / :meth:`load` round-trip it exactly.

    Attributes:
        duration: [s].
        waypoints: ``(M, nq)`` [rad] the path it passes through, in order.
        waypoint_times: ``(M,)`` [s] when it passes through each waypoint.
        waypoint_velocities: ``(M,)`` × nq [rad/s] the velocity there (0 at both ends).
        velocity_limits, acceleration_limits, jerk_limits: ``(nq,)`` the limits it was
            timed with (the robot's, times the speed scales).
        joint_names: the robot's joint names.
    """

    def __init__(self, starts, coefficients, duration: float, waypoints, waypoint_times, waypoint_velocities,
                 velocity_limits, acceleration_limits, jerk_limits, joint_names=()):
        self._starts = tuple(np.asarray(s, float) for s in starts)  # per joint (P,) [s]
        self._coefficients = tuple(np.asarray(c, float) for c in coefficients)  # per joint (P, 4)
        self.duration = float(duration)
        self.waypoints = np.asarray(waypoints, float)
        self.waypoint_times = np.asarray(waypoint_times, float)
        self.waypoint_velocities = np.asarray(waypoint_velocities, float)
        self.velocity_limits = np.asarray(velocity_limits, float)
        self.acceleration_limits = np.asarray(acceleration_limits, float)
        self.jerk_limits = np.asarray(jerk_limits, float)
        self.joint_names = tuple(joint_names)
        self.nq = len(self._starts)
        for s, c in zip(self._starts, self._coefficients):
            if s.ndim != 1 or c.shape != (len(s), 4) or len(s) == 0 or s[0] != 0.0 or np.any(np.diff(s) < 0):
                raise MotionInputError("trajectory pieces are malformed: per joint, start times must begin at 0 "
                                       "and increase, with one (p, v, a, j) row each")

    # ------------------------------------------------------------------ evaluation
    @property
    def q_start(self) -> np.ndarray:
        """Configuration at t = 0 [rad]."""
        return self.sample(0.0)[0]

    @property
    def q_end(self) -> np.ndarray:
        """Configuration at t = duration [rad]."""
        return self.sample(self.duration)[0]

    def sample(self, t):
        """``(q, qd, qdd)`` at time(s) ``t`` [s]: each ``(nq,)`` for a scalar ``t``, else
        ``(K, nq)`` for ``t`` of shape ``(K,)``. Times are clamped to [0, duration]."""
        scalar = np.ndim(t) == 0
        tt = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, self.duration)
        q = np.empty((len(tt), self.nq))
        qd = np.empty_like(q)
        qdd = np.empty_like(q)
        for i, (starts, coef) in enumerate(zip(self._starts, self._coefficients)):
            idx = np.searchsorted(starts, tt, side="right") - 1
            tau = tt - starts[idx]
            c = coef[idx]
            p, v, a, j = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
            q[:, i] = p + tau * (v + tau * (a / 2.0 + tau * j / 6.0))
            qd[:, i] = v + tau * (a + tau * j / 2.0)
            qdd[:, i] = a + tau * j
        if scalar:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def jerk(self, t) -> np.ndarray:
        """Jerk [rad/s³] at time(s) ``t`` (piecewise constant; 0 outside [0, duration))."""
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, float))
        out = np.zeros((len(tt), self.nq))
        inside = (tt >= 0) & (tt < self.duration)
        for i, (starts, coef) in enumerate(zip(self._starts, self._coefficients)):
            idx = np.searchsorted(starts, tt[inside], side="right") - 1
            out[inside, i] = coef[idx, 3]
        return out[0] if scalar else out

    def sample_uniform(self, dt: float):
        """Samples every ``dt`` [s] from 0 until the first time ≥ :attr:`duration`.

        Returns ``(t (K,), q (K, nq), qd (K, nq), qdd (K, nq))`` with ``t[k] = k·dt``; the
        last sample is the end configuration at rest.
        """
        if not dt > 0:
            raise MotionInputError(f"dt must be positive [s], got {dt}")
        k = int(math.ceil(self.duration / dt - 1e-9))
        t = np.arange(k + 1) * dt
        return (t, *self.sample(t))

    def peak_ratios(self) -> dict[str, float]:
        """Largest |velocity|, |acceleration| and |jerk| over the pieces, as fractions of the
        limits it was timed with (exact: extrema of the cubic pieces)."""
        ratios = {"velocity": 0.0, "acceleration": 0.0, "jerk": 0.0}
        for i, (starts, coef) in enumerate(zip(self._starts, self._coefficients)):
            ends = np.append(starts[1:], self.duration)
            dur = np.maximum(ends - starts, 0.0)
            v, a, j = coef[:, 1], coef[:, 2], coef[:, 3]
            a_end = a + j * dur
            v_end = v + a * dur + j * dur**2 / 2
            vpeak = np.maximum(np.abs(v), np.abs(v_end))
            with np.errstate(divide="ignore", invalid="ignore"):
                tstar = np.where(j != 0, -a / j, -1.0)
            inner = (tstar > 0) & (tstar < dur)
            v_in = v + a * tstar + j * tstar**2 / 2
            vpeak = np.where(inner, np.maximum(vpeak, np.abs(v_in)), vpeak)
            ratios["velocity"] = max(ratios["velocity"], float(vpeak.max()) / self.velocity_limits[i])
            apeak = np.maximum(np.abs(a), np.abs(a_end))
            ratios["acceleration"] = max(ratios["acceleration"], float(apeak.max()) / self.acceleration_limits[i])
            ratios["jerk"] = max(ratios["jerk"], float(np.abs(j).max()) / self.jerk_limits[i])
        return ratios

    # ------------------------------------------------------------------ storage
    def save(self, path: str | os.PathLike) -> Path:
        """Write the trajectory to ``path`` (``.npz``): the pieces themselves, so that
        :meth:`load` reproduces every sample exactly. Returns the path written."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
        joint = np.concatenate([np.full(len(s), i) for i, s in enumerate(self._starts)])
        np.savez(path,
                 format=np.array("arm-nbv trajectory 1"),
                 piece_joint=joint.astype(np.int64),
                 piece_start=np.concatenate(self._starts),
                 piece_coefficients=np.concatenate(self._coefficients),
                 duration=np.float64(self.duration),
                 waypoints=self.waypoints,
                 waypoint_times=self.waypoint_times,
                 waypoint_velocities=self.waypoint_velocities,
                 velocity_limits=self.velocity_limits,
                 acceleration_limits=self.acceleration_limits,
                 jerk_limits=self.jerk_limits,
                 joint_names=np.array(self.joint_names, dtype=str))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Trajectory":
        """Read a trajectory written by :meth:`save`."""
        from .errors import AssetError

        path = Path(path)
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise AssetError(str(path), f"not a trajectory file written by Trajectory.save ({exc})") from None
        with data:
            if "format" not in data or str(data["format"]) != "arm-nbv trajectory 1":
                raise AssetError(str(path), "not a trajectory file written by Trajectory.save (no format tag)")
            joint = data["piece_joint"]
            nq = len(data["velocity_limits"])
            starts = [data["piece_start"][joint == i] for i in range(nq)]
            coefs = [data["piece_coefficients"][joint == i] for i in range(nq)]
            return cls(starts, coefs, float(data["duration"]), data["waypoints"], data["waypoint_times"],
                       data["waypoint_velocities"], data["velocity_limits"], data["acceleration_limits"],
                       data["jerk_limits"], tuple(str(n) for n in data["joint_names"]))

    def __repr__(self) -> str:
        return f"Trajectory({self.duration:.3f} s, {len(self.waypoints)} waypoints, nq={self.nq})"


_RUCKIG: dict[int, tuple] = {}


def _ruckig(n: int):
    if n not in _RUCKIG:
        from ruckig import InputParameter, Ruckig, Trajectory as RuckigTrajectory

        _RUCKIG[n] = (Ruckig(n), InputParameter(n), RuckigTrajectory(n))
    return _RUCKIG[n]


def _solve(q0, v0, q1, v1, vmax, amax, jmax):
    """Ruckig's time-optimal jerk-limited motion (q0, v0, 0) → (q1, v1, 0): its trajectory
    (reused buffer, valid until the next call) and whether both ends are at rest, or None.

    Phase synchronization when both ends are at rest (the motion stays on the straight
    line), Time synchronization otherwise.
    """
    from ruckig import Result, Synchronization

    n = len(q0)
    otg, inp, traj = _ruckig(n)
    inp.current_position = list(map(float, q0))
    inp.current_velocity = list(map(float, v0))
    inp.current_acceleration = [0.0] * n
    inp.target_position = list(map(float, q1))
    inp.target_velocity = list(map(float, v1))
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = list(map(float, vmax))
    inp.max_acceleration = list(map(float, amax))
    inp.max_jerk = list(map(float, jmax))
    at_rest = not np.any(v0) and not np.any(v1)
    inp.synchronization = Synchronization.Phase if at_rest else Synchronization.Time
    result = otg.calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        log.debug("Ruckig failed (%s) for a segment", result)
        return None
    return traj, at_rest


def _ruckig_segment(q0, v0, q1, v1, vmax, amax, jmax) -> _Segment | None:
    """The pieces of :func:`_solve`'s motion, or None if Ruckig fails."""
    solved = _solve(q0, v0, q1, v1, vmax, amax, jmax)
    if solved is None:
        return None
    traj, at_rest = solved
    duration = float(traj.duration)
    pieces = []
    for profile in traj.profiles[0]:
        if profile.brake.duration > 0 or profile.accel.duration > 0:
            return None  # boundary states are within limits: never expected; fall back to rest
        rows = []
        cursor = 0.0
        for k in range(7):
            dt = profile.t[k]
            if dt > 0:
                rows.append((cursor, profile.p[k], profile.v[k], profile.a[k], profile.j[k]))
                cursor += dt
        if not rows or cursor < duration - 1e-12:  # Ruckig continues with constant acceleration
            rows.append((cursor, profile.pf, profile.vf, profile.af, 0.0))
        pieces.append(np.array(rows, float))
    return _Segment(duration, tuple(pieces), at_rest)


def _stop_velocity(distance: np.ndarray, amax: np.ndarray, jmax: np.ndarray) -> np.ndarray:
    """Largest speed [rad/s] from which a jerk-limited stop (starting at zero acceleration)
    travels at most ``distance`` [rad]: d = v·sqrt(v/j) below v = a²/j, else
    d = v²/(2a) + v·a/(2j)."""
    short = distance <= amax**3 / jmax**2
    v_short = np.cbrt(distance**2 * jmax)
    v_long = -amax**2 / (2 * jmax) + np.sqrt(amax**4 / (4 * jmax**2) + 2 * amax * distance)
    return np.where(short, v_short, v_long)


def _segment_duration(q0, v0, q1, v1, vmax, amax, jmax) -> float:
    """Duration [s] of :func:`_solve`'s motion (inf when Ruckig fails)."""
    solved = _solve(q0, v0, q1, v1, vmax, amax, jmax)
    return math.inf if solved is None else float(solved[0].duration)


BLEND_FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)
"""Fractions of the largest admissible pass-through velocity tried at each waypoint."""


def _blend_candidates(w: np.ndarray, k: int, vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray) -> np.ndarray:
    """The largest admissible pass-through velocity ``(nq,)`` [rad/s] at interior waypoint ``k``.

    Direction: the bisector of the unit directions of the two adjacent segments; a joint
    that turns back there (or rests on one side) gets 0. Magnitude: scaled up until some
    joint reaches its cap, each joint clipped to its cap = min(velocity limit, the speed
    from which it can still stop, jerk-limited, within either adjacent segment's travel).
    """
    d_in, d_out = w[k] - w[k - 1], w[k + 1] - w[k]
    b = d_in / np.linalg.norm(d_in) + d_out / np.linalg.norm(d_out)
    b = np.where(d_in * d_out > 0, b, 0.0)
    moving = np.abs(b) > 1e-12
    if not np.any(moving):
        return np.zeros_like(b)
    cap = np.minimum(vmax, _stop_velocity(np.minimum(np.abs(d_in), np.abs(d_out)), amax, jmax))
    scale = float(np.max(cap[moving] / np.abs(b[moving])))
    return np.clip(scale * b, -cap, cap)


def _blend_velocities(w: np.ndarray, vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray,
                      sweeps: int = 2) -> np.ndarray:
    """Pass-through velocities ``(M, nq)`` [rad/s] at the waypoints (0 at both ends).

    Starting from rest at every waypoint (stop-and-go), each interior waypoint in turn
    takes the fraction (:data:`BLEND_FRACTIONS`) of its largest admissible velocity that
    minimises the duration of its two adjacent Ruckig segments, the neighbours fixed;
    ``sweeps`` passes. The total duration never increases along the way, so the result is
    at least as fast as stopping at every waypoint.
    """
    m = len(w)
    out = np.zeros_like(w)
    if m < 3:
        return out
    full = [None] + [_blend_candidates(w, k, vmax, amax, jmax) for k in range(1, m - 1)] + [None]
    for _ in range(sweeps):
        changed = False
        for k in range(1, m - 1):
            if not np.any(full[k]):
                continue
            best, best_v = math.inf, out[k]
            for f in BLEND_FRACTIONS:
                v = full[k] * f
                d = (_segment_duration(w[k - 1], out[k - 1], w[k], v, vmax, amax, jmax)
                     + _segment_duration(w[k], v, w[k + 1], out[k + 1], vmax, amax, jmax))
                if d < best - 1e-9:
                    best, best_v = d, v
            if not np.array_equal(best_v, out[k]):
                out[k] = best_v
                changed = True
        if not changed:
            break
    return out


def _as_path(path, robot) -> np.ndarray:
    if isinstance(path, PlanResult):
        if not path.ok:
            raise MotionInputError(f"cannot time a failed plan ({path.status.value}: {path.message})")
        path = path.path
    try:
        w = np.asarray(path, float)
    except (TypeError, ValueError):
        raise MotionInputError(f"a path must be an (M, {robot.nq}) array of waypoints [rad]") from None
    if w.ndim != 2 or w.shape[1] != robot.nq or len(w) < 1:
        raise MotionInputError(f"a path must be an (M, {robot.nq}) array of waypoints [rad], got shape {w.shape}")
    if not np.all(np.isfinite(w)):
        raise MotionInputError("a path must be finite")
    keep = [0] + [k for k in range(1, len(w)) if np.max(np.abs(w[k] - w[k - 1])) > 1e-12]
    if keep[-1] != len(w) - 1:  # the last waypoint (the goal) is kept exactly
        keep[-1] = len(w) - 1
    return w[keep]


def _limits(robot, settings: MotionSettings):
    return (robot.velocity_limits * settings.velocity_scale,
            robot.acceleration_limits * settings.acceleration_scale,
            robot.jerk_limits * settings.jerk_scale)


def _assemble(w, v, segments, limits, joint_names) -> Trajectory:
    nq = w.shape[1]
    offsets = np.concatenate([[0.0], np.cumsum([s.duration for s in segments])])
    starts, coefs = [], []
    for i in range(nq):
        rows = [np.column_stack([seg.pieces[i][:, 0] + off, seg.pieces[i][:, 1:]])
                for seg, off in zip(segments, offsets)]
        rows.append(np.array([[offsets[-1], w[-1, i], 0.0, 0.0, 0.0]]))  # hold the goal exactly
        table = np.concatenate(rows)
        starts.append(table[:, 0])
        coefs.append(table[:, 1:])
    return Trajectory(starts, coefs, offsets[-1], w, offsets, v, *limits, joint_names=joint_names)


def time_parametrize(path, robot, settings: MotionSettings | None = None, obstacles=()) -> Trajectory:
    """Time ``path`` (a :class:`PlanResult` or an ``(M, nq)`` array [rad]) with Ruckig.

    Velocity, acceleration and jerk stay within the robot's limits times the speed scales
    of ``settings``; the trajectory starts and ends at rest, passes through every waypoint
    (blending through interior ones, see the module docstring), and every blended segment
    is re-checked densely against ``obstacles`` and the position limits before the
    trajectory is returned (a colliding blend falls back to stopping at its waypoints).
    """
    settings = settings or load_motion_settings()
    w = _as_path(path, robot)
    limits = _limits(robot, settings)
    vmax, amax, jmax = limits
    nq = robot.nq
    if len(w) == 1:
        w = np.stack([w[0], w[0]])
        hold = tuple(np.array([[0.0, w[0, i], 0.0, 0.0, 0.0]]) for i in range(nq))
        return _assemble(w, np.zeros_like(w), [_Segment(0.0, hold, True)], limits, robot.joint_names)

    v_full = _blend_velocities(w, vmax, amax, jmax) if settings.blend else np.zeros_like(w)
    level = np.zeros(len(w), int)
    v = v_full.copy()
    segments: list[_Segment | None] = [None] * (len(w) - 1)
    dirty = set(range(len(w) - 1))
    edge = None
    n_seg = len(w) - 1
    for _ in range(len(w) * (settings.blend_attempts + 2) + 2):
        recomputed = set()
        while dirty:
            k = min(dirty)
            dirty.discard(k)
            seg = _ruckig_segment(w[k], v[k], w[k + 1], v[k + 1], vmax, amax, jmax)
            if seg is None:
                if not np.any(v[k]) and not np.any(v[k + 1]):
                    raise MotionInputError(f"Ruckig found no rest-to-rest motion from waypoint {k} to {k + 1} "
                                           f"(limits {list(vmax)}, {list(amax)}, {list(jmax)})")
                for end in (k, k + 1):  # Ruckig refused the blend: stop there
                    if np.any(v[end]):
                        v[end] = 0.0
                        level[end] = settings.blend_attempts + 1
                        dirty |= {i for i in (end - 1, end) if 0 <= i < n_seg}
                continue
            segments[k] = seg
            recomputed.add(k)
        trajectory = _assemble(w, v, segments, limits, robot.joint_names)
        bent = [k for k in sorted(recomputed) if not (segments[k].straight and _is_straight(trajectory, k))]
        if not bent:
            return trajectory
        if edge is None:
            edge = _EdgeValidator(robot, obstacles, settings.collision_resolution)
        for k in bent:
            t_a, t_b = trajectory.waypoint_times[k], trajectory.waypoint_times[k + 1]
            failure = _first_invalid_sample(trajectory, edge, t_a, t_b, amax)
            if failure is None:
                continue
            log.debug("blend of segment %d: %s at t=%.3f s; slowing it", k, failure[1], failure[0])
            for end in (k, k + 1):
                if 0 < end < n_seg and np.any(v[end]):
                    level[end] += 1
                    v[end] = 0.0 if level[end] > settings.blend_attempts else v_full[end] * 0.5 ** level[end]
                    dirty |= {end - 1, end}
        if not dirty:
            return trajectory
    # Unreachable by the counting above (each round lowers a level); stop everywhere to be safe.
    zero = np.zeros_like(w)
    segments = [_ruckig_segment(w[k], zero[k], w[k + 1], zero[k + 1], vmax, amax, jmax) for k in range(n_seg)]
    return _assemble(w, zero, segments, limits, robot.joint_names)


def _is_straight(trajectory: Trajectory, k: int, samples: int = 33) -> bool:
    """Whether segment ``k`` stays on the straight line between its waypoints."""
    w0, w1 = trajectory.waypoints[k], trajectory.waypoints[k + 1]
    t = np.linspace(trajectory.waypoint_times[k], trajectory.waypoint_times[k + 1], samples)
    q = trajectory.sample(t)[0]
    d = w1 - w0
    lam = (q - w0) @ d / (d @ d)
    off = q - w0 - np.outer(lam, d)
    return bool(np.all(lam > -1e-9) and np.all(lam < 1 + 1e-9) and np.max(np.abs(off)) < 1e-9)


def _sweep_times(trajectory: Trajectory, t_a: float, t_b: float, dt: float, amax: np.ndarray,
                 radii: np.ndarray, resolution: float) -> np.ndarray:
    """Times in [t_a, t_b] at the rate ``1/dt`` and finer, such that no point of the arm
    moves more than ``resolution`` [m] between consecutive ones.

    Between samples k and k+1, joint i's speed is bounded by (|qd_k| + |qd_k+1| + a_i·h)/2
    (acceleration ≤ a_i: the speed can only grow linearly from either end), so its travel
    by h times that; the interval is split into enough equal parts for Σ_i r_i · travel_i.
    """
    n = max(1, int(math.ceil((t_b - t_a) / dt - 1e-9)))
    t = np.append(t_a + np.arange(n) * dt, t_b)  # the rate's own instants, then the end
    qd = trajectory.sample(t)[1]
    h = np.diff(t)
    speed = (np.abs(qd[:-1]) + np.abs(qd[1:]) + amax * h[:, None]) / 2.0
    sweep = (speed * h[:, None]) @ radii
    parts = np.maximum(1, np.ceil(sweep / resolution - 1e-12).astype(int))
    first = np.cumsum(parts) - parts  # index of each interval's first sub-sample
    j = np.arange(int(parts.sum())) - np.repeat(first, parts) + 1  # 1..parts[k] within interval k
    sub = np.repeat(t[:-1], parts) + np.repeat(h / parts, parts) * j
    sub[np.cumsum(parts) - 1] = t[1:]  # interval ends exactly on the rate's samples
    return np.concatenate([t[:1], sub])


def _first_invalid_sample(trajectory: Trajectory, edge: _EdgeValidator, t_a: float, t_b: float,
                          amax: np.ndarray, dt: float = SIM_DT):
    """``(time, reason)`` of the first sample in [t_a, t_b] out of limits or colliding, or None."""
    times = _sweep_times(trajectory, t_a, t_b, dt, amax, edge.radii, edge.resolution)
    q = trajectory.sample(times)[0]
    out = np.any(q < edge.lower, axis=1) | np.any(q > edge.upper, axis=1)
    if np.any(out):
        first_out = int(np.argmax(out))
    else:
        first_out = len(times)
    hit = edge.first_collision_among(q[:first_out])
    if hit is not None:
        return times[hit], "collision"
    if first_out < len(times):
        return times[first_out], "position"
    return None


# ================================================================================== checks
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
        raise MotionInputError(f"check needs a motion.Trajectory, got {type(trajectory).__name__}")
    if trajectory.nq != robot.nq:
        raise MotionInputError(f"trajectory has {trajectory.nq} joints, {robot!r} has {robot.nq}")
    if not dt > 0:
        raise MotionInputError(f"dt must be positive [s], got {dt}")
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
