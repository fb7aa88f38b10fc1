"""Checks of what users hand to arm-nbv: poses, joint vectors, scorer arguments,
command-line values, obstacles.

Every check raises :class:`~arm_nbv.errors.InputError` naming the argument and, where the
mistake can be recognised, what would be right; a module with its own input error (the
motion verbs' ``MotionInputError``, the simulator's ``SimInputError``) passes it as
``error``, a subclass of ``InputError``. Each check has one tolerance, here:
:data:`ROTATION_TOL` for a rotation block, :data:`LIMIT_TOL` for a joint limit.

Joint vectors (:func:`check_q`, :func:`check_joint_vector`) have the robot's number of
joints and are finite; :func:`limit_violation` says which joint is outside its limits.
Camera poses get the most care, because a pose in another convention is still a
valid-looking 4×4 matrix:

* **Rigid.** The rotation block is orthonormal with determinant +1 (a determinant of −1
  is a mirrored frame) and the last row is ``[0, 0, 0, 1]`` (a last *column* of
  ``[0, 0, 0, 1]`` with the translation in the last row is a transposed matrix).
* **Metres.** A camera ``d`` [m] from the robot's base is implausible beyond
  ``PLAUSIBLE_REACH_FACTOR`` times the robot's kinematic reach ``L`` (the sum of its
  joint-to-joint offsets and the camera's offset, an upper bound on how far the camera
  gets from the base). Millimetres put a camera of a table-top scene hundreds of metres
  away, which this catches; a candidate 3 m away is a valid, merely unreachable, request.
* **Looking at the scene.** OpenCV axes: the camera looks along its +z axis. When the
  scene centre ``c`` is known, the angle between +z and ``c − t`` (``t`` the camera
  position) must stay under ``MAX_OFF_AXIS_DEG``. If it does not, the pose is tested in
  the usual other conventions, and the error says which one fits: OpenGL axes (the
  camera looks along −z; OpenCV = OpenGL · diag(1, −1, −1, 1)), a world_to_camera matrix
  (its inverse fits), or both. Without ``c``, the point nearest to every optical axis
  (least squares) must lie in front of the cameras; behind them means the axes point the
  other way, as OpenGL's do.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .camera import as_intrinsics
from .errors import InputError
from .geometry import Box, Mesh

__all__ = ["PLAUSIBLE_REACH_FACTOR", "MAX_OFF_AXIS_DEG", "OPENGL_TO_OPENCV", "ROTATION_TOL", "LIMIT_TOL",
           "check_images", "check_pose_array", "check_poses", "check_poses_look_at", "check_obstacles", "check_q",
           "check_joint_vector", "limit_violation", "check_seed", "check_positive_int", "check_checkpoint_file",
           "check_intrinsics", "check_scene", "check_score_inputs", "robot_reach"]

PLAUSIBLE_REACH_FACTOR = 10.0
"""A camera farther than this many robot reaches from the base is taken for a unit error."""
MAX_OFF_AXIS_DEG = 60.0
"""Largest angle [deg] between a camera's optical axis and the direction to the scene centre."""
OPENGL_TO_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])
"""``camera_to_world_opencv = camera_to_world_opengl @ OPENGL_TO_OPENCV`` (its own inverse)."""
ROTATION_TOL = 1e-4
"""Largest entry of ``|RᵀR − I|`` of a rotation block taken as orthonormal."""
LIMIT_TOL = 1e-9
"""[rad] How far past a joint limit a value still counts as within it (rounding)."""
_LAST_ROW_TOL = 1e-9


