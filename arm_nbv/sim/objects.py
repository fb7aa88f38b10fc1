"""Put a :class:`~arm_nbv.scene.Scene` into a PyBullet client: floor, pedestal, table, object(s).

Every object part becomes one static body built from the part's own mesh file and scale
(visual *and* collision shape, the collision as the concave triangle mesh itself), the
furniture boxes become box bodies of the same size and pose: exactly the geometry that
:attr:`Scene.obstacles` hands to the planner's coal model.

The table top and the floor carry a checkerboard texture (``sim/assets/checker.png``)
drawn on a thin visual-only quad just above their top faces; squares are
``scene.config.checker_square`` (table) and ``scene.config.ground.square`` (floor) wide.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from ..assets import primitive_mesh_path
from ..errors import AssetError
from ..geometry import Box
from ..presets import preset_dir
from ..scene import ObjectPart, Scene
from .render import render_view

log = logging.getLogger(__name__)

__all__ = ["SceneBodies", "load_into", "remove", "checker_texture_path"]

_QUAD_LIFT = 5e-4  # [m] the textured quad floats this far above the face it decorates
_TEXTURE_SQUARES = 8  # squares per side in sim/assets/checker.png


@dataclass
class SceneBodies:
    """The PyBullet bodies of a scene in one client.

    Attributes:
        client_id: The PyBullet client.
        part_bodies: One body id per object part, in ``scene.parts`` order.
        object_bodies: Object name → its body ids.
        furniture: Furniture name (``table``, ``table_leg_0``, ``pedestal``, ``ground``) → body id.
        decorations: Visual-only bodies (the checkerboard quads).
        names: Body id → name, for every body above (contact reports use it).
    """

    client_id: int
    part_bodies: list[int] = field(default_factory=list)
    object_bodies: dict[str, list[int]] = field(default_factory=dict)
    furniture: dict[str, int] = field(default_factory=dict)
    decorations: list[int] = field(default_factory=list)
    names: dict[int, str] = field(default_factory=dict)

    @property
    def object_ids(self) -> np.ndarray:
        """Body ids of every object part (for segmentation masks)."""
        return np.asarray(self.part_bodies, dtype=np.int64)

    @property
    def collision_bodies(self) -> list[int]:
        """Every body the robot may touch: object parts and furniture."""
        return list(self.part_bodies) + list(self.furniture.values())


def checker_texture_path() -> str:
    """The shipped checkerboard texture (8 × 8 squares)."""
    path = preset_dir("sim") / "assets" / "checker.png"
    if not path.is_file():
        raise AssetError(str(path), "the checkerboard texture is missing; reinstall arm-nbv")
    return str(path)


def _pos_quat(T: np.ndarray) -> tuple[list[float], list[float]]:
    return list(map(float, T[:3, 3])), list(map(float, Rotation.from_matrix(T[:3, :3]).as_quat()))


def _box_body(cid: int, box: Box, visual: bool = True) -> int:
    half = [s / 2 for s in box.size]
    if visual:
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=list(box.color), physicsClientId=cid)
    else:
        # A body without a visual shape is drawn from its collision shape; a speck hidden
        # inside the box keeps it out of the images (and out of the render time).
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=1e-4, rgbaColor=list(box.color), physicsClientId=cid)
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    pos, quat = _pos_quat(box.pose)
    return p.createMultiBody(0, col, vis, basePosition=pos, baseOrientation=quat, physicsClientId=cid)


def _mesh_body(cid: int, verts, indices, uvs=None, normals=None, rgba=(1.0, 1.0, 1.0, 1.0), texture: int = -1) -> int:
    """A visual-only body from raw triangles (world coordinates)."""
    kw = {}
    if uvs is not None:
        kw["uvs"] = [list(map(float, u)) for u in uvs]
    if normals is not None:
        kw["normals"] = [list(map(float, n)) for n in normals]
    vis = p.createVisualShape(p.GEOM_MESH, vertices=[list(map(float, v)) for v in verts], indices=list(map(int, indices)),
                              rgbaColor=list(rgba), physicsClientId=cid, **kw)
    body = p.createMultiBody(0, -1, vis, physicsClientId=cid)
    if texture >= 0:
        p.changeVisualShape(body, -1, textureUniqueId=texture, physicsClientId=cid)
    return body


def _quad_grid(p0, u, v, tile: float, verts: list, idx: list, inward: bool = False) -> None:
    """Append the parallelogram ``p0 + a·u + b·v`` (a, b ∈ [0, 1]) cut into tiles of at
    most ``tile`` [m] a side: TinyRenderer drops triangles that reach behind the camera,
    and small tiles keep what it drops out of the view. The triangles face ``u × v``, or
    the other way with ``inward``."""
    p0, u, v = (np.asarray(x, float) for x in (p0, u, v))
    nu = max(1, int(np.ceil(np.linalg.norm(u) / tile - 1e-9)))
    nv = max(1, int(np.ceil(np.linalg.norm(v) / tile - 1e-9)))
    us, vs = np.linspace(0.0, 1.0, nu + 1), np.linspace(0.0, 1.0, nv + 1)
    order = (0, 2, 1, 0, 3, 2) if inward else (0, 1, 2, 0, 2, 3)
    for i in range(nu):
        for j in range(nv):
            k = len(verts)
            for a, b in ((us[i], vs[j]), (us[i + 1], vs[j]), (us[i + 1], vs[j + 1]), (us[i], vs[j + 1])):
                verts.append(tuple(p0 + a * u + b * v))
            idx += [k + o for o in order]


def _checker_rects(cid: int, rects, z: float, square: float, texture: int, tile: float) -> int:
    """Horizontal rectangles ``(x0, y0, x1, y1)`` at height ``z`` [m], checker-textured with
    squares of ``square`` [m] aligned to the world axes (continuous across rectangles),
    cut into tiles of at most ``tile`` [m] (:func:`_quad_grid`)."""
    verts, idx = [], []
    for x0, y0, x1, y1 in rects:
        _quad_grid((x0, y0, z), (x1 - x0, 0, 0), (0, y1 - y0, 0), tile, verts, idx)
    period = square * _TEXTURE_SQUARES
    uvs = [(x / period, y / period) for x, y, _ in verts]
    return _mesh_body(cid, verts, idx, uvs=uvs, normals=[(0, 0, 1)] * len(verts), texture=texture)


def _box_sides(cid: int, box: Box) -> int:
    """The four vertical faces of an axis-aligned box (its top and bottom are not drawn)."""
    c = box.pose[:3, 3]
    hx, hy, hz = (s / 2 for s in box.size)
    verts, idx, normals = [], [], []
    faces = [((1, 0), (-hy, hy)), ((-1, 0), (hy, -hy)), ((0, 1), (hx, -hx)), ((0, -1), (-hx, hx))]
    for (nx, ny), (a, b) in faces:
        k = len(verts)
        for s_, z in ((a, -hz), (b, -hz), (b, hz), (a, hz)):
            if nx:
                verts.append((c[0] + nx * hx, c[1] + s_ * nx, c[2] + z))
            else:
                verts.append((c[0] - s_ * ny, c[1] + ny * hy, c[2] + z))
            normals.append((nx, ny, 0))
        idx += [k, k + 1, k + 2, k, k + 2, k + 3]
    return _mesh_body(cid, verts, idx, normals=normals, rgba=box.color)


def _walls_body(cid: int, x0: float, y0: float, x1: float, y1: float, z0: float, z1: float, rgba, tile: float) -> int:
    """The four walls of the room ``[x0, x1] × [y0, y1]`` from ``z0`` to ``z1`` [m], facing
    inwards, cut into tiles of at most ``tile`` [m] (:func:`_quad_grid`)."""
    verts, idx, normals = [], [], []
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    for i in range(4):
        (ax, ay), (bx, by) = corners[i], corners[(i + 1) % 4]
        n = len(verts)
        # the corners run anticlockwise, so the room is on each wall's left, against u × v
        _quad_grid((ax, ay, z0), (bx - ax, by - ay, 0), (0, 0, z1 - z0), tile, verts, idx, inward=True)
        length = float(np.hypot(bx - ax, by - ay))
        normals += [(-(by - ay) / length, (bx - ax) / length, 0.0)] * (len(verts) - n)
    return _mesh_body(cid, verts, idx, normals=normals, rgba=rgba)


def _part_body(cid: int, part: ObjectPart) -> int:
    pos, quat = _pos_quat(part.pose)
    if part.kind == "box":
        half = [s / 2 for s in part.size]
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=list(part.rgba), physicsClientId=cid)
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
    else:
        if part.kind == "mesh":
            path, scale = part.path, list(part.scale)
        else:
            path, scale = str(primitive_mesh_path(part.kind)), list(part.size)
        vis = p.createVisualShape(p.GEOM_MESH, fileName=path, meshScale=scale, rgbaColor=list(part.rgba),
                                  physicsClientId=cid)
        col = p.createCollisionShape(p.GEOM_MESH, fileName=path, meshScale=scale,
                                     flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=cid)
        if vis < 0 or col < 0:
            raise AssetError(path, f"PyBullet could not load the mesh of part '{part.name}'")
    return p.createMultiBody(0, col, vis, basePosition=pos, baseOrientation=quat, physicsClientId=cid)


def load_into(client_id: int, scene: Scene, furniture: bool = True) -> SceneBodies:
    """Create the scene's bodies in PyBullet client ``client_id``.

    Args:
        client_id: A connected PyBullet client (DIRECT or GUI).
        scene: The resolved scene.
        furniture: Also create floor, pedestal and table (with their checkerboards).

    Returns:
        The bodies, by role and name.
    """
    cid = client_id
    out = SceneBodies(cid)
    for part in scene.parts:
        body = _part_body(cid, part)
        out.part_bodies.append(body)
        out.object_bodies.setdefault(part.object_name, []).append(body)
        out.names[body] = f"object:{part.name}"
    if furniture:
        texture = p.loadTexture(checker_texture_path(), physicsClientId=cid)
        # Collision: the obstacle boxes themselves. Visuals: what can be seen of them, drawn
        # with as few screen-filling triangles as possible (TinyRenderer's cost grows with
        # the screen area of every triangle): the table's sides and checkered top, the floor
        # around the table, small boxes for legs and pedestal.
        for box in scene.static_boxes:
            small = box.name.startswith("table_leg") or box.name == "pedestal"
            body = _box_body(cid, box, visual=small)
            out.furniture[box.name] = body
            out.names[body] = box.name
        g = scene.config.ground
        h = g.size / 2
        fx0, fy0, fx1, fy1 = -h, -h, h, h
        walls = scene.config.walls
        if walls is not None:
            ox, oy = scene.config.object_xy
            wx0, wy0, wx1, wy1 = ox - walls.half_size, oy - walls.half_size, ox + walls.half_size, oy + walls.half_size
            body = _walls_body(cid, wx0, wy0, wx1, wy1, g.z, walls.top_z, walls.color, tile=0.5)
            out.decorations.append(body)
            out.names[body] = "walls"
            # the floor outside the room is never seen
            fx0, fy0, fx1, fy1 = max(fx0, wx0), max(fy0, wy0), min(fx1, wx1), min(fy1, wy1)
        floor = [(fx0, fy0, fx1, fy1)]
        if scene.table is not None:
            t = scene.table
            c = t.pose[:3, 3]
            x0, x1 = c[0] - t.size[0] / 2, c[0] + t.size[0] / 2
            y0, y1 = c[1] - t.size[1] / 2, c[1] + t.size[1] / 2
            top = c[2] + t.size[2] / 2 + _QUAD_LIFT
            body = _checker_rects(cid, [(x0, y0, x1, y1)], top, scene.config.checker_square, texture, tile=0.1)
            out.decorations.append(body)
            out.names[body] = "table_checkerboard"
            body = _box_sides(cid, t)
            out.decorations.append(body)
            out.names[body] = "table_sides"
            # the floor under the table top is never seen from above it
            floor = [(fx0, fy0, fx1, y0), (fx0, y1, fx1, fy1), (fx0, y0, x0, y1), (x1, y0, fx1, y1)]
        body = _checker_rects(cid, floor, g.z + _QUAD_LIFT, g.square, texture, tile=0.5)
        out.decorations.append(body)
        out.names[body] = "ground_checkerboard"
    log.debug("scene '%s' in client %d: %d object bodies, %d furniture", scene.name, cid, len(out.part_bodies),
              len(out.furniture))
    return out


def remove(bodies: SceneBodies) -> None:
    """Remove every body of ``bodies`` from its client."""
    for body in list(bodies.names):
        p.removeBody(body, physicsClientId=bodies.client_id)
    bodies.part_bodies.clear()
    bodies.object_bodies.clear()
    bodies.furniture.clear()
    bodies.decorations.clear()
    bodies.names.clear()



def render_scene_views(scene: Scene, camera_to_world, intrinsics, near: float, far: float) -> np.ndarray:
    """``(N, H, W, 3)`` RGB in [0, 1] of ``scene`` alone (no robot) from each of the
    ``camera_to_world (N, 4, 4)`` poses, in a PyBullet session of its own."""
    cid = p.connect(p.DIRECT)
    try:
        load_into(cid, scene)
        return np.stack([render_view(cid, T, intrinsics, near, far)[0] for T in camera_to_world])
    finally:
        p.disconnect(cid)
