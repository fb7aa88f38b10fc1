"""The hemisphere action space of NeU-NBV: where the camera may look at the object from.

A view is a camera on a sphere of radius ``radius`` [m] around the object centre, above a
minimum elevation, whose optical axis passes through the centre. Its *direction* is the
unit vector from the centre to the camera. Two samplers follow the paper:

- :func:`sample_global`: directions uniform (in area) over the allowed zone of the
  sphere, used to initialise a mission;
- :func:`sample_local`: directions uniform over the part of that zone whose angle to the
  current view lies in ``[min_angle, max_angle]`` (the paper: at most 60°).

Samples are ``camera_to_world`` poses (OpenCV axes) with roll 0, i.e. the image "up" is
the projection of world +z (see :func:`arm_nbv.camera.look_at`). Roll about the optical
axis does not change what the view sees; the reachability filter picks it
(:mod:`arm_nbv.reach`) and records the one it used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import look_at
from .errors import ArmNbvError

__all__ = [
    "Hemisphere",
    "sample_global",
    "sample_local",
    "view_direction",
    "view_pose",
    "angular_distance",
    "elevation",
    "NoViewsError",
]


class NoViewsError(ArmNbvError, ValueError):
    """No direction satisfies the elevation band and the angular-change bounds together.

    Attributes:
        hemisphere: The hemisphere sampled.
        min_angle_deg, max_angle_deg: The angular-change bounds asked for [deg].
    """

    def __init__(self, hemisphere: "Hemisphere", min_angle_deg: float, max_angle_deg: float, detail: str):
        self.hemisphere = hemisphere
        self.min_angle_deg = min_angle_deg
        self.max_angle_deg = max_angle_deg
        super().__init__(detail)


@dataclass(frozen=True)
class Hemisphere:
    """The sphere zone views are taken from (world frame)."""

    center: tuple[float, float, float]
    """Centre of the object, which every view looks at [m]."""
    radius: float
    """Distance from the centre to the camera [m]."""
    min_elevation_deg: float
    """Lowest allowed elevation of the camera above the horizontal plane through the centre [deg]."""
    max_elevation_deg: float = 90.0
    """Highest allowed elevation [deg] (90 = straight above the centre)."""

    def __post_init__(self):
        center = tuple(float(c) for c in np.asarray(self.center, float).reshape(-1))
        if len(center) != 3:
            raise ValueError(f"hemisphere centre must have 3 coordinates, got {self.center!r}")
        object.__setattr__(self, "center", center)
        if not (self.radius > 0 and math.isfinite(self.radius)):
            raise ValueError(f"hemisphere radius must be a positive number of metres, got {self.radius!r}")
        if not -90.0 <= self.min_elevation_deg <= self.max_elevation_deg <= 90.0:
            raise ValueError(
                "hemisphere elevations must satisfy -90 <= min_elevation_deg <= max_elevation_deg <= 90, "
                f"got min {self.min_elevation_deg}, max {self.max_elevation_deg}"
            )

    @property
    def center_array(self) -> np.ndarray:
        """The centre as a ``(3,)`` array [m]."""
        return np.array(self.center)

    def contains_direction(self, direction: np.ndarray, tol_deg: float = 1e-6) -> np.ndarray:
        """Whether unit direction(s) ``(..., 3)`` lie within the elevation band."""
        el = np.degrees(elevation(direction))
        return (el >= self.min_elevation_deg - tol_deg) & (el <= self.max_elevation_deg + tol_deg)


def elevation(direction: np.ndarray) -> np.ndarray:
    """Elevation [rad] of direction(s) ``(..., 3)`` above the horizontal plane."""
    d = np.asarray(direction, float)
    return np.arcsin(np.clip(d[..., 2] / np.linalg.norm(d, axis=-1), -1.0, 1.0))


def view_pose(hemisphere: Hemisphere, direction: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """``camera_to_world`` of the view in ``direction`` (unit, from the centre), ``roll`` [rad]."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    c = hemisphere.center_array
    return look_at(c + hemisphere.radius * d, c, roll=roll)


def view_direction(camera_to_world: np.ndarray, hemisphere: Hemisphere) -> np.ndarray:
    """Unit vector(s) ``(..., 3)`` from the hemisphere centre to the camera(s) ``(..., 4, 4)``."""
    T = np.asarray(camera_to_world, float)
    v = T[..., :3, 3] - hemisphere.center_array
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(n < 1e-12):
        raise ValueError("view_direction: the camera is at the hemisphere centre")
    return v / n


def angular_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray | float:
    """Angle [rad] between two views.

    ``a`` and ``b`` are either view directions ``(..., 3)`` or ``camera_to_world`` poses
    ``(..., 4, 4)`` (then their optical axes are compared, which for cameras looking at the
    centre is the angle between their directions); they broadcast against each other.
    """
    a = _as_direction(a)
    b = _as_direction(b)
    cos = np.sum(a * b, axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    # arctan2 of |a×b| and a·b is accurate at small angles where arccos is not.
    sin = np.linalg.norm(np.cross(a, b), axis=-1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1))
    out = np.arctan2(sin, cos)
    return float(out) if np.ndim(out) == 0 else out