# ------------------------------------------------------------------- images
def check_images(images, argument: str = "images") -> np.ndarray:
    """``(N, H, W, 3)`` uint8 in 0..255 or float in [0, 1]; returned as uint8 or float32."""
    try:
        a = np.asarray(images)
    except (TypeError, ValueError) as exc:
        raise InputError(argument, f"not an array of images ({exc})") from None
    if a.ndim != 4 or a.shape[-1] != 3:
        raise InputError(argument, f"expected (N, H, W, 3) RGB images, got shape {a.shape}")
    if a.shape[0] == 0:
        raise InputError(argument, "at least one image taken so far is needed")
    if a.shape[1] == 0 or a.shape[2] == 0:
        raise InputError(argument, f"images of {a.shape[2]}×{a.shape[1]} px hold no pixel")
    if a.dtype == np.uint8:
        return a
    if np.issubdtype(a.dtype, np.integer):
        lo, hi = int(a.min()), int(a.max())
        hint = ("their values fit 0..255: pass images.astype(np.uint8)" if 0 <= lo and hi <= 255
                else f"divide by {np.iinfo(a.dtype).max} for floats in [0, 1]" if a.dtype.kind == "u"
                else "scale them to floats in [0, 1]")
        raise InputError(argument, f"{a.dtype} images (values {lo}..{hi}) are not taken: pass uint8 in 0..255 or "
                         f"floats in [0, 1]; {hint}")
    if not np.issubdtype(a.dtype, np.floating):
        raise InputError(argument, f"{a.dtype} images are not taken: pass uint8 in 0..255 or floats in [0, 1]")
    a = a.astype(np.float32)
    finite = np.isfinite(a)
    if not finite.all():
        raise InputError(argument, f"{int((~finite).sum())} pixel values are NaN or infinite")
    lo, hi = float(a.min()), float(a.max())
    if lo < 0.0 or hi > 1.0:
        hint = "; values up to 255 look like 0..255: divide by 255" if lo >= 0.0 and hi <= 255.0 else ""
        raise InputError(argument, f"float images must lie in [0, 1], these span [{lo:g}, {hi:g}]{hint}")
    return a


# -------------------------------------------------------------------- poses
def robot_reach(robot) -> float:
    """An upper bound [m] on the camera's distance from the robot's base: the sum of the
    offsets between consecutive joints and of the camera from its joint."""
    model = robot.model
    total = sum(float(np.linalg.norm(model.jointPlacements[j].translation)) for j in range(1, model.njoints))
    return total + float(np.linalg.norm(model.frames[robot.camera_frame_id].placement.translation))


def check_pose_array(argument: str, poses, error: type[InputError] = InputError) -> np.ndarray:
    """``(N, 4, 4)`` finite, proper rigid transforms (a single 4×4 is taken as N = 1; an
    empty ``(0, …)`` array as none)."""
    try:
        a = np.asarray(poses, dtype=float)
    except (TypeError, ValueError) as exc:
        raise error(argument, f"expected camera_to_world matrices of shape (N, 4, 4) ({exc})") from None
    if a.ndim == 3 and a.shape[0] == 0:
        return a.reshape(0, 4, 4)
    if a.shape == (4, 4):
        a = a[None]
    if a.ndim != 3 or a.shape[1:] != (4, 4):
        raise error(argument, f"expected camera_to_world matrices of shape (N, 4, 4), got shape {a.shape}")
    finite = np.isfinite(a).all(axis=(1, 2))
    if not finite.all():
        raise error(argument, f"matrix {int(np.argmin(finite))} contains NaN or infinite values")
    R = a[:, :3, :3]
    bad = (np.abs(a[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) > _LAST_ROW_TOL) \
        | (np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2)) > ROTATION_TOL) \
        | (np.linalg.det(R) < 0)
    for i in np.flatnonzero(bad)[:1]:
        _check_rigid(argument, int(i), a[i], error)
    return a


def check_poses(argument: str, poses, robot=None) -> np.ndarray:
    """``(N, 4, 4)`` proper rigid transforms (:func:`check_pose_array`); with ``robot``,
    translations in metres within a plausible distance of its base."""
    a = check_pose_array(argument, poses)
    if robot is not None and len(a):
        base = np.asarray(robot.base_to_world, float)[:3, 3]
        reach = robot_reach(robot)
        limit = PLAUSIBLE_REACH_FACTOR * reach
        dist = np.linalg.norm(a[:, :3, 3] - base, axis=1)
        if dist.max() > limit:
            i = int(np.argmax(dist))
            hint = ("; these look like millimetres: divide the translations by 1000"
                    if dist[i] / 1000.0 <= limit else "")
            raise InputError(argument, f"camera {i} is {dist[i]:.4g} m from the robot's base, which reaches about "
                             f"{reach:.2f} m: translations must be in metres{hint}")
    return a


