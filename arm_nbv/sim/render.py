"""Rendering a PyBullet client from an OpenCV camera pose: RGB, metric depth, segmentation.

The camera is a pinhole in arm-nbv's convention (``camera_to_world``, OpenCV axes,
:class:`arm_nbv.camera.Intrinsics`); it is converted to OpenGL's view and projection
matrices here, and the z-buffer is linearised into metric depth along the optical axis.
Renders use PyBullet's software TinyRenderer, which works in DIRECT mode without a
display and gives the same pixels everywhere.

Lighting is fixed (:data:`LIGHTING`): one directional light from above, behind the robot
and to its left, white, with ambient 0.6, diffuse 0.35, specular 0.05 and no shadows, so
that every view of a scene is lit the same way and colours stay close to the materials'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pybullet as p

from ..camera import Intrinsics
from ..errors import InputError
from ..validation import check_pose_array

__all__ = ["Lighting", "LIGHTING", "render_view", "view_matrix", "projection_matrix", "linearize_depth"]



@dataclass(frozen=True)
class Lighting:
    """TinyRenderer's light (one directional light, Phong shading)."""

    direction: tuple[float, float, float] = (-0.4, 0.3, 1.0)
    """Direction towards the light, world frame (unnormalised)."""
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """RGB of the light."""
    ambient: float = 0.6
    """Ambient coefficient."""
    diffuse: float = 0.35
    """Diffuse coefficient."""
    specular: float = 0.05
    """Specular coefficient."""
    shadow: bool = False
    """Cast shadows (about twice the render time)."""


LIGHTING = Lighting()
"""The lighting every arm-nbv render uses unless told otherwise."""


def view_matrix(camera_to_world: np.ndarray) -> list[float]:
    """PyBullet's (column-major, OpenGL) view matrix of an OpenCV ``camera_to_world``."""
    T = np.asarray(camera_to_world, float)
    R = T[:3, :3] * np.array([1.0, -1.0, -1.0])  # OpenGL camera axes in the world
    world_to_gl = np.eye(4)
    world_to_gl[:3, :3] = R.T
    world_to_gl[:3, 3] = -R.T @ T[:3, 3]
    return world_to_gl.T.ravel().tolist()


def projection_matrix(intrinsics: Intrinsics, near: float, far: float) -> list[float]:
    """PyBullet's (column-major, OpenGL) projection matrix of pinhole ``intrinsics``.

    Pixel ``(u, v)`` of the OpenCV model lands at the same place of the rendered image
    (row 0 at the top), principal point offsets included.
    """
    W, H = intrinsics.width, intrinsics.height
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * intrinsics.fx / W
    P[1, 1] = 2.0 * intrinsics.fy / H
    P[0, 2] = 1.0 - 2.0 * intrinsics.cx / W
    P[1, 2] = 2.0 * intrinsics.cy / H - 1.0
    P[2, 2] = -(far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = -1.0
    return P.T.ravel().tolist()


def linearize_depth(zbuffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """Metric depth along the optical axis [m] from OpenGL's [0, 1] depth buffer."""
    z = np.asarray(zbuffer, dtype=np.float32)
    return (np.float32(far * near) / (np.float32(far) - np.float32(far - near) * z)).astype(np.float32, copy=False)


def render_view(client_id: int, camera_to_world: np.ndarray, intrinsics: Intrinsics, near: float = 0.02,
                far: float = 3.0, lighting: Lighting = LIGHTING) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render what a camera at ``camera_to_world`` sees in PyBullet client ``client_id``.

    Args:
        client_id: A connected PyBullet client.
        camera_to_world: 4×4 pose, OpenCV axes (x right, y down, z forward).
        intrinsics: Image size and pinhole parameters.
        near, far: Clipping distances [m]; nothing beyond ``far`` is drawn (depth = ``far``).
        lighting: The light (fixed by default).

    Returns:
        rgb ``(H, W, 3)`` float32 in [0, 1]; depth ``(H, W)`` float32 [m] along the optical
        axis; seg ``(H, W)`` int32, the body id seen at each pixel (-1 for none).
    """
    if np.shape(camera_to_world) != (4, 4):
        raise InputError("camera_to_world", f"expected one 4×4 matrix, got shape {np.shape(camera_to_world)}")
    camera_to_world = check_pose_array("camera_to_world", camera_to_world)[0]
    W, H = intrinsics.width, intrinsics.height
    _, _, rgba, zbuf, seg = p.getCameraImage(
        W, H,
        viewMatrix=view_matrix(camera_to_world),
        projectionMatrix=projection_matrix(intrinsics, near, far),
        lightDirection=list(lighting.direction),
        lightColor=list(lighting.color),
        lightAmbientCoeff=lighting.ambient,
        lightDiffuseCoeff=lighting.diffuse,
        lightSpecularCoeff=lighting.specular,
        shadow=int(lighting.shadow),
        renderer=p.ER_TINY_RENDERER,
        physicsClientId=client_id,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(H, W, 4)[..., :3] * np.float32(1.0 / 255.0)
    depth = linearize_depth(np.asarray(zbuf, dtype=np.float32).reshape(H, W), near, far)
    seg = np.asarray(seg, dtype=np.int32).reshape(H, W)
    return rgb, depth, seg
