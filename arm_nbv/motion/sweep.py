"""Swept collision checks: how finely a joint-space motion must be checked, and the
checker that does it.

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
(:class:`~arm_nbv.motion.planning._OmplMotionValidator`); timed (curved) trajectories use
it between samples with a velocity bound (:func:`_sweep_times`).

The same levers make the checks cheap: a group of consecutive states is checked with
only the collision pairs whose bounding boxes, inflated by how far each geometry can
move within the group, overlap; the other pairs are provably apart at every state of
the group, so the verdicts equal the robot's full check (:class:`_CulledChecker`).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ..robot import CollisionChecker
from ..validation import check_q
from .settings import MotionInputError

if TYPE_CHECKING:
    from .trajectory import Trajectory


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
        raise MotionInputError("robot", f"{robot!r} has joints with nq != nv (continuous or free joints); "
                               "joint-space planning supports revolute and prismatic joints only")
    for j in range(1, model.njoints):
        if model.joints[j].nq not in (0, 1):
            raise MotionInputError("robot", f"joint '{model.names[j]}' has {model.joints[j].nq} coordinates; "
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
        return not pin.computeCollisions(self.model, self.data, self.gm, self.gd, q, True)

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
        # Culling one state costs about as much as narrow-phase checking 60 far-apart pairs
        # (docs/motion.md); below that, single states are checked in full.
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
    q_a = check_q("q_a", q_a, robot, MotionInputError)
    q_b = check_q("q_b", q_b, robot, MotionInputError)
    return _EdgeValidator(robot, obstacles, resolution).first_collision(q_a, q_b)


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
