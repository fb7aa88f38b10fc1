"""Which candidate views the arm can reach: multi-start damped-least-squares IK and collision checks.

For every candidate ``camera_to_world`` pose, :func:`filter` returns a :class:`ReachResult`:
either a reachable view (the configuration ``q``, the roll about the optical axis that was
used, and the pose actually reached) or a typed reason why not (:class:`Reason`).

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

Many problems are solved at once: the forward kinematics and Jacobian of the serial chain
are evaluated in numpy over a batch of configurations (:class:`BatchKinematics`, checked
against Pinocchio in the tests), so the 50 candidates × 8 rolls of a planning step are one
vectorised solve.

The filter
----------
1. Every candidate is solved from the current configuration ``q_now`` at the
   ``first_pass_rolls`` rolls (of ``n_rolls``; the view does not fix the roll) that turn
   the camera least from its current orientation. Converged solutions are
   collision-checked in order of joint-space distance to ``q_now``; the first free one is
   the answer (the closest collision-free solution among those found).
2. Candidates without a free solution are solved again, in one batch: at the other
   rolls from ``q_now``; from the solutions of their nearest reachable neighbours
   (``n_neighbour_seeds``); from seeded random configurations (``n_random_seeds`` per
   candidate, rolls in turn); and from ``q_now`` with the position limits ignored. A
   candidate that only the last reaches is reachable only outside the limits
   (``JOINT_LIMITS``); one that nothing reaches is ``NO_IK``.
3. Candidates nearly reached (their solutions collide, or lie only outside the limits)
   get ``n_extra_seeds`` more random starts, and their limit-violating solution pulled
   back inside the limits as one more start; out-of-reach (``NO_IK``) ones do not.

A candidate whose solutions all collide gets ``SELF_COLLISION`` or
``ENVIRONMENT_COLLISION`` (the kind of the closest colliding solution).
"""

from __future__ import annotations

import enum
import logging
import math
import weakref
from dataclasses import dataclass, field

import numpy as np

from .errors import ArmNbvError
from .robot import CollisionChecker, Robot

