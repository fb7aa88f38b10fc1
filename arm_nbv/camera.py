"""Pinhole cameras in the OpenCV convention.

Poses are ``camera_to_world`` 4×4 homogeneous matrices; camera axes are OpenCV's:
x right, y down, z forward (the optical axis). Pixel ``(u, v)`` has its centre at
``(u + 0.5, v + 0.5)`` in the continuous image coordinates used by ``K``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Intrinsics", "as_intrinsics", "look_at", "rotation_about_z", "rays", "project", "invert_pose"]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of an image of ``width`` × ``height`` pixels."""

    width: int  # [px]
    height: int  # [px]
    fx: float  # [px]
    fy: float  # [px]
    cx: float  # [px] principal point, continuous coordinates (image centre = width / 2)
    cy: float  # [px]

    @classmethod
    def from_fov(cls, width: int, height: int, fov_deg: float) -> "Intrinsics":
        """Square pixels with vertical field of view ``fov_deg`` [deg], centred principal point."""
        if not 0.0 < fov_deg < 180.0:
            raise ValueError(f"field of view must be in (0, 180) degrees, got {fov_deg}")
        f = 0.5 * height / math.tan(math.radians(fov_deg) / 2.0)
        return cls(width, height, f, f, width / 2.0, height / 2.0)

    @property
    def K(self) -> np.ndarray:
        """The 3×3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def fov_y_deg(self) -> float:
        """Vertical field of view [deg]."""
        return math.degrees(2.0 * math.atan(0.5 * self.height / self.fy))

    def scaled(self, width: int, height: int) -> "Intrinsics":
        """The same camera resampled to ``width`` × ``height`` pixels."""
        sx, sy = width / self.width, height / self.height
        return Intrinsics(width, height, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy)

    def to_dict(self) -> dict:
        return {"width": self.width, "height": self.height, "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}


def as_intrinsics(value, width: int | None = None, height: int | None = None) -> Intrinsics:
    """``value`` as :class:`Intrinsics`: an :class:`Intrinsics` as it is, a dict of its
    fields (:meth:`Intrinsics.to_dict`), or, when the ``width`` × ``height`` of the images
    is given, their 3×3 pinhole camera matrix ``K`` [px] (no skew).

    Raises:
        TypeError: for anything else (the message says what is accepted).
    """
    if isinstance(value, Intrinsics):
        return value
    if isinstance(value, dict):
        try:
            return Intrinsics(**value)
        except TypeError:
            raise TypeError(f"intrinsics given as a dict need exactly the keys width, height, fx, fy, cx, cy; "
                            f"got {', '.join(map(str, value))}") from None
    if width is not None and height is not None and not isinstance(value, (str, bytes)):
        try:
            K = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            K = np.zeros(0)
        if K.shape == (3, 3) and np.all(np.isfinite(K)) and K[0, 0] > 0 and K[1, 1] > 0 \
                and np.allclose(K[2], [0, 0, 1]) and K[1, 0] == 0 and K[0, 1] == 0:
            return Intrinsics(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))
    matrix = " or a 3×3 pinhole matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels" if width is not None else ""
    raise TypeError(f"intrinsics must be an arm_nbv.camera.Intrinsics (or a dict of its fields){matrix}, "
                    f"got {type(value).__name__}")


def rotation_about_z(angle: float) -> np.ndarray:
    """3×3 rotation by ``angle`` [rad] about the z axis."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def look_at(eye: np.ndarray, target: np.ndarray, roll: float = 0.0, up: np.ndarray | None = None) -> np.ndarray:
    """``camera_to_world`` of a camera at ``eye`` [m] whose optical axis passes through ``target``.

    With ``roll = 0`` the image's "up" (−y) is the projection of ``up`` (world +z by
    default); ``roll`` [rad] then rotates the camera about its optical axis (positive
    turns the image x axis towards its y axis). Looking straight along ``up`` the
    world x axis is used instead as the reference.
    """
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    norm = np.linalg.norm(z)
    if norm < 1e-12:
        raise ValueError("look_at: eye and target coincide")
    z /= norm
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=float)
    x = np.cross(z, up)  # right = forward × up (for y down)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
        if np.linalg.norm(x) < 1e-9:
            x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z], axis=1) @ rotation_about_z(roll)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = eye
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4×4 transform (or a stack ``(..., 4, 4)``)."""
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ t[..., None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def rays(camera_to_world: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """World-frame rays through every pixel centre.

    Returns:
        origins ``(H, W, 3)`` [m] and unit directions ``(H, W, 3)``.
    """
    u, v = np.meshgrid(np.arange(intrinsics.width) + 0.5, np.arange(intrinsics.height) + 0.5)
    d_cam = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy, np.ones_like(u)], -1)
    d_world = d_cam @ camera_to_world[:3, :3].T
    d_world /= np.linalg.norm(d_world, axis=-1, keepdims=True)
    origins = np.broadcast_to(camera_to_world[:3, 3], d_world.shape).copy()
    return origins, d_world


def project(points_world: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Project world points ``(N, 3)`` [m] into the image.

    Returns:
        pixel coordinates ``(N, 2)`` (continuous, ``u`` then ``v``) and depth along the
        optical axis ``(N,)`` [m] (negative behind the camera).
    """
    world_to_camera = invert_pose(camera_to_world)
    p = points_world @ world_to_camera[:3, :3].T + world_to_camera[:3, 3]
    z = p[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.stack([intrinsics.fx * p[:, 0] / z + intrinsics.cx, intrinsics.fy * p[:, 1] / z + intrinsics.cy], -1)
    return uv, z
