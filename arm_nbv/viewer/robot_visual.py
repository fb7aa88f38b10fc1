"""The arm's link meshes, from the visual geometry of its URDF, and where they are at ``q``.

Pinocchio reads the URDF's ``<visual>`` meshes (example-robot-data ships them as COLLADA)
into coal triangle meshes; each mesh is expressed once in the frame of the link that
carries it, ``link_to_mesh = inv(oMf[link]) · oMi[joint] · joint_to_mesh`` (the same at
every configuration, since the link and the mesh move with the same joint), so that
animating the arm moves one node per link: ``link_to_world(q) = base_to_world · oMf[link](q)``. Joints the robot preset locks (a
gripper's fingers) are locked here as well, at the same values, so ``q`` is the planning
model's configuration, as in ``steps.jsonl`` and the trajectories.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from example_robot_data.robots_loader import ROBOTS

from ..errors import AssetError
from ..robot import reduce_locked_joints
from ..validation import check_joint_vector

log = logging.getLogger(__name__)

__all__ = ["LinkMesh", "RobotVisual"]


@dataclass(frozen=True)
class LinkMesh:
    """One visual mesh of a link."""

    link: str
    """The URDF link (Pinocchio body frame) it moves with."""
    name: str
    vertices: np.ndarray
    """``(V, 3)`` float32 [m] in the link frame."""
    faces: np.ndarray
    """``(F, 3)`` uint32 vertex indices."""
    rgb: tuple[int, int, int]


def _triangles(geometry) -> tuple[np.ndarray, np.ndarray]:
    """Vertices ``(V, 3)`` and faces ``(F, 3)`` of a coal geometry (triangle mesh or primitive)."""
    kind = type(geometry).__name__
    if hasattr(geometry, "num_tris"):
        verts = np.asarray(geometry.vertices(), float).reshape(-1, 3)
        tris = np.empty((geometry.num_tris, 3), np.uint32)
        for i in range(geometry.num_tris):
            t = geometry.tri_indices(i)
            tris[i] = (t[0], t[1], t[2])
        return verts, tris
    import trimesh

    if kind == "Box":
        m = trimesh.creation.box(extents=2.0 * np.asarray(geometry.halfSide, float))
    elif kind == "Cylinder":
        m = trimesh.creation.cylinder(radius=float(geometry.radius), height=2.0 * float(geometry.halfLength))
    elif kind == "Sphere":
        m = trimesh.creation.icosphere(subdivisions=2, radius=float(geometry.radius))
    elif kind == "Capsule":
        m = trimesh.creation.capsule(radius=float(geometry.radius), height=2.0 * float(geometry.halfLength))
    else:
        raise AssetError(kind, "a visual geometry type the viewer cannot draw")
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.uint32)


class RobotVisual:
    """The link meshes of a robot preset and their poses along a configuration.

    Args:
        config: The :class:`arm_nbv.robot.RobotConfig` (as saved in a run's ``config.yaml``).
    """

    def __init__(self, config):
        loader = ROBOTS[config.loader]()
        full, visual = loader.robot.model, loader.robot.visual_model
        model, visual = reduce_locked_joints(config, full, visual, Path(loader.df_path).name)
        self.model = model
        self.data = model.createData()
        self.nq = model.nq
        self.base_to_world = np.asarray(config.base_pose.matrix, float)

        q0 = pin.neutral(model)
        pin.forwardKinematics(model, self.data, q0)
        pin.updateFramePlacements(model, self.data)
        self.link_frame_ids: dict[str, int] = {}
        meshes = []
        for g in visual.geometryObjects:
            frame_id = g.parentFrame
            if not (0 <= frame_id < model.nframes) or model.frames[frame_id].parentJoint != g.parentJoint:
                # no usable body frame: the joint's own frame carries the mesh
                frame_id = model.getFrameId(model.names[g.parentJoint]) if model.existFrame(model.names[g.parentJoint]) else 0
            link = model.frames[frame_id].name
            world_to_link = self.data.oMf[frame_id].inverse()
            link_to_mesh = (world_to_link * self.data.oMi[g.parentJoint] * g.placement).homogeneous
            try:
                verts, faces = _triangles(g.geometry)
            except AssetError as exc:
                log.warning("%s: %s; not drawn", g.name, exc.reason)
                continue
            verts = verts @ link_to_mesh[:3, :3].T + link_to_mesh[:3, 3]
            color = np.asarray(g.meshColor, float)[:3]
            rgb = tuple(int(v) for v in np.rint(np.clip(color, 0.0, 1.0) * 255.0))
            meshes.append(LinkMesh(link, g.name, verts.astype(np.float32), faces, rgb))
            self.link_frame_ids.setdefault(link, frame_id)
        self.meshes: tuple[LinkMesh, ...] = tuple(meshes)

    @property
    def links(self) -> list[str]:
        """The links that carry a mesh, base first."""
        return list(self.link_frame_ids)

    def link_poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """``link_to_world`` ``(4, 4)`` of every link at configuration ``q`` [rad]."""
        q = check_joint_vector("q", q, self.nq)
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return {link: self.base_to_world @ self.data.oMf[fid].homogeneous for link, fid in self.link_frame_ids.items()}