log = logging.getLogger(__name__)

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
]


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
    gives no acceptable solution. From random starts DLS converges for ~80 % of UR5 and
    ~45 % of Panda targets, and about half the Panda solutions collide with the arm."""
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
class ReachResult:
    """The verdict on one candidate view.

    For a reachable view ``q`` is the configuration and ``camera_to_world`` its camera
    pose (= ``target`` turned by ``roll`` about the optical axis, within tolerance). For
    an unreachable one they describe the closest attempt: the colliding solution, the
    solution outside the limits, or the IK's last iterate.
    """

    index: int
    """Position of the candidate in the input."""
    target: np.ndarray
    """``(4, 4)`` candidate ``camera_to_world`` as given (roll 0 from the samplers)."""
    reason: Reason
    q: np.ndarray
    """``(nq,)`` configuration [rad]."""
    roll: float
    """Rotation [rad] about the optical axis applied to ``target``."""
    camera_to_world: np.ndarray
    """``(4, 4)`` camera pose at ``q`` (forward kinematics)."""
    position_error: float = math.inf
    """Distance [m] between the pose at ``q`` and the rolled target."""
    orientation_error: float = math.inf
    """Angle [rad] between the pose at ``q`` and the rolled target."""
    collision_pair: tuple[str, ...] = ()
    """The two geometries in contact, for the collision reasons."""

    @property
    def reachable(self) -> bool:
        return self.reason is Reason.REACHABLE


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


class UnsupportedJointError(ArmNbvError, ValueError):
    """The robot has a joint the batched kinematics does not model (only 1-dof ones)."""


# ---------------------------------------------------------------------------- kinematics
_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class BatchKinematics:
    """Camera forward kinematics and world-aligned Jacobian over a batch of configurations.

    Covers trees of 1-dof revolute and prismatic joints (every arm preset); poses are in
    the robot's base frame (Pinocchio's universe).
    """

    def __init__(self, robot: Robot):
        model = robot.model
        if model.nq != model.nv:
            raise UnsupportedJointError("batched kinematics needs nq == nv (no continuous or free joints)")
        self.nq = model.nq
        self.parents: list[int] = []
        self.idx_q: list[int] = []
        self.revolute: list[bool] = []
        self.axes: list[np.ndarray] = []
        self.K: list[np.ndarray] = []
        self.K2: list[np.ndarray] = []
        self.R_place: list[np.ndarray] = []
        self.t_place: list[np.ndarray] = []
        for i in range(1, model.njoints):
            joint = model.joints[i]
            name = joint.shortname()
            if joint.nq != 1:
                raise UnsupportedJointError(f"joint '{model.names[i]}' ({name}) has {joint.nq} coordinates")
            if name.startswith("JointModelR") and name[-1] in _AXES and "Unaligned" not in name and "UB" not in name:
                revolute, axis = True, np.array(_AXES[name[-1]])
            elif name.startswith("JointModelP") and name[-1] in _AXES and "Unaligned" not in name:
                revolute, axis = False, np.array(_AXES[name[-1]])
            elif name == "JointModelRevoluteUnaligned":
                revolute, axis = True, np.array(joint.extract().axis, float)
            elif name == "JointModelPrismaticUnaligned":
                revolute, axis = False, np.array(joint.extract().axis, float)
            else:
                raise UnsupportedJointError(f"joint '{model.names[i]}' of type {name} is not supported")
            axis = axis / np.linalg.norm(axis)
            M = model.jointPlacements[i]
            self.parents.append(int(model.parents[i]))
            self.idx_q.append(int(joint.idx_q))
            self.revolute.append(revolute)
            self.axes.append(axis)
            self.K.append(_skew(axis))
            self.K2.append(_skew(axis) @ _skew(axis))
            self.R_place.append(np.array(M.rotation))
            self.t_place.append(np.array(M.translation))
        frame = model.frames[robot.camera_frame_id]
        self.camera_joint = int(frame.parentJoint)
        self.R_cam = np.array(frame.placement.rotation)
        self.t_cam = np.array(frame.placement.translation)
        # Joints that move the camera: the camera joint's ancestors.
        chain, j = set(), self.camera_joint
        while j > 0:
            chain.add(j)
            j = int(model.parents[j])
        self.camera_chain = sorted(chain)

    def _constants(self):
        # Per joint k, one (3, 11) matrix C_k = [P | P K | P K² | t | P a] with P, t the
        # joint's placement in its parent and K the cross-product matrix of its axis a:
        # then parent_R @ C_k gives, in one product, everything the joint needs:
        # R = R₀ + sin q R₀K + (1 − cos q) R₀K² (Rodrigues), p = parent_p + parent_R t,
        # and the joint axis in the base frame w = R₀ a.
        C = []
        for k in range(len(self.parents)):
            P = self.R_place[k]
            C.append(np.hstack([P, P @ self.K[k], P @ self.K2[k], self.t_place[k][:, None], (P @ self.axes[k])[:, None]]))
        self._C = C
        self._C_cam = np.hstack([self.R_cam, self.t_cam[:, None]])
        self._cols = [self.idx_q[j - 1] for j in self.camera_chain]
        self._rev = np.array([self.revolute[j - 1] for j in self.camera_chain])

    def camera_pose_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Camera rotation ``(B, 3, 3)``, position ``(B, 3)`` [m] and Jacobian ``(B, 6, nq)``
        (linear rows first, world-aligned axes at the camera origin) for ``q`` ``(B, nq)``."""
        if not hasattr(self, "_C"):
            self._constants()
        B = q.shape[0]
        n = len(self.camera_chain)
        R: dict[int, np.ndarray] = {}
        p: dict[int, np.ndarray] = {}
        W = np.empty((B, 3, n))  # joint axes in the base frame
        O = np.empty((B, 3, n))  # joint origins
        S, Cq = np.sin(q), np.cos(q)
        for col_k, j in enumerate(self.camera_chain):
            k = j - 1
            parent = self.parents[k]
            C = self._C[k]
            if parent == 0:
                X, pp = C[None], 0.0  # the root joint: constants, broadcast over the batch
            else:
                X = (R[parent].reshape(3 * B, 3) @ C).reshape(B, 3, 11)
                pp = p[parent]
            qi = self.idx_q[k]
            p0 = pp + X[:, :, 9]
            if self.revolute[k]:
                s, c = S[:, qi, None, None], Cq[:, qi, None, None]
                R[j] = X[:, :, 0:3] + s * X[:, :, 3:6] + (1.0 - c) * X[:, :, 6:9]
                p[j] = np.broadcast_to(p0, (B, 3)) if parent == 0 else p0
            else:
                R[j] = np.broadcast_to(X[:, :, 0:3], (B, 3, 3)).copy()
                p[j] = p0 + q[:, qi, None] * X[:, :, 10]
            W[:, :, col_k] = X[:, :, 10]
            O[:, :, col_k] = p[j]
        Y = (R[self.camera_joint].reshape(3 * B, 3) @ self._C_cam).reshape(B, 3, 4)
        R_cam = Y[:, :, 0:3]
        p_cam = p[self.camera_joint] + Y[:, :, 3]
        D = p_cam[:, :, None] - O  # (B, 3, n) joint origin → camera
        cols = self._cols
        rev = self._rev
        lin = np.empty_like(W)
        lin[:, 0] = W[:, 1] * D[:, 2] - W[:, 2] * D[:, 1]
        lin[:, 1] = W[:, 2] * D[:, 0] - W[:, 0] * D[:, 2]
        lin[:, 2] = W[:, 0] * D[:, 1] - W[:, 1] * D[:, 0]
        if not rev.all():
            lin[:, :, ~rev] = W[:, :, ~rev]
            W[:, :, ~rev] = 0.0
        J = np.zeros((B, 6, self.nq))
        J[:, :3, cols] = lin
        J[:, 3:, cols] = W
        return R_cam, p_cam, J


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
        from scipy.spatial.transform import Rotation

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
        import pinocchio as pin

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


