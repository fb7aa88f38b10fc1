"""Damped-least-squares IK of the camera frame, batched, and :func:`solve_ik` for one pose.

The IK
------
Damped least squares on the SE(3) error of the camera frame: with the position error
``e_p = p* − p`` [m] and the orientation error ``e_o = log(R* Rᵀ)`` [rad] (world axes), and
the camera Jacobian ``J`` (6 × nq, world-aligned, :meth:`Robot.camera_jacobian`), one step is

    Δq = Jᵀ (J Jᵀ + λ² I)⁻¹ e,       e = (e_p, e_o),

scaled down so that no joint moves more than ``max_step`` [rad], then projected onto the
position limits (revolute joints first wrapped by ±2π where that brings them inside).
Iterations stop when ``|e_p| < position_tolerance · refine`` and ``|e_o| <
orientation_tolerance · refine`` (a margin below the 1 mm / 1 mrad acceptance test).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.spatial.transform import Rotation

from ..robot import CollisionChecker, Robot
from ..validation import check_pose_array, check_q
from .kinematics import BatchKinematics, _kinematics


class Reason(enum.Enum):
    """Why a candidate view is (not) reachable."""

    REACHABLE = "reachable"
    """An IK solution within tolerance, within the limits and collision-free."""
    NO_IK = "no_ik"
    """No configuration found that puts the camera at the pose, limits ignored or not."""
    JOINT_LIMITS = "joint_limits"
    """The pose is reached only by configurations outside the position limits."""
    SELF_COLLISION = "self_collision"
    """Every solution found makes the arm (or its camera) touch itself."""
    ENVIRONMENT_COLLISION = "environment_collision"
    """Every solution found touches an obstacle (table, object), none only itself."""


@dataclass(frozen=True)
class ReachOptions:
    """Settings of the IK and of the reachability filter."""

    n_rolls: int = 8
    """Rolls about the optical axis tried per view: ``2π k / n_rolls``, ``k = 0..n_rolls-1``."""
    first_pass_rolls: int = 8
    """Rolls solved in the first pass: those closest to the camera's current orientation;
    the others are tried in the second pass for candidates still without a solution."""
    n_random_seeds: int = 8
    """Random starting configurations per candidate when ``q_now`` gives no free solution."""
    n_extra_seeds: int = 24
    """Random starts per candidate in the third pass, for candidates nearly reached (their
    solutions collide, or lie outside the limits); out-of-reach ones do not get them."""
    n_neighbour_seeds: int = 4
    """Starts per unresolved candidate taken from the solutions of its nearest reachable
    neighbours (second pass)."""
    single_target_seeds: int = 24
    """Random starts of :func:`solve_ik` (one target: more can be afforded) when ``q_init``
    gives no acceptable solution; many, as a random start often fails to converge or ends
    in a colliding solution (how often: ``docs/motion.md``)."""
    max_iterations: int = 60
    """DLS iterations per start."""
    first_pass_iterations: int = 25
    """Iterations of the first pass (from ``q_now``); starts still closing in on the
    target (error below 5 cm + 0.05 rad) then continue in the second pass."""
    position_tolerance: float = 1e-3
    """Acceptance: camera position error [m]."""
    orientation_tolerance: float = 1e-3
    """Acceptance: camera orientation error [rad]."""
    refine: float = 0.05
    """Iterate until the errors are below ``refine`` × the tolerances (a safety margin)."""
    damping: float = 0.02
    """λ of damped least squares [m or rad]; larger is steadier near singularities, slower."""
    max_step: float = 0.4
    """Largest change of one joint in one iteration [rad]."""
    classify_joint_limits: bool = True
    """Also solve with the limits ignored (step 2) to tell ``JOINT_LIMITS`` from ``NO_IK``."""

    def __post_init__(self):
        if self.n_rolls < 1:
            raise ValueError(f"n_rolls must be >= 1, got {self.n_rolls}")
        if min(self.n_random_seeds, self.single_target_seeds, self.n_neighbour_seeds, self.n_extra_seeds) < 0 or self.max_iterations < 1:
            raise ValueError("n_random_seeds and single_target_seeds must be >= 0, max_iterations >= 1")
        if self.first_pass_iterations < 1:
            raise ValueError("first_pass_iterations must be >= 1")
        if self.position_tolerance <= 0 or self.orientation_tolerance <= 0 or not 0 < self.refine <= 1:
            raise ValueError("tolerances must be positive and refine in (0, 1]")
        if self.damping < 0 or self.max_step <= 0:
            raise ValueError("damping must be >= 0 and max_step > 0")


@dataclass(frozen=True, eq=False)
class IkResult:
    """Outcome of :func:`solve_ik` for one target pose."""

    success: bool
    """Within tolerance, within limits and (if obstacles were given) collision-free."""
    reason: Reason
    q: np.ndarray
    """``(nq,)`` the solution, or the best attempt [rad]."""
    position_error: float
    """[m]"""
    orientation_error: float
    """[rad]"""
    n_starts: int
    """Starting configurations tried."""


_DIAG = np.arange(6)
_CLAMP = True
_DAMPING_ERROR = 0.1  # [m + rad] error at and above which the full damping applies
_STALL_WINDOW = 6  # [iterations]
_STALL_ERROR = 0.01  # [m + rad] below this a start is close enough to keep going
_STALL_RATIO = 0.8  # a start must cut its error by 20 % per window
_CONTINUE_ERROR = 0.05  # [m + rad]
_GRACE = 6  # [iterations] left to a group's other starts once one of them converged


def _rotation_log(R: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(B, 3)`` of rotation matrices ``(B, 3, 3)``."""
    tr = np.trace(R, axis1=-2, axis2=-1)
    cos = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    v = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1)
    sin = np.sin(angle)
    small = angle < 1e-6
    scale = np.where(small, 0.5 + angle**2 / 12.0, angle / (2.0 * np.where(small, 1.0, sin)))
    out = v * scale[:, None]
    near_pi = angle > math.pi - 1e-3
    if np.any(near_pi):
        out[near_pi] = Rotation.from_matrix(R[near_pi]).as_rotvec()
    return out


