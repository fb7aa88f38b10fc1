"""The scene of a run as triangle meshes in the world frame: objects, table, pedestal, floor, walls.

The same parts the simulator renders (:func:`arm_nbv.scene.load_scene` from the run's saved
scene configuration): each object part's mesh file at its scale and pose (textured ones
keep their texture), boxes for the furniture, the checkerboards of the table top and the
floor as two meshes of alternating squares (the light and dark grey of
``sim/assets/checker.png``), and the room's four walls facing inwards, so that a viewer
culling back faces sees into the room from outside it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

__all__ = ["SceneMesh", "scene_meshes", "CHECKER_LIGHT", "CHECKER_DARK"]

CHECKER_LIGHT = (204, 204, 204)
CHECKER_DARK = (153, 153, 153)
_LIFT = 5e-4  # [m] checkerboards float this far above the face they decorate


@dataclass(frozen=True)
class SceneMesh:
    """One mesh of the scene, in the world frame."""

    name: str
    """``objects/<part>``, ``furniture/<box>``, ``checker/<surface>_<light|dark>`` or ``walls``."""
    vertices: np.ndarray
    """``(V, 3)`` float32 [m], world frame."""
    faces: np.ndarray
    """``(F, 3)`` uint32."""
    rgb: tuple[int, int, int]
    textured: object = None
    """A ``trimesh.Trimesh`` with its texture (world frame) for textured parts, else None."""


def _rgb(rgba) -> tuple[int, int, int]:
    return tuple(int(v) for v in np.rint(np.clip(np.asarray(rgba, float)[:3], 0.0, 1.0) * 255.0))


def _box(name: str, size, pose, rgba) -> SceneMesh:
    import trimesh

    m = trimesh.creation.box(extents=np.asarray(size, float), transform=np.reshape(pose, (4, 4)))
    return SceneMesh(name, np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32), _rgb(rgba))


def _part_mesh(part) -> SceneMesh:
    import trimesh

    pose = part.pose
    if part.kind == "mesh":
        m = trimesh.load(part.path, force="mesh")
        m.apply_transform(np.diag([*np.asarray(part.scale, float), 1.0]))
    elif part.kind == "box":
        m = trimesh.creation.box(extents=np.asarray(part.size, float))
    elif part.kind == "cylinder":
        m = trimesh.creation.cylinder(radius=float(part.size[0]), height=float(part.size[2]))
    elif part.kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=3, radius=float(part.size[0]))
    else:
        raise ValueError(f"part {part.name}: unknown kind '{part.kind}'")
    m.apply_transform(pose)
    textured = m if part.textured and isinstance(m.visual, trimesh.visual.TextureVisuals) else None
    return SceneMesh(f"objects/{part.name}", np.asarray(m.vertices, np.float32), np.asarray(m.faces, np.uint32),
                     _rgb(part.rgba), textured)


def _checker(name: str, x0: float, y0: float, x1: float, y1: float, z: float, square: float) -> list[SceneMesh]:
    """Squares of edge ``square`` [m] over ``[x0, x1] × [y0, y1]`` at height ``z``, in two meshes."""
    nx, ny = max(1, int(round((x1 - x0) / square))), max(1, int(round((y1 - y0) / square)))
    xs, ys = np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1)
    out = []
    for parity, rgb, label in ((0, CHECKER_LIGHT, "light"), (1, CHECKER_DARK, "dark")):
        verts, faces = [], []
        for i in range(nx):
            for j in range(ny):
                if (i + j) % 2 != parity:
                    continue
                b = len(verts)
                verts += [(xs[i], ys[j], z), (xs[i + 1], ys[j], z), (xs[i + 1], ys[j + 1], z), (xs[i], ys[j + 1], z)]
                faces += [(b, b + 1, b + 2), (b, b + 2, b + 3)]  # anticlockwise from above: facing up
        if faces:
            out.append(SceneMesh(f"checker/{name}_{label}", np.asarray(verts, np.float32),
                                 np.asarray(faces, np.uint32), rgb))
    return out


def _walls(x0: float, y0: float, x1: float, y1: float, z0: float, z1: float, rgba) -> SceneMesh:
    """The four walls of the room ``[x0, x1] × [y0, y1]``, from ``z0`` to ``z1`` [m], facing in."""
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]  # anticlockwise from above
    verts, faces = [], []
    for k in range(4):
        (ax, ay), (bx, by) = corners[k], corners[(k + 1) % 4]
        b = len(verts)
        verts += [(ax, ay, z0), (bx, by, z0), (bx, by, z1), (ax, ay, z1)]
        # the room is on the left of a→b; seen from there these run anticlockwise
        faces += [(b, b + 2, b + 1), (b, b + 3, b + 2)]
    return SceneMesh("walls", np.asarray(verts, np.float32), np.asarray(faces, np.uint32), _rgb(rgba))


def scene_meshes(scene) -> list[SceneMesh]:
    """Every mesh of an :class:`arm_nbv.scene.Scene`, furniture first."""
    cfg = scene.config
    out: list[SceneMesh] = []
    for box in scene.static_boxes:
        out.append(_box(f"furniture/{box.name}", box.size, box.object_to_world, box.color))
    ground_top = float(np.reshape(scene.ground.object_to_world, (4, 4))[2, 3] + scene.ground.size[2] / 2.0)
    ox, oy = (float(v) for v in cfg.object_xy)
    if cfg.walls is not None:
        h = cfg.walls.half_size
        x0, y0, x1, y1 = ox - h, oy - h, ox + h, oy + h
        out.append(_walls(x0, y0, x1, y1, ground_top, cfg.walls.top_z, cfg.walls.color))
    else:
        half = cfg.ground.size / 2.0
        x0, y0, x1, y1 = -half, -half, half, half
    out += _checker("floor", x0, y0, x1, y1, ground_top + _LIFT, cfg.ground.square)
    if scene.table is not None:
        T = np.reshape(scene.table.object_to_world, (4, 4))
        sx, sy, sz = scene.table.size
        cx, cy, top = T[0, 3], T[1, 3], T[2, 3] + sz / 2.0
        out += _checker("table", cx - sx / 2, cy - sy / 2, cx + sx / 2, cy + sy / 2, top + _LIFT, cfg.checker_square)
    for part in scene.parts:
        try:
            out.append(_part_mesh(part))
        except (OSError, ValueError) as exc:
            log.warning("%s: cannot read %s (%s); not drawn", part.name, part.path or part.kind, exc)
    return out