def _as_direction(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, float)
    if x.shape[-2:] == (4, 4):
        return x[..., :3, 2]
    if x.shape[-1:] != (3,):
        raise ValueError(f"expected view directions (..., 3) or poses (..., 4, 4), got shape {x.shape}")
    return x


def _poses(hemisphere: Hemisphere, directions: np.ndarray) -> np.ndarray:
    """``(n, 4, 4)`` roll-0 views in unit ``directions`` ``(n, 3)``: :func:`view_pose`, vectorised."""
    d = np.asarray(directions, float).reshape(-1, 3)
    n = len(d)
    c = hemisphere.center_array
    z = -d  # optical axis: from the camera to the centre
    x = np.cross(z, np.array([0.0, 0.0, 1.0]))  # as camera.look_at: right = forward × up
    norm = np.linalg.norm(x, axis=-1)
    vertical = norm < 1e-9
    if np.any(vertical):  # looking straight down (or up): world x is the reference
        x[vertical] = np.cross(z[vertical], np.array([1.0, 0.0, 0.0]))
        norm[vertical] = np.linalg.norm(x[vertical], axis=-1)
    x /= norm[:, None]
    y = np.cross(z, x)
    T = np.zeros((n, 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, y, z
    T[:, :3, 3] = c + hemisphere.radius * d
    T[:, 3, 3] = 1.0
    return T


def sample_global(hemisphere: Hemisphere, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` views uniform in area over the hemisphere's elevation band.

    Returns:
        ``(n, 4, 4)`` ``camera_to_world`` poses, roll 0, looking at the centre.
    """
    if n < 0:
        raise ValueError(f"number of views must be >= 0, got {n}")
    # Area on a sphere is uniform in z = sin(elevation) (Archimedes' hat-box theorem).
    z_lo, z_hi = math.sin(math.radians(hemisphere.min_elevation_deg)), math.sin(math.radians(hemisphere.max_elevation_deg))
    z = rng.uniform(z_lo, z_hi, n)
    phi = rng.uniform(0.0, 2.0 * math.pi, n)
    rho = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    d = np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=-1)
    return _poses(hemisphere, d)


def _orthonormal_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def sample_local(
    hemisphere: Hemisphere,
    current_camera_to_world: np.ndarray,
    n: int,
    rng: np.random.Generator,
    min_angle_deg: float = 0.0,
    max_angle_deg: float = 60.0,
    max_draws: int = 200_000,
) -> np.ndarray:
    """``n`` views whose direction is ``min_angle_deg``..``max_angle_deg`` from the current one.

    Directions are uniform in area over the spherical ring around the current view's
    direction (:func:`view_direction` of ``current_camera_to_world``, which need not lie
    exactly on the sphere), restricted to the elevation band by rejection.

    Returns:
        ``(n, 4, 4)`` ``camera_to_world`` poses, roll 0, looking at the centre.

    Raises:
        NoViewsError: when fewer than ``n`` directions were accepted in ``max_draws``
            draws (the ring and the elevation band barely or do not overlap).
    """
    if n < 0:
        raise ValueError(f"number of views must be >= 0, got {n}")
    if not 0.0 <= min_angle_deg <= max_angle_deg <= 180.0:
        raise ValueError(f"need 0 <= min_angle_deg <= max_angle_deg <= 180, got {min_angle_deg}, {max_angle_deg}")
    d0 = view_direction(current_camera_to_world, hemisphere)
    e1, e2 = _orthonormal_basis(d0)
    c_hi, c_lo = math.cos(math.radians(min_angle_deg)), math.cos(math.radians(max_angle_deg))
    accepted: list[np.ndarray] = []
    count, drawn = 0, 0
    batch = max(64, 4 * n)
    while count < n:
        if drawn >= max_draws:
            raise NoViewsError(
                hemisphere, min_angle_deg, max_angle_deg,
                f"only {count} of {n} views found in {drawn} draws with a view change of {min_angle_deg}..{max_angle_deg}° "
                f"inside elevations {hemisphere.min_elevation_deg}..{hemisphere.max_elevation_deg}°; "
                "widen the angle bounds or the elevation band",
            )
        # Uniform area on the ring: cos(angle) uniform in [cos max, cos min].
        cos_t = rng.uniform(c_lo, c_hi, batch)
        psi = rng.uniform(0.0, 2.0 * math.pi, batch)
        sin_t = np.sqrt(np.clip(1.0 - cos_t * cos_t, 0.0, None))
        d = cos_t[:, None] * d0 + sin_t[:, None] * (np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        d = d[hemisphere.contains_direction(d, tol_deg=0.0)]
        drawn += batch
        if len(d):
            accepted.append(d)
            count += len(d)
    directions = np.concatenate(accepted)[:n] if accepted else np.zeros((0, 3))
    return _poses(hemisphere, directions)