@dataclass
class _Solver:
    robot: Robot
    kin: BatchKinematics
    options: ReachOptions
    revolute_mask: np.ndarray = field(init=False)

    def __post_init__(self):
        self.revolute_mask = np.array(self.kin.revolute)
        self.lower = self.robot.lower
        self.upper = self.robot.upper

    def wrap_into_limits(self, q: np.ndarray) -> np.ndarray:
        """Shift revolute joints by ±2π where that brings them inside the limits."""
        two_pi = 2.0 * math.pi
        rev = self.revolute_mask
        for shift in (-two_pi, two_pi):
            moved = q + shift
            fix = rev & ((q > self.upper) | (q < self.lower)) & (moved >= self.lower) & (moved <= self.upper)
            q = np.where(fix, moved, q)
        return q

    def solve(self, R_target: np.ndarray, p_target: np.ndarray, q0: np.ndarray, clip: bool | np.ndarray = True,
              groups: np.ndarray | None = None, max_iterations: int | None = None):
        """Batched DLS: targets (base frame) ``(B, 3, 3)``, ``(B, 3)``; starts ``(B, nq)``.

        ``clip`` (a bool, or one per problem ``(B,)``) keeps the iterates inside the
        position limits; without it the limits are ignored.

        ``groups`` ``(B,)`` (ints) marks problems that are alternatives of each other (the
        rolls of one view): once one of a group converges, the others get ``_GRACE`` more
        iterations, not the full budget, since a solution of the group is already in hand.

        Returns the final ``q (B, nq)``, position and orientation errors ``(B,)``.
        """
        opt = self.options
        n_iter = opt.max_iterations if max_iterations is None else max_iterations
        q = np.array(q0, float, copy=True)
        B = q.shape[0]
        ep_out = np.full(B, np.inf)
        eo_out = np.full(B, np.inf)
        active = np.arange(B)
        tol_p, tol_o = opt.position_tolerance * opt.refine, opt.orientation_tolerance * opt.refine
        err_hist = np.full(B, np.inf)  # error `stall_window` iterations ago
        deadline = np.full(B, n_iter)
        clip_mask = np.broadcast_to(np.asarray(clip, bool), (B,))
        if groups is not None:
            groups = np.asarray(groups)
            group_done = np.zeros(int(groups.max()) + 1 if B else 0, bool)
        for it in range(n_iter + 1):
            qa = q[active]
            R, p, J = self.kin.camera_pose_and_jacobian(qa)
            e_p = p_target[active] - p
            e_o = _rotation_log(R_target[active] @ np.swapaxes(R, -1, -2))
            np_, no_ = np.linalg.norm(e_p, axis=-1), np.linalg.norm(e_o, axis=-1)
            ep_out[active], eo_out[active] = np_, no_
            done = (np_ < tol_p) & (no_ < tol_o)
            if it == n_iter or np.all(done):
                break
            if groups is not None and np.any(done):
                g = groups[active[done]]
                fresh = g[~group_done[g]]
                if len(fresh):
                    group_done[fresh] = True
                    hit = np.isin(groups, fresh)
                    deadline[hit] = np.minimum(deadline[hit], it + _GRACE)
            done |= deadline[active] <= it
            if it and it % _STALL_WINDOW == 0:
                # A start whose error fell by less than a fifth over the window, while
                # still far from the target, is in a local minimum (or the target is out
                # of reach): drop it, the caller tries other starts.
                err = np_ + no_
                stalled = (err > _STALL_RATIO * err_hist[active]) & (err > _STALL_ERROR)
                err_hist[active] = err
                done |= stalled
            keep = ~done
            if not np.any(keep):
                break
            active, J, e = active[keep], J[keep], np.concatenate([e_p[keep], e_o[keep]], axis=-1)
            qa = qa[keep]
            A = J @ np.swapaxes(J, -1, -2)
            # Damping fades with the error (down to a hundredth), so that the last steps
            # are Gauss-Newton steps and converge fast even near a singularity.
            err_now = np.linalg.norm(e, axis=-1)
            lam2 = opt.damping**2 * np.clip(err_now / _DAMPING_ERROR, 1e-4, 1.0)[:, None]
            A[:, _DIAG, _DIAG] += lam2
            dq = (np.swapaxes(J, -1, -2) @ np.linalg.solve(A, e[..., None]))[..., 0]
            cm = clip_mask[active]
            if _CLAMP and cm.any():
                # Joints at a limit that the step pushes further out are taken out of the
                # Jacobian and the step recomputed: the others then do their work
                # (clamping; plain projection would just freeze those joints).
                sat = ((qa <= self.lower + 1e-9) & (dq < 0)) | ((qa >= self.upper - 1e-9) & (dq > 0))
                sat &= cm[:, None]
                rows = np.flatnonzero(sat.any(axis=-1))
                if len(rows):
                    Js = J[rows] * (~sat[rows])[:, None, :]
                    As = Js @ np.swapaxes(Js, -1, -2)
                    As[:, _DIAG, _DIAG] += lam2[rows]
                    dq[rows] = (np.swapaxes(Js, -1, -2) @ np.linalg.solve(As, e[rows][..., None]))[..., 0]
            big = np.max(np.abs(dq), axis=-1)
            dq *= np.minimum(1.0, opt.max_step / np.maximum(big, 1e-12))[:, None]
            qa = qa + dq
            if cm.all():
                qa = np.clip(self.wrap_into_limits(qa), self.lower, self.upper)
            elif cm.any():
                qa[cm] = np.clip(self.wrap_into_limits(qa[cm]), self.lower, self.upper)
            q[active] = qa
        return q, ep_out, eo_out

    def converged(self, e_p: np.ndarray, e_o: np.ndarray) -> np.ndarray:
        return (e_p <= self.options.position_tolerance) & (e_o <= self.options.orientation_tolerance)

    def solve_one(self, target: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, float, float]:
        """The same iteration as :meth:`solve` (limits kept) for one target ``(4, 4)`` (base
        frame) from one start, on Pinocchio's own kinematics: cheaper than a batch of one.

        Returns ``q (nq,)``, the position and orientation errors.
        """
        opt = self.options
        robot = self.robot
        model, fid = robot.model, robot.camera_frame_id
        data = self.__dict__.setdefault("_data", model.createData())
        Rt, pt = target[:3, :3], target[:3, 3]
        tol_p, tol_o = opt.position_tolerance * opt.refine, opt.orientation_tolerance * opt.refine
        q = np.array(q0, float, copy=True)
        hist = math.inf
        e_p_n = e_o_n = math.inf
        for it in range(opt.max_iterations + 1):
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            M = data.oMf[fid]
            e_p = pt - M.translation
            e_o = pin.log3(Rt @ M.rotation.T)
            e_p_n, e_o_n = float(np.linalg.norm(e_p)), float(np.linalg.norm(e_o))
            if (e_p_n < tol_p and e_o_n < tol_o) or it == opt.max_iterations:
                break
            if it and it % _STALL_WINDOW == 0:
                err = e_p_n + e_o_n
                if err > _STALL_RATIO * hist and err > _STALL_ERROR:
                    break
                hist = err
            J = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            e = np.concatenate([e_p, e_o])
            lam2 = opt.damping**2 * min(max(float(np.linalg.norm(e)) / _DAMPING_ERROR, 1e-4), 1.0)
            dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), e)
            if _CLAMP:
                sat = ((q <= self.lower + 1e-9) & (dq < 0)) | ((q >= self.upper - 1e-9) & (dq > 0))
                if sat.any():
                    Js = J * ~sat
                    dq = Js.T @ np.linalg.solve(Js @ Js.T + lam2 * np.eye(6), e)
            big = float(np.max(np.abs(dq)))
            if big > opt.max_step:
                dq *= opt.max_step / big
            q = np.clip(self.wrap_into_limits(q + dq), self.lower, self.upper)
        return q, e_p_n, e_o_n