_KINEMATICS: "weakref.WeakKeyDictionary[Robot, BatchKinematics]" = weakref.WeakKeyDictionary()


def _kinematics(robot: Robot) -> BatchKinematics:
    """The robot's :class:`BatchKinematics`, built once per robot."""
    kin = _KINEMATICS.get(robot)
    if kin is None:
        kin = _KINEMATICS[robot] = BatchKinematics(robot)
    return kin


def roll_values(n_rolls: int) -> np.ndarray:
    """The rolls [rad] tried about the optical axis: ``2π k / n_rolls``."""
    return 2.0 * math.pi * np.arange(n_rolls) / n_rolls


def _roll_about_z(rolls: np.ndarray) -> np.ndarray:
    c, s = np.cos(rolls), np.sin(rolls)
    R = np.zeros((len(rolls), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


def _check_poses(poses: np.ndarray) -> np.ndarray:
    poses = np.asarray(poses, float)
    if poses.ndim == 3 and poses.shape[0] == 0:
        return poses.reshape(0, 4, 4)
    if poses.ndim == 2:
        poses = poses[None]
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"candidate poses must have shape (N, 4, 4), got {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ValueError("candidate poses contain NaN or infinite values")
    R = poses[:, :3, :3]
    if np.max(np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)), initial=0.0) > 1e-6:
        raise ValueError("candidate poses must be rigid transforms (orthonormal rotation blocks)")
    return poses


def _check_q(robot: Robot, q: np.ndarray, name: str) -> np.ndarray:
    q = np.asarray(q, float).reshape(-1)
    if q.shape != (robot.nq,):
        raise ValueError(f"{name} must have {robot.nq} joint values ({', '.join(robot.joint_names)}), got {q.shape[0]}")
    return q


