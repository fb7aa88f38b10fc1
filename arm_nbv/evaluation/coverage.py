"""Surface coverage: the share of an object's surface that the collected images saw.

A judge that is not the network. Points are sampled on the object's meshes (every part of
every object of the scene, as the simulator places it), uniformly in area, each with its
face normal. A point is *seen* by an image when

1. it projects inside the image, in front of the camera;
2. the simulator's depth at its pixel does not put another surface in front of it: the
   point's depth along the optical axis ``z`` is at most ``depth + tolerance``, where the
   tolerance is ``depth_tolerance`` plus what one pixel's footprint spans in depth at the
   largest incidence allowed, ``z / f * tan(max_incidence)`` [m] (a point on a slanted
   face and the pixel centre it falls in are up to that far apart in depth);
3. the camera is within ``max_incidence_deg`` (75°) of the point's normal. Normals are taken
   without sign (a mesh's winding need not be consistent); the depth test already rules
   out the back of a surface.

Coverage after ``n`` images is the area share of points seen by at least one of the first
``n``. It uses the meshes and the captures (depth, pose, intrinsics) alone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..camera import Intrinsics, project

__all__ = ["SurfaceSamples", "sample_surface", "sample_scene_surface", "seen_points", "coverage_curve"]


@dataclass(frozen=True, eq=False)
class SurfaceSamples:
    """Points on a surface, uniform in area."""

    points: np.ndarray
    """``(P, 3)`` world positions [m]."""
    normals: np.ndarray
    """``(P, 3)`` unit normals of the faces the points lie on (sign arbitrary)."""

    def __len__(self) -> int:
        return len(self.points)


def sample_surface(vertices: np.ndarray, faces: np.ndarray, count: int, rng: np.random.Generator) -> SurfaceSamples:
    """``count`` points uniform in area on the triangles ``faces (F, 3)`` of ``vertices (V, 3)`` [m]."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, int)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    cross = np.cross(b - a, c - a)
    double_area = np.linalg.norm(cross, axis=1)
    keep = double_area > 1e-16
    if not keep.any():
        raise ValueError("the mesh has no triangle of positive area")
    a, b, c, cross, double_area = a[keep], b[keep], c[keep], cross[keep], double_area[keep]
    face = rng.choice(len(a), size=int(count), p=double_area / double_area.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)  # uniform on a triangle: (1 - √r1) a + √r1 (1 - r2) b + √r1 r2 c
    points = (1 - s)[:, None] * a[face] + (s * (1 - r2))[:, None] * b[face] + (s * r2)[:, None] * c[face]
    normals = cross[face] / double_area[face, None]
    return SurfaceSamples(points, normals)


def _part_triangles(part) -> tuple[np.ndarray, np.ndarray]:
    """World-frame ``(vertices, faces)`` of one :class:`arm_nbv.scene.ObjectPart`, placed as
    the simulator places it (mesh file × scale, then the part's pose)."""
    import trimesh

    from ..scene import primitive_mesh_path

    if part.kind == "box":
        mesh = trimesh.creation.box(extents=np.asarray(part.size, float))
        verts = np.asarray(mesh.vertices, float)
    else:
        path, scale = (part.path, part.scale) if part.kind == "mesh" else (str(primitive_mesh_path(part.kind)), part.size)
        mesh = trimesh.load(path, force="mesh", process=False)
        verts = np.asarray(mesh.vertices, float) * np.asarray(scale, float)
    pose = part.pose
    return verts @ pose[:3, :3].T + pose[:3, 3], np.asarray(mesh.faces, int)


def sample_scene_surface(scene, count: int, rng: np.random.Generator) -> SurfaceSamples:
    """``count`` points uniform in area over every object part of ``scene``
    (:class:`arm_nbv.scene.Scene`; the furniture is not part of the object)."""
    verts, faces, offset = [], [], 0
    for part in scene.parts:
        v, f = _part_triangles(part)
        verts.append(v)
        faces.append(f + offset)
        offset += len(v)
    if not verts:
        raise ValueError(f"scene '{scene.name}' has no object parts to cover")
    return sample_surface(np.concatenate(verts), np.concatenate(faces), count, rng)


def seen_points(samples: SurfaceSamples, depth: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics,
                max_incidence_deg: float = 75.0, depth_tolerance: float = 0.002) -> np.ndarray:
    """``(P,)`` bool: which sample points the image with ``depth (H, W)`` [m] (simulator
    depth along the optical axis) at ``camera_to_world`` saw (see the module docstring)."""
    depth = np.asarray(depth, float)
    h, w = depth.shape
    if (h, w) != (intrinsics.height, intrinsics.width):
        raise ValueError(f"depth of shape {depth.shape} does not match the camera ({intrinsics.height}, "
                         f"{intrinsics.width})")
    uv, z = project(samples.points, np.asarray(camera_to_world, float), intrinsics)
    col = np.floor(uv[:, 0])
    row = np.floor(uv[:, 1])
    inside = (z > 0) & (col >= 0) & (col < w) & (row >= 0) & (row < h)
    out = np.zeros(len(samples), bool)
    idx = np.flatnonzero(inside)
    if len(idx) == 0:
        return out
    d = depth[row[idx].astype(int), col[idx].astype(int)]
    tan_max = math.tan(math.radians(max_incidence_deg))
    tolerance = depth_tolerance + z[idx] / min(intrinsics.fx, intrinsics.fy) * tan_max
    unoccluded = (d > 0) & (z[idx] <= d + tolerance)
    to_camera = np.asarray(camera_to_world, float)[:3, 3] - samples.points[idx]
    cos_incidence = np.abs(np.sum(to_camera * samples.normals[idx], axis=1)) / np.linalg.norm(to_camera, axis=1)
    facing = cos_incidence >= math.cos(math.radians(max_incidence_deg)) - 1e-12
    out[idx] = unoccluded & facing
    return out


def coverage_curve(samples: SurfaceSamples, depths: Sequence[np.ndarray], camera_to_world: Sequence[np.ndarray],
                   intrinsics: Intrinsics, points: Sequence[int], max_incidence_deg: float = 75.0) -> list[float]:
    """Coverage (share of ``samples`` seen by at least one of the first ``n`` images) for
    each ``n`` in ``points``; ``depths`` and ``camera_to_world`` are the images' in the
    order they were taken."""
    if len(depths) != len(camera_to_world):
        raise ValueError(f"{len(depths)} depth images for {len(camera_to_world)} poses")
    if any(n > len(depths) or n < 0 for n in points) or list(points) != sorted(points):
        raise ValueError(f"points {list(points)} must be increasing and at most the {len(depths)} images")
    seen = np.zeros(len(samples), bool)
    out, done = [], 0
    for n in points:
        for k in range(done, n):
            seen |= seen_points(samples, depths[k], camera_to_world[k], intrinsics, max_incidence_deg)
        done = max(done, n)
        out.append(float(seen.mean()))
    return out
