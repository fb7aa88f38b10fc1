"""How much of the object the arm hides from its wrist camera, without rendering.

A wrist camera sometimes sees its own arm: a link passes in front of the lens at a low
view, or the object sits behind the forearm. Such an image shows less of the object and
teaches a NeRF the arm. :class:`ArmOcclusion` measures, for a configuration ``q`` and the
camera pose it gives, two shares on a coarse pixel grid (the camera's image scaled to
``resolution``):

* ``arm_fraction``: of the image, the pixels the arm covers;
* ``hidden_fraction``: of the pixels the object covers, those where the arm is in front.

The arm is the robot's collision geometry (the URDF's collision meshes as Pinocchio places
them, the camera's own housing left out), posed by forward kinematics; each triangle in front
of the near plane is clipped by it and rasterised with perspective-correct depth
(barycentric interpolation of 1/z). The object is a fixed set of points on its surface
(about one per ``spacing`` [m] squared of area), projected with the nearest depth kept per
pixel. No image is rendered, so the planner can ask it of every candidate.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .assets import MESH_SUFFIXES, _read, _stamp
from .camera import Intrinsics
from .robot import geometry_triangles

__all__ = ["ArmOcclusion", "Occlusion", "drop_occluded"]


@dataclass(frozen=True)
class Occlusion:
    """The arm in one view."""

    arm_fraction: float
    """Share of the image's pixels covered by the arm."""
    hidden_fraction: float
    """Share of the object's pixels the arm covers in front of it (0 when the object is
    not in view)."""


def _arm_triangles(robot) -> list[tuple[int, np.ndarray]]:
    """Every collision geometry of the arm as triangles ``(T, 3, 3)`` in its joint's frame."""
    geom = robot.geom_model
    out = []
    for i in range(robot.n_robot_geoms):
        ob = geom.geometryObjects[i]
        if ob.name.startswith("camera"):
            continue  # the camera's housing surrounds the lens
        g = ob.geometry
        mesh_path = getattr(ob, "meshPath", "") or ""
        if os.path.isfile(mesh_path) and mesh_path.lower().endswith(MESH_SUFFIXES):
            # the link's own collision mesh: the planner checks its convex hull, which a
            # long link (a UR5's upper arm) fills out well beyond what the camera sees
            meshes = _read(mesh_path, _stamp(mesh_path))
            verts = np.concatenate([np.asarray(m.vertices, float) for m in meshes]) * np.asarray(ob.meshScale, float)
            offsets = np.cumsum([0] + [len(m.vertices) for m in meshes])
            tris = np.concatenate([np.asarray(m.faces, int) + o for m, o in zip(meshes, offsets)])
        else:
            found = geometry_triangles(g)
            if found is None:
                continue
            verts, tris = found
        M = ob.placement.homogeneous
        verts = verts @ M[:3, :3].T + M[:3, 3]
        out.append((int(ob.parentJoint), verts[tris]))
    return out


def _object_points(scene, spacing: float) -> np.ndarray:
    """Points ``(P, 3)`` [m] on the surface of every object part, world frame."""
    import trimesh

    rng = np.random.default_rng(0)  # a fixed point set of the surface, not a random choice of the scene
    pts = []
    for part in scene.parts:
        if part.kind == "mesh":
            meshes = _read(part.path, _stamp(part.path))
            offsets = np.cumsum([0] + [len(m.vertices) for m in meshes])
            verts = np.concatenate([np.asarray(m.vertices, float) for m in meshes]) * np.asarray(part.scale, float)
            faces = np.concatenate([np.asarray(m.faces) + o for m, o in zip(meshes, offsets)])
            mesh = trimesh.Trimesh(verts, faces, process=False)
        elif part.kind == "box":
            mesh = trimesh.creation.box(part.size)
        elif part.kind == "cylinder":
            mesh = trimesh.creation.cylinder(radius=part.size[0], height=part.size[2])
        else:
            mesh = trimesh.creation.icosphere(radius=part.size[0])
        n = int(np.clip(mesh.area / spacing**2, 200, 50_000))
        areas = np.asarray(mesh.area_faces, float)
        face = rng.choice(len(areas), size=n, p=areas / areas.sum())
        a, b = rng.random((2, n))
        flip = a + b > 1
        a[flip], b[flip] = 1 - a[flip], 1 - b[flip]
        tri = np.asarray(mesh.vertices, float)[np.asarray(mesh.faces)[face]]
        local = tri[:, 0] + a[:, None] * (tri[:, 1] - tri[:, 0]) + b[:, None] * (tri[:, 2] - tri[:, 0])
        T = part.pose
        pts.append(local @ T[:3, :3].T + T[:3, 3])
    return np.concatenate(pts)


