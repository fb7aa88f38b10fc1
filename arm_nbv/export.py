"""``transforms.json`` for offline NeRF training (the paper's third experiment).

The file follows the convention instant-ngp and nerfstudio both read (the original NeRF
"Blender" format with per-camera intrinsics):

- ``transform_matrix`` is camera-to-world in **OpenGL camera axes** (x right, y up,
  z backward): the OpenCV pose of arm-nbv times ``diag(1, -1, -1, 1)``. World frame
  and units are arm-nbv's: robot base at the origin, z up, metres.
- Intrinsics at the top level: ``fl_x``, ``fl_y``, ``cx``, ``cy`` [px], ``w``, ``h`` [px],
  ``camera_angle_x``/``camera_angle_y`` [rad], ``camera_model: OPENCV`` with zero distortion.
- ``frames[i]``: ``file_path`` (relative to the file), ``transform_matrix``,
  ``depth_file_path`` (16-bit PNG in millimetres; nerfstudio's default
  ``depth_unit_scale_factor`` of 1e-3 reads it as metres), and ``mask_path``, nerfstudio's
  mask: an 8-bit grey PNG, 0 on the arm (pixels nerfstudio leaves out of training),
  non-zero elsewhere (128 the rest of the scene, 255 the object).
- For instant-ngp, which expects the object inside the unit cube around (0.5, 0.5, 0.5):
  ``scale`` and ``offset`` map the object's bounding sphere (centre, radius) to a sphere of
  radius 0.4 about that point, and ``aabb_scale: 1``. nerfstudio ignores these keys and
  recentres and rescales the poses itself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .camera import Intrinsics

__all__ = ["OPENCV_TO_OPENGL", "opencv_to_opengl", "transforms_json"]

OPENCV_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])
"""Right-multiply an OpenCV camera_to_world to get the OpenGL one (and vice versa)."""


def opencv_to_opengl(camera_to_world: np.ndarray) -> np.ndarray:
    """OpenCV-axes pose(s) ``(..., 4, 4)`` → OpenGL-axes pose(s) (NeRF convention)."""
    return np.asarray(camera_to_world, float) @ OPENCV_TO_OPENGL


def transforms_json(intrinsics: Intrinsics, frames: Sequence[dict], object_center: Sequence[float] | None = None,
                    object_radius: float | None = None) -> dict:
    """The ``transforms.json`` document.

    Args:
        intrinsics: The camera of every frame.
        frames: One mapping per image with ``file_path``, ``camera_to_world`` (4×4,
            OpenCV axes) and optionally ``depth_file_path`` and ``mask_path``.
        object_center: Centre [m] of the object's bounding sphere (for instant-ngp's
            ``scale``/``offset``).
        object_radius: Its radius [m].
    """
    doc: dict = {
        "camera_model": "OPENCV",
        "fl_x": float(intrinsics.fx),
        "fl_y": float(intrinsics.fy),
        "cx": float(intrinsics.cx),
        "cy": float(intrinsics.cy),
        "w": int(intrinsics.width),
        "h": int(intrinsics.height),
        "k1": 0.0, "k2": 0.0, "p1": 0.0, "p2": 0.0,
        "camera_angle_x": 2.0 * math.atan(0.5 * intrinsics.width / intrinsics.fx),
        "camera_angle_y": 2.0 * math.atan(0.5 * intrinsics.height / intrinsics.fy),
        "aabb_scale": 1,
    }
    if object_center is not None and object_radius is not None and object_radius > 0:
        scale = 0.4 / float(object_radius)
        doc["scale"] = scale
        doc["offset"] = [float(0.5 - scale * c) for c in object_center]
    out = []
    for f in frames:
        entry = {
            "file_path": f["file_path"],
            "transform_matrix": opencv_to_opengl(np.asarray(f["camera_to_world"], float)).tolist(),
        }
        if f.get("depth_file_path"):
            entry["depth_file_path"] = f["depth_file_path"]
        if f.get("mask_path"):
            entry["mask_path"] = f["mask_path"]
        out.append(entry)
    doc["frames"] = out
    return doc