def solve_ik(
    robot: Robot,
    camera_to_world: np.ndarray,
    q_init: np.ndarray,
    obstacles=None,
    options: ReachOptions | None = None,
    rng: np.random.Generator | None = None,
    exhaustive: bool = False,
) -> IkResult:
    """IK of one camera pose (its roll fixed): ``q_init`` first, then seeded random starts.

    Args:
        robot: The arm.
        camera_to_world: ``(4, 4)`` target pose of the camera (world frame).
        q_init: ``(nq,)`` first start and the reference for "closest" [rad].
        obstacles: ``None``: no collision check (within limits is enough); a tuple of
            obstacles (``()`` for self-collision only): the solution must be free.
        options: IK settings (``single_target_seeds`` random starts after ``q_init``).
        rng: Generator for the random starts (``default_rng(0)`` when omitted).
        exhaustive: Solve from every start even when ``q_init`` already gives an
            acceptable solution (by default the random starts run only when it does not).

    Returns:
        The acceptable solution closest to ``q_init`` among the starts solved, or the best
        attempt with the reason it failed.
    """
    options = options or ReachOptions()
    rng = rng if rng is not None else np.random.default_rng(0)
    target = check_pose_array("camera_to_world", camera_to_world)[0]
    q_init = check_q("q_init", q_init, robot)
    solver = _Solver(robot, _kinematics(robot), options)
    checker: CollisionChecker | None = robot.collision_checker(tuple(obstacles)) if obstacles is not None else None
    T = robot.world_to_base @ target
    random_seeds = rng.uniform(robot.lower, robot.upper, (options.single_target_seeds, robot.nq))
    batches = [np.vstack([q_init[None], random_seeds])] if exhaustive else [q_init[None], random_seeds]
    best_collision: IkResult | None = None
    best_attempt: IkResult | None = None
    n_starts = 0
    for seeds in batches:
        S = len(seeds)
        if S == 0:
            continue
        n_starts += S
        if S == 1:
            q1, ep1, eo1 = solver.solve_one(T, seeds[0])
            q, e_p, e_o = q1[None], np.array([ep1]), np.array([eo1])
        else:
            q, e_p, e_o = solver.solve(np.broadcast_to(T[:3, :3], (S, 3, 3)), np.broadcast_to(T[:3, 3], (S, 3)), seeds)
        ok = solver.converged(e_p, e_o)
        dist = np.linalg.norm(q - q_init, axis=-1)
        for k in np.flatnonzero(ok)[np.argsort(dist[ok])]:
            res = checker.check(q[k]) if checker is not None else None
            if res is None or res.free:
                return IkResult(True, Reason.REACHABLE, q[k], float(e_p[k]), float(e_o[k]), n_starts)
            if best_collision is None:
                kind = Reason.SELF_COLLISION if res.kind == "self" else Reason.ENVIRONMENT_COLLISION
                best_collision = IkResult(False, kind, q[k], float(e_p[k]), float(e_o[k]), n_starts)
        k = int(np.argmin(e_p + e_o))
        if best_attempt is None or e_p[k] + e_o[k] < best_attempt.position_error + best_attempt.orientation_error:
            best_attempt = IkResult(False, Reason.NO_IK, q[k], float(e_p[k]), float(e_o[k]), n_starts)
    if best_collision is not None:
        return IkResult(False, best_collision.reason, best_collision.q, best_collision.position_error,
                        best_collision.orientation_error, n_starts)
    return IkResult(False, Reason.NO_IK, best_attempt.q, best_attempt.position_error, best_attempt.orientation_error, n_starts)