class ArmOcclusion:
    """The arm's share of a wrist-camera view, by forward kinematics and projection.

    Args:
        robot: The :class:`arm_nbv.robot.Robot`.
        scene: The :class:`arm_nbv.scene.Scene` (its object parts); None for the arm's
            masks alone (:meth:`arm_masks`).
        intrinsics: The wrist camera.
        near: The camera's near plane [m].
        resolution: ``(h, w)`` [px] of the grid the shares are counted on.
        spacing: About one object point per ``spacing``² of surface [m].
    """

    def __init__(self, robot, scene, intrinsics: Intrinsics, near: float = 0.02,
                 resolution: tuple[int, int] = (50, 50), spacing: float = 0.003):
        self.robot = robot
        self.near = float(near)
        self.intrinsics = intrinsics
        self.resolution = (int(resolution[0]), int(resolution[1]))
        self._grids: dict[tuple[int, int], _Grid] = {}
        triangles = _arm_triangles(robot)
        # geometry on the camera's own joint is rigid with it: the same triangles in every view
        cam_frame = robot.model.frames[robot.camera_frame_id]
        joint_to_camera = np.linalg.inv(cam_frame.placement.homogeneous)
        rigid = [t for j, t in triangles if j == cam_frame.parentJoint]
        self._rigid = self._clip(np.concatenate(rigid) @ joint_to_camera[:3, :3].T + joint_to_camera[:3, 3]) \
            if rigid else np.zeros((0, 3, 3))
        self._triangles = [(j, t) for j, t in triangles if j != cam_frame.parentJoint]
        unit = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
        self._corners = [t.reshape(-1, 3).min(0) + unit * np.ptp(t.reshape(-1, 3), 0) for _, t in self._triangles]
        self._object_world = _object_points(scene, spacing) if scene is not None else np.zeros((0, 3))
        self._data = robot.model.createData()

    def _grid(self, resolution: tuple[int, int]) -> "_Grid":
        resolution = (int(resolution[0]), int(resolution[1]))
        if resolution not in self._grids:
            self._grids[resolution] = _Grid.of(self.intrinsics, resolution)
        return self._grids[resolution]

    # ---------------------------------------------------------------- pieces
    def _camera_triangles(self, q: np.ndarray, camera_to_world: np.ndarray, g: "_Grid") -> np.ndarray:
        """The arm's triangles ``(T, 3, 3)`` in the camera frame, clipped by the near plane
        (the links whose bounding box lies beside grid ``g``'s view left out)."""
        pin.forwardKinematics(self.robot.model, self._data, np.asarray(q, float))
        world_to_camera = np.linalg.inv(np.asarray(camera_to_world, float)) @ self.robot.base_to_world
        tris = []
        for (joint, t), corners in zip(self._triangles, self._corners):
            M = world_to_camera @ self._data.oMi[joint].homogeneous
            x, y, z = (corners @ M[:3, :3].T + M[:3, 3]).T
            # the bounding box wholly behind the near plane or beside the view: nothing to draw
            if (np.all(z < self.near) or np.all(x < -g.cx * z / g.fx) or np.all(x > (g.w - g.cx) * z / g.fx)
                    or np.all(y < -g.cy * z / g.fy) or np.all(y > (g.h - g.cy) * z / g.fy)):
                continue
            tris.append(t @ M[:3, :3].T + M[:3, 3])
        moving = self._clip(np.concatenate(tris)) if tris else np.zeros((0, 3, 3))
        return np.concatenate([self._rigid, moving]) if len(self._rigid) else moving

    def _clip(self, P: np.ndarray) -> np.ndarray:
        """Triangles ``(T, 3, 3)`` in the camera frame cut by the near plane: those wholly
        in front kept, those across it clipped (into one or two triangles)."""
        front = P[..., 2] >= self.near
        n_front = front.sum(1)
        whole = P[n_front == 3]
        out = [whole]
        crossing = (n_front > 0) & (n_front < 3)
        for tri, f in zip(P[crossing], front[crossing]):
            poly = []  # Sutherland-Hodgman against z = near
            for i in range(3):
                a, b = tri[i], tri[(i + 1) % 3]
                fa, fb = f[i], f[(i + 1) % 3]
                if fa:
                    poly.append(a)
                if fa != fb:
                    s = (self.near - a[2]) / (b[2] - a[2])
                    poly.append(a + s * (b - a))
            out += [np.stack([poly[0], poly[k], poly[k + 1]])[None] for k in range(1, len(poly) - 1)]
        return np.concatenate(out) if len(out) > 1 else whole

    @staticmethod
    def _arm_depth(tris: np.ndarray, g: "_Grid") -> np.ndarray:
        """Nearest arm depth [m] at each pixel of grid ``g`` ``(h·w,)`` (inf where none)."""
        depth = np.full(g.h * g.w, np.inf)
        if len(tris) == 0:
            return depth
        z = tris[..., 2]
        uv = np.stack([g.fx * tris[..., 0] / z + g.cx, g.fy * tris[..., 1] / z + g.cy], -1)  # (T, 3, 2)
        lo, hi = uv.min(1), uv.max(1)
        keep = (hi[:, 0] >= 0) & (lo[:, 0] <= g.w) & (hi[:, 1] >= 0) & (lo[:, 1] <= g.h)
        uv, z = uv[keep], z[keep]
        a, b, c = uv[:, 0], uv[:, 1], uv[:, 2]
        area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
        ok = np.abs(area) > 1e-12
        a, b, c, z, area = a[ok], b[ok], c[ok], z[ok], area[ok]
        inv_z = 1.0 / z
        for s in range(0, len(a), 256):  # (P, 256) at a time, P the pixels in the chunk's bounding box
            sl = slice(s, s + 256)
            u0, v0 = np.floor(np.minimum(np.minimum(a[sl], b[sl]), c[sl]).min(0)).astype(int)
            u1, v1 = np.ceil(np.maximum(np.maximum(a[sl], b[sl]), c[sl]).max(0)).astype(int)
            u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, g.w), min(v1, g.h)
            if u0 >= u1 or v0 >= v1:
                continue
            index = (np.arange(v0, v1)[:, None] * g.w + np.arange(u0, u1)[None, :]).ravel()
            px = g.pixels[index]

            def edge(p0, p1):
                return ((p1[None, :, 0] - p0[None, :, 0]) * (px[:, None, 1] - p0[None, :, 1])
                        - (p1[None, :, 1] - p0[None, :, 1]) * (px[:, None, 0] - p0[None, :, 0]))
            w0 = edge(b[sl], c[sl]) / area[None, sl]
            w1 = edge(c[sl], a[sl]) / area[None, sl]
            w2 = 1.0 - w0 - w1
            inside = (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
            if not inside.any():
                continue
            iz = w0 * inv_z[None, sl, 0] + w1 * inv_z[None, sl, 1] + w2 * inv_z[None, sl, 2]
            d = np.where(inside, 1.0 / np.maximum(iz, 1e-12), np.inf).min(1)
            depth[index] = np.minimum(depth[index], d)
        return depth

    def _object_depth(self, camera_to_world: np.ndarray, g: "_Grid") -> np.ndarray:
        """Nearest object depth [m] at each pixel of grid ``g`` ``(h·w,)`` (inf where none)."""
        T = np.linalg.inv(np.asarray(camera_to_world, float))
        P = self._object_world @ T[:3, :3].T + T[:3, 3]
        P = P[P[:, 2] >= self.near]
        u = np.floor(g.fx * P[:, 0] / P[:, 2] + g.cx).astype(int)
        v = np.floor(g.fy * P[:, 1] / P[:, 2] + g.cy).astype(int)
        ok = (u >= 0) & (u < g.w) & (v >= 0) & (v < g.h)
        depth = np.full(g.h * g.w, np.inf)
        np.minimum.at(depth, v[ok] * g.w + u[ok], P[ok, 2])
        return depth

    # ------------------------------------------------------------------ verbs
    def arm_masks(self, q: np.ndarray, camera_to_world: np.ndarray, resolution: tuple[int, int]) -> np.ndarray:
        """``(M, h, w)`` bool: the pixels of a ``resolution`` grid (the camera's image
        scaled to it, tested at pixel centres) the arm covers, for configurations
        ``q (M, nq)`` at camera poses ``camera_to_world (M, 4, 4)``."""
        q = np.atleast_2d(np.asarray(q, float))
        T = np.asarray(camera_to_world, float).reshape(-1, 4, 4)
        g = self._grid(resolution)
        if len(q) == 0:
            return np.zeros((0, g.h, g.w), bool)
        return np.stack([np.isfinite(self._arm_depth(self._camera_triangles(qi, Ti, g), g)).reshape(g.h, g.w)
                         for qi, Ti in zip(q, T)])

    def masks(self, q: np.ndarray, camera_to_world: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(arm, object)`` bool masks ``(h, w)``: pixels the arm covers, and the object's
        pixels the arm does not hide. ``camera_to_world`` defaults to the FK pose at ``q``."""
        T = self.robot.camera_pose(q) if camera_to_world is None else np.asarray(camera_to_world, float)
        g = self._grid(self.resolution)
        arm = self._arm_depth(self._camera_triangles(q, T, g), g)
        obj = self._object_depth(T, g)
        return np.isfinite(arm).reshape(g.h, g.w), (np.isfinite(obj) & ~(arm < obj)).reshape(g.h, g.w)

    def measure(self, q: np.ndarray, camera_to_world: np.ndarray | None = None) -> Occlusion:
        """The arm's shares of the view from ``q`` (``camera_to_world`` defaults to its FK pose)."""
        T = self.robot.camera_pose(q) if camera_to_world is None else np.asarray(camera_to_world, float)
        g = self._grid(self.resolution)
        arm = self._arm_depth(self._camera_triangles(q, T, g), g)
        obj = self._object_depth(T, g)
        seen = np.isfinite(obj)
        hidden = float(np.mean(arm[seen] < obj[seen])) if seen.any() else 0.0
        return Occlusion(float(np.mean(np.isfinite(arm))), hidden)


@dataclass(frozen=True, eq=False)
class _Grid:
    """A pixel grid ``(h, w)``: the camera's intrinsics scaled to it, and its pixel centres ``(h·w, 2)``."""

    h: int
    w: int
    fx: float
    fy: float
    cx: float
    cy: float
    pixels: np.ndarray

    @classmethod
    def of(cls, K: Intrinsics, resolution: tuple[int, int]) -> "_Grid":
        h, w = resolution
        sx, sy = w / K.width, h / K.height
        v, u = np.mgrid[0:h, 0:w]
        return cls(h, w, K.fx * sx, K.fy * sy, K.cx * sx, K.cy * sy, np.stack([u.ravel() + 0.5, v.ravel() + 0.5], -1))


def drop_occluded(candidates: list, occlusion: ArmOcclusion, max_hidden: float | None = None,
                  max_image: float | None = None) -> tuple[list, dict[int, Occlusion]]:
    """The reachable ``candidates`` (:class:`arm_nbv.reach.ReachResult`) where the arm
    hides at most ``max_hidden`` of the object and covers at most ``max_image`` of the
    image (None: no bound), and every candidate's :class:`Occlusion` by its ``index``.
    When none qualifies, the one the arm covers least (hidden share, then image share)
    alone: a step always has a view."""
    found = {c.index: occlusion.measure(c.q, c.camera_to_world) for c in candidates}

    def ok(o: Occlusion) -> bool:
        return ((max_hidden is None or o.hidden_fraction <= max_hidden)
                and (max_image is None or o.arm_fraction <= max_image))

    kept = [c for c in candidates if ok(found[c.index])]
    if not kept and candidates:
        kept = [min(candidates, key=lambda c: (found[c.index].hidden_fraction, found[c.index].arm_fraction))]
    return kept, found