def _check_rigid(argument: str, i: int, T: np.ndarray, error: type[InputError] = InputError) -> None:
    R = T[:3, :3]
    if np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > _LAST_ROW_TOL:
        transposed = np.abs(T[:, 3] - [0.0, 0.0, 0.0, 1.0]).max() <= _LAST_ROW_TOL
        raise error(argument, f"matrix {i} is not a rigid transform: its last row is {T[3].tolist()}, not "
                    "[0, 0, 0, 1]" + ("; it looks transposed: pass T.T (row-major 4×4, translation in the "
                                      "last column)" if transposed else ""))
    gram = R.T @ R
    err = float(np.abs(gram - np.eye(3)).max())
    if err > ROTATION_TOL:
        scale = np.sqrt(np.clip(np.diag(gram), 0.0, None))
        hint = ""
        if np.all(scale > 0) and np.abs(gram / np.outer(scale, scale) - np.eye(3)).max() <= ROTATION_TOL:
            hint = f"; its columns are orthogonal but scaled by {np.round(scale, 6).tolist()}: remove the scale"
        raise error(argument, f"matrix {i} is not a rigid transform: its rotation block is not orthonormal "
                    f"(|RᵀR − I| = {err:.2g}){hint}")
    if np.linalg.det(R) < 0:
        raise error(argument, f"matrix {i} is a reflection (its rotation block has determinant −1): a "
                    "left-handed camera frame; flip one axis to make it a rotation")