@dataclass
class _Candidate:
    """Book-keeping of one candidate during :func:`filter`."""

    best_collision: tuple | None = None  # (distance, q, roll, kind, pair, e_p, e_o)
    best_limits: tuple | None = None  # (distance, q, roll, e_p, e_o)
    best_attempt: tuple | None = None  # (error, q, roll, e_p, e_o)
    result: ReachResult | None = None


def filter(
    robot: Robot,
    candidate_poses: np.ndarray,
    q_now: np.ndarray,
    obstacles=(),
    options: ReachOptions | None = None,
    rng: np.random.Generator | None = None,
) -> list[ReachResult]:
    """The verdict on every candidate view, in input order (see the module docstring).

    Args:
        robot: The arm.
        candidate_poses: ``(N, 4, 4)`` ``camera_to_world`` targets (world frame).
        q_now: ``(nq,)`` current configuration [rad], the first IK start and the
            reference for "closest".
        obstacles: Environment obstacles (:mod:`arm_nbv.geometry`), e.g. ``scene.obstacles``.
        options: IK and filter settings.
        rng: Generator for the random restarts (``default_rng(0)`` when omitted, so that
            the filter is deterministic either way).

    Returns:
        ``N`` :class:`ReachResult`, never ``None``.
    """
    options = options or ReachOptions()
    rng = rng if rng is not None else np.random.default_rng(0)
    poses = _check_poses(candidate_poses)
    q_now = _check_q(robot, q_now, "q_now")
    checker = robot.collision_checker(tuple(obstacles))
    solver = _Solver(robot, _kinematics(robot), options)
    N, nq = len(poses), robot.nq
    if N == 0:
        return []
    rolls = roll_values(options.n_rolls)
    n_r = len(rolls)
    base_poses = robot.world_to_base @ poses
    R_roll = _roll_about_z(rolls)
    # Targets (N, n_r): R* = R_view Rz(roll), p* = p_view.
    R_all = base_poses[:, None, :3, :3] @ R_roll[None]
    p_all = np.broadcast_to(base_poses[:, None, :3, 3], (N, n_r, 3))
    cands = [_Candidate() for _ in range(N)]

    def consider(idx: np.ndarray, roll_idx: np.ndarray, q: np.ndarray, e_p: np.ndarray, e_o: np.ndarray):
        """Record attempts; collision-check converged ones closest-first per candidate."""
        ok = solver.converged(e_p, e_o)
        dist = np.linalg.norm(q - q_now, axis=-1)
        err = e_p + e_o
        for k in np.flatnonzero(~ok):
            c = cands[idx[k]]
            if c.best_attempt is None or err[k] < c.best_attempt[0]:
                c.best_attempt = (err[k], q[k], rolls[roll_idx[k]], e_p[k], e_o[k])
        order = np.flatnonzero(ok)
        order = order[np.lexsort((dist[order], idx[order]))]
        for k in order:
            c = cands[idx[k]]
            if c.result is not None:
                continue
            res = checker.check(q[k])
            if res.free:
                c.result = _reachable(robot, idx[k], poses[idx[k]], q[k], rolls[roll_idx[k]], e_p[k], e_o[k])
            elif c.best_collision is None or dist[k] < c.best_collision[0]:
                c.best_collision = (dist[k], q[k], rolls[roll_idx[k]], res.kind, res.pair, e_p[k], e_o[k])

    # 1. From q_now, the rolls that turn the camera least from its current orientation
    #    (their solutions are the nearest in joint space, as the wrist turns least).
    R_now = (robot.world_to_base @ robot.camera_pose(q_now))[:3, :3]
    closeness = np.einsum("ij,nrij->nr", R_now, R_all)  # trace(R_nowᵀ R*) = 1 + 2 cos(angle)
    order = np.argsort(-closeness, axis=1, kind="stable")
    k1 = min(max(options.first_pass_rolls, 1), n_r)
    idx = np.repeat(np.arange(N), k1)
    roll_idx = order[:, :k1].reshape(-1)
    q, e_p, e_o = solver.solve(R_all[idx, roll_idx], p_all[idx, roll_idx], np.tile(q_now, (len(idx), 1)), groups=idx,
                               max_iterations=min(options.first_pass_iterations, options.max_iterations))
    consider(idx, roll_idx, q, e_p, e_o)
    unresolved = np.array([c.result is None for c in cands])
    going = unresolved[idx] & ~solver.converged(e_p, e_o) & (e_p + e_o < _CONTINUE_ERROR)
    cont_idx, cont_roll, cont_q = idx[going], roll_idx[going], q[going]
    # The other rolls, from q_now, join the second pass.
    rest = np.flatnonzero(unresolved)
    cont_idx = np.concatenate([cont_idx, np.repeat(rest, n_r - k1)])
    cont_roll = np.concatenate([cont_roll, order[rest, k1:].reshape(-1)])
    cont_q = np.vstack([cont_q, np.tile(q_now, (len(rest) * (n_r - k1), 1))])

    # 2. For candidates without a free solution, in one batch: random restarts (inside
    #    the limits), and the limits ignored from q_now (every roll), which tells
    #    JOINT_LIMITS from NO_IK should the restarts find nothing either.
    todo = np.array([i for i in range(N) if cands[i].result is None], int)
    S = options.n_random_seeds
    L = n_r if options.classify_joint_limits else 0
    if len(todo) and S + L + len(cont_idx):
        idx_r = np.repeat(todo, S)
        roll_r = (np.tile(np.arange(S), len(todo)) + rng.integers(0, n_r, len(idx_r))) % n_r
        seeds = rng.uniform(robot.lower, robot.upper, (len(idx_r), nq))
        idx_l = np.repeat(todo, L)
        roll_l = np.tile(np.arange(L), len(todo))
        nb_idx, nb_roll, nb_q = _neighbour_starts(cands, todo, poses, rolls, options.n_neighbour_seeds, nq)
        idx_r = np.concatenate([cont_idx, nb_idx, idx_r])
        roll_r = np.concatenate([cont_roll, nb_roll, roll_r])
        seeds = np.vstack([cont_q, nb_q, seeds])
        idx = np.concatenate([idx_r, idx_l])
        roll_idx = np.concatenate([roll_r, roll_l])
        starts = np.vstack([seeds, np.tile(q_now, (len(idx_l), 1))])
        clip = np.arange(len(idx)) < len(idx_r)
        # Groups: the restarts of a candidate are independent tries (no grace); its
        # limits-ignored rolls form one group.
        groups = np.where(clip, np.arange(len(idx)) + N, idx)
        q, e_p, e_o = solver.solve(R_all[idx, roll_idx], p_all[idx, roll_idx], starts, clip=clip, groups=groups)
        r = len(idx_r)
        consider(idx[:r], roll_idx[:r], q[:r], e_p[:r], e_o[:r])
        ok = solver.converged(e_p[r:], e_o[r:])
        dist = np.linalg.norm(q[r:] - q_now, axis=-1)
        for k in np.flatnonzero(ok):
            c = cands[idx[r + k]]
            qk = solver.wrap_into_limits(q[r + k])
            if robot.within_limits(qk):
                # Reached only without the projection; a genuine solution (rare).
                if c.result is None and checker.is_free(qk):
                    c.result = _reachable(robot, idx[r + k], poses[idx[r + k]], qk, rolls[roll_idx[r + k]], e_p[r + k],
                                          e_o[r + k])
                continue
            if c.best_limits is None or dist[k] < c.best_limits[0]:
                c.best_limits = (dist[k], qk, rolls[roll_idx[r + k]], e_p[r + k], e_o[r + k])

    # 3. Candidates nearly reached (solutions that collide, or only outside the limits):
    #    more random starts, and the limit-violating solution pulled inside the limits.
    near = np.array([i for i, c in enumerate(cands) if c.result is None
                     and (c.best_collision is not None or c.best_limits is not None)], int)
    E = options.n_extra_seeds
    if len(near) and E:
        idx = np.repeat(near, E)
        roll_idx = (np.tile(np.arange(E), len(near)) + rng.integers(0, n_r, len(idx))) % n_r
        starts = rng.uniform(robot.lower, robot.upper, (len(idx), nq))
        pulled = [i for i in near if cands[i].best_limits is not None]
        if pulled:
            idx = np.concatenate([idx, pulled])
            roll_idx = np.concatenate([roll_idx, [int(np.argmin(np.abs(rolls - cands[i].best_limits[2]))) for i in pulled]])
            starts = np.vstack([starts, np.clip([cands[i].best_limits[1] for i in pulled], robot.lower, robot.upper)])
        q, e_p, e_o = solver.solve(R_all[idx, roll_idx], p_all[idx, roll_idx], starts)
        consider(idx, roll_idx, q, e_p, e_o)

    out = []
    for i, c in enumerate(cands):
        if c.result is not None:
            out.append(c.result)
        elif c.best_collision is not None:
            _, qk, roll, kind, pair, ep, eo = c.best_collision
            reason = Reason.SELF_COLLISION if kind == "self" else Reason.ENVIRONMENT_COLLISION
            out.append(ReachResult(i, poses[i], reason, qk, float(roll), robot.camera_pose(qk), float(ep), float(eo),
                                   tuple(pair or ())))
        elif c.best_limits is not None:
            _, qk, roll, ep, eo = c.best_limits
            out.append(ReachResult(i, poses[i], Reason.JOINT_LIMITS, qk, float(roll), robot.camera_pose(qk), float(ep), float(eo)))
        else:
            _, qk, roll, ep, eo = c.best_attempt
            out.append(ReachResult(i, poses[i], Reason.NO_IK, qk, float(roll), robot.camera_pose(qk), float(ep), float(eo)))
    if log.isEnabledFor(logging.DEBUG):
        counts = {r: sum(x.reason is r for x in out) for r in Reason}
        log.debug("reach filter: %d candidates, %s", N, {r.value: n for r, n in counts.items() if n})
    return out


