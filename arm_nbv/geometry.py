"""Small rigid-transform helpers and the obstacle value types shared by every stage.

Obstacles are described once (by the scene) and turned into coal shapes for planning
and into PyBullet bodies for simulation, so both see the same geometry.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["Pose", "Box", "Mesh", "Obstacle", "pose_matrix", "angle_between_rotations"]


@dataclass(frozen=True)
class Pose:
    """A rigid transform written as translation [m] and roll-pitch-yaw [deg] (YAML-friendly).

    ``rpy_deg`` is extrinsic x-y-z (URDF convention): R = Rz(yaw) Ry(pitch) Rx(roll).
    """

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [m]
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)  # [deg]

    @property
    def matrix(self) -> np.ndarray:
        return pose_matrix(self.xyz, np.radians(self.rpy_deg))


def pose_matrix(xyz, rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """4×4 transform from translation [m] and URDF roll-pitch-yaw [rad]."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()
    T[:3, 3] = xyz
    return T


def angle_between_rotations(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Geodesic angle [rad] between two rotation matrices."""
    cos = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


def _as_pose_tuple(T) -> tuple[float, ...]:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"an obstacle pose must be a 4×4 matrix, got shape {T.shape}")
    return tuple(float(v) for v in T.ravel())


def _check_clearance(obstacle) -> None:
    if not 0.0 <= obstacle.clearance < 1.0:
        raise ValueError(f"obstacle '{obstacle.name}' clearance must be in [0, 1) m, got {obstacle.clearance}")


@dataclass(frozen=True)
class Box:
    """An axis-aligned (in its own frame) box obstacle.

    ``object_to_world`` is the pose of the box centre in the world frame; ``clearance``
    [m] is how far the arm must stay from it (closer counts as a collision).
    """

    name: str
    size: tuple[float, float, float]  # [m] full edge lengths
    object_to_world: tuple[float, ...] = field(default_factory=lambda: _as_pose_tuple(np.eye(4)))
    color: tuple[float, float, float, float] = (0.6, 0.45, 0.3, 1.0)
    clearance: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "object_to_world", _as_pose_tuple(np.reshape(self.object_to_world, (4, 4))))
        if any(s <= 0 for s in self.size):
            raise ValueError(f"box '{self.name}' must have positive size, got {self.size}")
        _check_clearance(self)

    @property
    def pose(self) -> np.ndarray:
        return np.reshape(self.object_to_world, (4, 4))


@dataclass(frozen=True)
class Mesh:
    """A triangle-mesh obstacle loaded from a file (``.obj``, ``.stl``, ``.dae``).

    The vertices are multiplied by ``scale`` in the mesh frame, then placed by
    ``object_to_world``; ``clearance`` [m] is how far the arm must stay from it.
    """

    name: str
    path: str
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    object_to_world: tuple[float, ...] = field(default_factory=lambda: _as_pose_tuple(np.eye(4)))
    clearance: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "object_to_world", _as_pose_tuple(np.reshape(self.object_to_world, (4, 4))))
        _check_clearance(self)

    @property
    def pose(self) -> np.ndarray:
        return np.reshape(self.object_to_world, (4, 4))


Obstacle = Box | Mesh
