"""Whether the arm may appear in the wrist camera's image, from the robot model alone.

Every collision geometry of the arm (Pinocchio's model of the same URDF PyBullet draws),
pushed out by a margin, is tested against the view frustum: first the 8 corners of its
bounding box in its joint's frame against the frustum's planes, then, if that cannot rule
it out, each of its triangles, clipped by the near plane, by the box around its
projection. Conservative: ``True`` can be a false alarm, ``False`` is certain up to the
margin. Geometry rigid with the camera is decided once, on its exact triangles (a hand's
fingers pass close to the field of view). Pure numpy and Pinocchio's forward kinematics:
no simulator.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..camera import Intrinsics
from ..robot import BOX_CORNERS, Robot, geometry_triangles

__all__ = ["ArmVisibility", "triangles_in_view"]

PIXEL_MARGIN = 2.0
"""[px] A projected triangle this close to the image's border counts as in it."""


def triangles_in_view(tri_pts: np.ndarray, to_camera: np.ndarray, intrinsics: Intrinsics, near: float) -> bool:
    """Whether any triangle ``(T, 3, 3)`` (mapped into the camera frame by ``to_camera``,
    OpenCV axes) overlaps the image: each triangle is clipped by the near plane [m] and its
    projection bounded by a box."""
    K = intrinsics
    P = tri_pts @ to_camera[:3, :3].T + to_camera[:3, 3]
    z = P[..., 2]
    front = z >= near
    keep = front.any(1)
    if not keep.any():
        return False
    P, z, front = P[keep], z[keep], front[keep]
    pts = [np.where(front[..., None], P, np.nan)]
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, b = P[:, i], P[:, j]
        za, zb = z[:, i], z[:, j]
        cross = front[:, i] != front[:, j]
        with np.errstate(divide="ignore", invalid="ignore"):
            s_ = (near - za) / (zb - za)
            q = a + s_[:, None] * (b - a)
        pts.append(np.where(cross[:, None], q, np.nan)[:, None])
    Q = np.concatenate(pts, 1)  # (T, 6, 3): front vertices and near-plane crossings
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K.fx * Q[..., 0] / Q[..., 2] + K.cx
        v = K.fy * Q[..., 1] / Q[..., 2] + K.cy
    u0, u1 = np.nanmin(u, 1), np.nanmax(u, 1)
    v0, v1 = np.nanmin(v, 1), np.nanmax(v, 1)
    m = PIXEL_MARGIN
    hit = (u1 >= -m) & (u0 <= K.width + m) & (v1 >= -m) & (v0 <= K.height + m)
    return bool(hit.any())


class ArmVisibility:
    """The robot-in-view test of one robot and one wrist camera.

    Args:
        robot: The arm.
        intrinsics: The wrist camera's image.
        near: Its near clipping distance [m].
        margin: How far [m] every geometry is pushed out from its centre.
    """

    def __init__(self, robot: Robot, intrinsics: Intrinsics, near: float, margin: float = 0.01):
        self.robot, self.intrinsics, self.near = robot, intrinsics, float(near)
        geom = robot.geom_model
        cam_frame = robot.model.frames[robot.camera_frame_id]
        joint_to_camera = np.linalg.inv(cam_frame.placement.homogeneous)
        items = []
        for i in range(robot.n_robot_geoms):
            ob = geom.geometryObjects[i]
            if ob.name.startswith("camera"):
                continue  # the camera's own housing surrounds the lens
            verts, tris = geometry_triangles(ob.geometry, fallback_half=0.1)
            M = ob.placement.homogeneous
            verts = verts @ M[:3, :3].T + M[:3, 3]
            exact = verts[tris]
            centre = (verts.min(0) + verts.max(0)) / 2
            out = verts - centre
            norm = np.linalg.norm(out, axis=1, keepdims=True)
            verts = verts + margin * out / np.maximum(norm, 1e-12)
            tri_pts = verts[tris]  # (T, 3, 3) in the joint frame
            lo, hi = verts.min(0), verts.max(0)
            corners = lo + (BOX_CORNERS + 1) / 2 * (hi - lo)
            if ob.parentJoint == cam_frame.parentJoint:
                # rigid with the camera: seen always or never, decided once on the exact geometry
                if not triangles_in_view(exact, joint_to_camera, intrinsics, self.near):
                    continue
            items.append((int(ob.parentJoint), corners, tri_pts))
        self._geometry = items
        self._data = robot.model.createData()

    def in_view(self, q: np.ndarray, camera_to_world: np.ndarray) -> bool:
        """Whether a link of the arm at configuration ``q`` [rad] may appear in the image of
        a camera at ``camera_to_world`` (4×4, OpenCV axes)."""
        robot, K, near = self.robot, self.intrinsics, self.near
        pin.forwardKinematics(robot.model, self._data, np.asarray(q, float))
        world_to_camera = np.linalg.inv(np.asarray(camera_to_world, float)) @ robot.base_to_world
        for j, corners, tri_pts in self._geometry:
            M = world_to_camera @ self._data.oMi[j].homogeneous
            c = corners @ M[:3, :3].T + M[:3, 3]
            x, y, z = c[:, 0], c[:, 1], c[:, 2]
            if np.all(z < near):
                continue
            if np.all(x < -K.cx * z / K.fx) or np.all(x > (K.width - K.cx) * z / K.fx):
                continue
            if np.all(y < -K.cy * z / K.fy) or np.all(y > (K.height - K.cy) * z / K.fy):
                continue
            if triangles_in_view(tri_pts, M, K, near):
                return True
        return False