def _off_axis_deg(poses: np.ndarray, center: np.ndarray) -> np.ndarray:
    """Angle [deg] between each camera's +z axis and the direction to ``center``."""
    to_c = center - poses[:, :3, 3]
    n = np.linalg.norm(to_c, axis=1)
    cos = np.einsum("ij,ij->i", poses[:, :3, 2], to_c) / np.maximum(n, 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def check_poses_look_at(argument: str, poses: np.ndarray, scene_center=None) -> None:
    """The cameras of rigid ``poses (N, 4, 4)`` look toward ``scene_center`` (OpenCV axes:
    along +z), or, without it, toward a common point in front of them."""
    if len(poses) == 0:
        return
    if scene_center is None:
        _check_axes_meet_in_front(argument, poses)
        return
    c = np.asarray(scene_center, float).reshape(3)
    off = _off_axis_deg(poses, c)
    if off.max() <= MAX_OFF_AXIS_DEG:
        return
    i = int(np.argmax(off))
    fits = {
        "OpenGL axes: multiply by diag(1, −1, −1, 1) (OpenGL cameras look along −z)": poses @ OPENGL_TO_OPENCV,
        "world_to_camera matrices: pass their inverse": np.linalg.inv(poses),
        "world_to_camera matrices in OpenGL axes: pass inv(T) @ diag(1, −1, −1, 1)":
            np.linalg.inv(poses) @ OPENGL_TO_OPENCV,
    }
    for hint, other in fits.items():
        if _off_axis_deg(other, c).max() <= MAX_OFF_AXIS_DEG:
            raise InputError(argument, f"camera {i} looks {off[i]:.0f}° away from scene_center "
                             f"{np.round(c, 4).tolist()} (OpenCV axes: +z forward, y down); these look like {hint}")
    raise InputError(argument, f"camera {i} looks {off[i]:.0f}° away from scene_center {np.round(c, 4).tolist()} "
                     f"(at most {MAX_OFF_AXIS_DEG:.0f}°; OpenCV axes: +z forward, y down, camera_to_world [m])")


def _nearest_point_to_axes(poses: np.ndarray) -> np.ndarray | None:
    d = poses[:, :3, 2]
    o = poses[:, :3, 3]
    P = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    A, b = P.sum(0), np.einsum("nij,nj->i", P, o)
    if np.linalg.cond(A) > 1e6:  # parallel axes: no common point
        return None
    return np.linalg.solve(A, b)


def _check_axes_meet_in_front(argument: str, poses: np.ndarray) -> None:
    if len(poses) < 2:
        return
    p = _nearest_point_to_axes(poses)
    if p is None:
        return
    depth = np.einsum("ij,ij->i", poses[:, :3, 2], p - poses[:, :3, 3])
    if np.all(depth < 0):
        raise InputError(argument, "the cameras' optical axes meet behind them (OpenCV axes: +z forward); these "
                         "look like OpenGL axes: multiply by diag(1, −1, −1, 1) (OpenGL cameras look along −z)")


# ---------------------------------------------------------------- obstacles
def check_obstacles(obstacles, argument: str = "obstacles") -> tuple:
    """A tuple of :class:`arm_nbv.geometry.Box` / ``Mesh`` values."""
    if obstacles is None:
        return ()
    if isinstance(obstacles, (Box, Mesh)):
        return (obstacles,)
    if isinstance(obstacles, (str, bytes, dict)) or not isinstance(obstacles, (Sequence, set, frozenset)):
        raise InputError(argument, f"expected a sequence of arm_nbv.geometry.Box or Mesh values, got "
                         f"{type(obstacles).__name__}")
    out = tuple(obstacles)
    for i, ob in enumerate(out):
        if isinstance(ob, (Box, Mesh)):
            continue
        hint = ""
        if isinstance(ob, dict):
            fields = set(Box.__dataclass_fields__) if "size" in ob else set(Mesh.__dataclass_fields__)
            kind = "Box" if "size" in ob else "Mesh"
            hint = (f"; build it with arm_nbv.geometry.{kind}(**obstacle)" if set(ob) <= fields and "name" in ob
                    else f"; an arm_nbv.geometry.{kind} has the fields {', '.join(sorted(fields))}")
        raise InputError(argument, f"obstacle {i} is a {type(ob).__name__}, not an arm_nbv.geometry.Box or Mesh{hint}")
    return out


# ------------------------------------------------------------ joint vectors
def check_joint_vector(argument: str, q, n: int, names=(), error: type[InputError] = InputError) -> np.ndarray:
    """``(n,)`` finite joint values [rad] (any shape of ``n`` values is flattened);
    ``names`` (the joints') go into the error."""
    named = f" ({', '.join(names)})" if len(names) else ""
    try:
        a = np.asarray(q, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise error(argument, f"expected {n} joint values [rad]{named}, got {q!r}") from None
    if a.shape != (n,):
        raise error(argument, f"expected {n} joint values [rad]{named}, got {a.size} (shape {np.shape(q)})")
    if not np.all(np.isfinite(a)):
        raise error(argument, f"the {n} joint values must be finite, got {a.tolist()}")
    return a


def check_q(argument: str, q, robot, error: type[InputError] = InputError) -> np.ndarray:
    """``(nq,)`` finite joint values [rad] of ``robot``."""
    return check_joint_vector(argument, q, robot.nq, robot.joint_names, error)


def limit_violation(robot, q: np.ndarray, tol: float = LIMIT_TOL) -> str:
    """``''`` when ``q`` [rad] is within ``robot``'s position limits, else which joint is
    out and by how much."""
    for i, name in enumerate(robot.joint_names):
        if q[i] < robot.lower[i] - tol:
            return f"{name} = {q[i]:.4f} rad is below its lower limit {robot.lower[i]:.4f} rad"
        if q[i] > robot.upper[i] + tol:
            return f"{name} = {q[i]:.4f} rad is above its upper limit {robot.upper[i]:.4f} rad"
    return ""


# --------------------------------------------------------------- scalars
def check_seed(seed, argument: str = "--seed") -> int:
    """A seed numpy's ``SeedSequence`` takes: an integer ≥ 0."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(argument, f"a seed is an integer >= 0, got {seed!r}")
    return int(seed)


def check_positive_int(value, argument: str, minimum: int = 1) -> int | None:
    """``None`` (the preset's value) or an integer ≥ ``minimum``."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise InputError(argument, f"must be an integer >= {minimum}, got {value!r}")
    return int(value)


_TORCH_MAGICS = (b"PK\x03\x04", b"\x80")  # torch.save's zip archive; the legacy pickle format


def check_checkpoint_file(path, argument: str = "--model") -> Path:
    """An existing, readable file that starts like a ``torch.save`` checkpoint."""
    p = Path(os.fspath(path))
    if not p.exists():
        raise InputError(argument, f"{p} does not exist; pass the path of a .pt file written by `arm-nbv train`")
    if not p.is_file():
        raise InputError(argument, f"{p} is not a file; pass the path of a .pt file written by `arm-nbv train`")
    try:
        with open(p, "rb") as f:
            head = f.read(4)
    except OSError as exc:
        raise InputError(argument, f"{p} cannot be read ({exc.strerror})") from None
    if not any(head.startswith(m) for m in _TORCH_MAGICS):
        what = "an empty file" if not head else (
            "text" if all(32 <= b < 127 or b in (9, 10, 13) for b in head) else f"bytes {head!r}")
        raise InputError(argument, f"{p} is not a torch checkpoint (it starts with {what}); pass a .pt file "
                         "written by `arm-nbv train`")
    return p


# ------------------------------------------------------------------ scorer
def check_intrinsics(intrinsics, width: int, height: int, argument: str = "intrinsics"):
    """An :class:`arm_nbv.camera.Intrinsics`, or a 3×3 camera matrix ``K`` [px] of the
    ``width`` × ``height`` images (:func:`arm_nbv.camera.as_intrinsics`)."""
    try:
        return as_intrinsics(intrinsics, width, height)
    except TypeError:
        raise InputError(argument, "expected an arm_nbv.camera.Intrinsics (e.g. Intrinsics.from_fov(w, h, fov_deg)) "
                         "or a 3×3 pinhole matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels") from None


def check_score_inputs(robot, scene_center, images, camera_to_world_poses, candidate_poses, q_now, intrinsics):
    """Every argument of :meth:`arm_nbv.scorer.ReachableViewScorer.score`, checked and
    converted: ``(images, camera_to_world_poses, candidate_poses, q_now, intrinsics)``."""
    if intrinsics is None:
        raise InputError("intrinsics", "the images' camera is needed: pass intrinsics to score() or to the "
                         "constructor (an arm_nbv.camera.Intrinsics or a 3×3 K)")
    images = check_images(images)
    intrinsics = check_intrinsics(intrinsics, images.shape[2], images.shape[1])
    if images.shape[1:3] != (intrinsics.height, intrinsics.width):
        raise InputError("images", f"images are {images.shape[2]}×{images.shape[1]} px but the intrinsics "
                         f"describe {intrinsics.width}×{intrinsics.height} px")
    poses = check_poses("camera_to_world_poses", camera_to_world_poses, robot)
    if len(poses) != len(images):
        raise InputError("camera_to_world_poses", f"one pose per image: got {len(poses)} poses for "
                         f"{len(images)} images")
    cands = check_poses("candidate_poses", candidate_poses, robot)
    check_poses_look_at("camera_to_world_poses", poses, scene_center)
    check_poses_look_at("candidate_poses", cands, scene_center)
    q_now = check_q("q_now", q_now, robot)
    return images, poses, cands, q_now, intrinsics


def check_hidden(hidden, images: np.ndarray) -> np.ndarray | None:
    """``hidden``, the pixels of ``images (N, H, W, 3)`` that do not show the scene (the
    arm), as ``(N, H, W)`` bool; None stays None."""
    if hidden is None:
        return None
    m = np.asarray(hidden)
    if m.shape != images.shape[:3]:
        raise InputError("hidden", f"one (H, W) mask per image, {images.shape[:3]} for these images, got shape "
                         f"{m.shape}")
    if m.dtype != bool:
        if not np.issubdtype(m.dtype, np.number) or not np.isin(m, (0, 1)).all():
            raise InputError("hidden", f"a bool mask (True where a pixel shows the arm), got {m.dtype} values "
                             "other than 0 and 1")
        m = m.astype(bool)
    return m


def check_scene(robot, scene_center, scene_radius) -> None:
    """``scene_center`` [m] within a plausible distance of ``robot``'s base and
    ``scene_radius`` [m] within its reach (millimetres are caught here)."""
    base = np.asarray(robot.base_to_world, float)[:3, 3]
    limit = PLAUSIBLE_REACH_FACTOR * robot_reach(robot)
    d = float(np.linalg.norm(np.asarray(scene_center, float) - base))
    if d > limit:
        hint = "; it looks like millimetres: divide by 1000" if d / 1000.0 <= limit else ""
        raise InputError("scene_center", f"{d:.4g} m from the robot's base, which reaches about "
                         f"{robot_reach(robot):.2f} m: give it in metres{hint}")
    if scene_radius > limit:
        raise InputError("scene_radius", f"{scene_radius:.4g} m, but the robot reaches about {robot_reach(robot):.2f} m: "
                         "give it in metres" + ("; it looks like millimetres: divide by 1000"
                                                if scene_radius / 1000.0 <= limit else ""))