def _neighbour_starts(cands: list[_Candidate], todo: np.ndarray, poses: np.ndarray, rolls: np.ndarray, k: int,
                      nq: int):
    """Starts for the unresolved candidates ``todo`` from the solutions of the ``k`` nearest
    reachable candidates (nearest camera positions), at the roll each of those used:
    neighbouring views have neighbouring solutions, often on a branch ``q_now`` missed."""
    solved = [i for i, c in enumerate(cands) if c.result is not None]
    if not solved or k <= 0 or not len(todo):
        return np.zeros(0, int), np.zeros(0, int), np.zeros((0, nq))
    positions = poses[:, :3, 3]
    d = np.linalg.norm(positions[todo][:, None] - positions[solved][None], axis=-1)  # (T, S)
    nearest = np.argsort(d, axis=1)[:, :k]
    idx, roll_idx, qs = [], [], []
    for t, row in zip(todo, nearest):
        for j in row:
            r = cands[solved[j]].result
            idx.append(t)
            roll_idx.append(int(np.argmin(np.abs(rolls - r.roll))))
            qs.append(r.q)
    return np.array(idx, int), np.array(roll_idx, int), np.array(qs)


def _reachable(robot: Robot, index: int, target: np.ndarray, q: np.ndarray, roll: float, e_p: float, e_o: float) -> ReachResult:
    q = np.array(q, float)
    return ReachResult(int(index), target, Reason.REACHABLE, q, float(roll), robot.camera_pose(q), float(e_p), float(e_o))


def reachable_fraction(results: list[ReachResult]) -> float:
    """Share of ``results`` that are reachable (0 for none)."""
    return sum(r.reachable for r in results) / len(results) if results else 0.0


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
    target = _check_poses(camera_to_world)[0]
    q_init = _check_q(robot, q_init, "q_init")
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
