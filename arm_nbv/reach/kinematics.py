"""Batched forward kinematics and Jacobians of the camera.

Many problems are solved at once: the forward kinematics and Jacobian of the serial chain
are evaluated in numpy over a batch of configurations (:class:`BatchKinematics`, checked
against Pinocchio in the tests), so the 50 candidates × 8 rolls of a planning step are one
vectorised solve.
"""

from __future__ import annotations

import weakref

import numpy as np

from ..errors import ArmNbvError
from ..robot import Robot


class UnsupportedJointError(ArmNbvError, ValueError):
    """The robot has a joint the batched kinematics does not model (only 1-dof ones)."""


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


_KINEMATICS: "weakref.WeakKeyDictionary[Robot, BatchKinematics]" = weakref.WeakKeyDictionary()


def _kinematics(robot: Robot) -> BatchKinematics:
    """The robot's :class:`BatchKinematics`, built once per robot."""
    kin = _KINEMATICS.get(robot)
    if kin is None:
        kin = _KINEMATICS[robot] = BatchKinematics(robot)
    return kin
