"""What the camera looks at: the object(s), the table they stand on, the ground, the hemisphere.

A scene is described declaratively. ``sim/scene.yaml`` holds the shared layout (table,
ground, pedestal, object size and place, hemisphere, camera-independent defaults); each
``sim/objects/<name>.yaml`` names its source mesh(es) and only what differs. The merged
mapping is loaded strictly into a :class:`SceneConfig`, and :func:`load_scene` resolves it
into a :class:`Scene`: every visible piece as an :class:`ObjectPart` with its mesh file,
scale and pose in the world, normalised so that each object's bounding sphere has the
configured radius and its lowest point rests on the support (table top, or the ground).

The same parts are what the simulator renders and collides with (``arm_nbv.sim`` creates
one static PyBullet body per part from the part's file and scale) and what the planner's
coal model checks (:attr:`Scene.obstacles`): one source of truth for geometry.

This module never imports pybullet: the reach filter, the motion planner and the scorer
use :attr:`Scene.obstacles` and :attr:`Scene.hemisphere` without a simulator.

Object sources:

* ``pybullet_data:<relative path>`` — a file of pybullet_data (``racecar/racecar.urdf``);
* ``random:NNN`` — pybullet_data's procedural ``random_urdfs/NNN/NNN.urdf`` (000–999),
  resolved from the template ``sim/objects/random.yaml``;
* a path to a user's mesh (``.obj``, ``.stl``, ``.ply``, ``.off``, ``.glb``, ``.gltf``)
  or ``.urdf`` (relative paths are taken from the working directory, or from the YAML file
  that names them).

Reading the sources is :mod:`arm_nbv.assets`' (meshes through trimesh, every material its
own part; URDF visuals; the points that bound them); this module orients, normalises and
places what it reads.

Frames: world = robot base at the origin, z up; the object stands in front of the robot
(+x). Units: metres, degrees only in keys named ``*_deg``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np

from . import config as config_io
from .assets import (MESH_SUFFIXES, PYBULLET_PREFIX, RANDOM_PATTERN, USER_SUFFIXES, Y_UP_SUFFIXES, RawPart,
                     bounding_sphere, local_points, mesh_vertices, primitive_mesh_path, raw_parts, resolve_source)
from .camera import Intrinsics
from .errors import AssetError, ConfigError
from .geometry import Box, Mesh, Obstacle, pose_matrix
from .presets import known_presets, load_preset, preset_dir, resolve_preset
from .views import Hemisphere

log = logging.getLogger(__name__)

__all__ = [
    "ObjectSpec",
    "TableConfig",
    "GroundConfig",
    "WallsConfig",
    "PedestalConfig",
    "HemisphereConfig",
    "SceneConfig",
    "ObjectPart",
    "Scene",
    "CameraConfig",
    "load_scene",
    "load_scene_config",
    "load_camera_config",
    "known_objects",
    "MESH_SUFFIXES",
    "USER_SUFFIXES",
    "mesh_vertices",
    "primitive_mesh_path",
    "resolve_source",
    "source_rotation",
    "part_obstacle",
]

UP_AXES = ("z", "y", "x")

Rgba = tuple[float, float, float, float]


# ---------------------------------------------------------------------------- configs
@dataclass(frozen=True)
class ObjectSpec:
    """One object of a scene: where its geometry comes from and how it is placed."""

    source: str
    """``pybullet_data:<path>``, ``random:NNN``, or a path to a mesh (``.obj``, ``.stl``,
    ``.ply``, ``.off``, ``.glb``, ``.gltf``) or ``.urdf``."""
    name: str = ""
    """Name of the object in the scene (body names, obstacle names); the source's stem when empty."""
    up: Literal["z", "y", "x"] | None = None
    """The source's axis that points up: ``y`` turns it +90 deg about x, ``x`` -90 deg
    about y. Null: ``y`` for glTF (its specification's up), ``z`` for every other file."""
    rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Orientation [deg] (URDF roll-pitch-yaw) applied after ``up``, before normalising."""
    yaw_deg: float = 0.0
    """Turn [deg] about the vertical, applied last."""
    radius: float | None = None
    """Bounding-sphere radius [m] after normalisation; the scene's ``object_radius`` when omitted."""
    size: float | None = None
    """Bounding-sphere diameter [m] after normalisation (``radius`` = size / 2); give
    ``size`` or ``radius``, not both."""
    offset: tuple[float, float] = (0.0, 0.0)
    """Position [m] of the object's footprint centre relative to the scene's ``object_xy``."""
    color: tuple[float, float, float, float] | None = None
    """RGBA in [0, 1] for every part of this object, overriding the file's colours."""
    stands_on: str = ""
    """Name of an object listed before this one to stand on (the top of its bounding box,
    e.g. a table); empty = the scene's support (table top or floor)."""


@dataclass(frozen=True)
class TableConfig:
    """The table in front of the robot; its top carries the checkerboard texture."""

    size: tuple[float, float, float] = (0.8, 1.0, 0.04)
    """Edge lengths [m] of the table top slab (x, y, thickness)."""
    center_xy: tuple[float, float] = (0.55, 0.0)
    """Centre of the top [m] in the world."""
    top_z: float = -0.01
    """Height of the top surface [m] (the robot base is at z = 0)."""
    color: tuple[float, float, float, float] = (0.55, 0.42, 0.3, 1.0)
    """RGBA of the slab's sides."""
    legs: bool = True
    """Draw (and collide with) four legs down to the ground."""


@dataclass(frozen=True)
class GroundConfig:
    """The floor: a large checkerboard plane."""

    z: float = -0.75
    """Height of the floor [m]."""
    size: float = 6.0
    """Edge length [m] of the square floor."""
    square: float = 0.25
    """Edge length [m] of one checkerboard square on the floor."""


@dataclass(frozen=True)
class WallsConfig:
    """A room around the scene: four plain walls, square around ``object_xy``.

    Without them a camera low over the table sees past the floor into the renderer's
    empty background, pure white: pixels with no depth and a saturated colour, whose
    logit is unbounded (the renderer's loss clamps it to 0.999, logit 6.9), so a network
    trained on such images learns a large logit variance there and ranks views by how
    much sky they show instead of by how well it knows them. The walls are drawn only,
    not collided with: at the default 1.5 m from the object the nearest, behind the
    robot, is 1.05 m from its base, beyond the UR5's, Panda's and xArm7's reach (their
    link boxes get at most 0.96, 0.97 and 0.81 m behind the base over 3,000 random
    configurations); a UR10 (1.35 m) could reach it, and nothing would report that (a wall the arm can touch
    belongs in the scene as a box).
    """

    half_size: float = 1.5
    """Distance [m] from ``object_xy`` to each wall; keep every wall point within the
    camera's ``far`` plane (``sim/camera.yaml``), or the sky shows again."""
    top_z: float = 1.5
    """Height [m] of the walls' top edge (they start at the floor)."""
    color: tuple[float, float, float, float] = (0.62, 0.66, 0.7, 1.0)
    """RGBA, a light blue-grey that no lit pixel saturates."""

    def __post_init__(self):
        if self.half_size <= 0:
            raise ValueError(f"walls.half_size must be positive [m], got {self.half_size}")


@dataclass(frozen=True)
class PedestalConfig:
    """The column the robot stands on, from the floor up to z = 0, centred at the world
    origin (where a robot with the default ``base_pose`` stands)."""

    size_xy: tuple[float, float] = (0.3, 0.3)
    """Footprint [m]."""
    color: tuple[float, float, float, float] = (0.35, 0.35, 0.38, 1.0)
    """RGBA."""


@dataclass(frozen=True)
class HemisphereConfig:
    """The view hemisphere, centred on the bounding-sphere centre of the object(s)."""

    radius: float = 0.4
    """Distance [m] from the centre to the camera."""
    min_elevation_deg: float = 15.0
    """Lowest view elevation above the horizontal [deg]."""
    max_elevation_deg: float = 90.0
    """Highest view elevation [deg] (90 = straight above)."""


@dataclass(frozen=True)
class SceneConfig:
    """A whole scene: ``sim/scene.yaml`` merged with ``sim/objects/<name>.yaml``."""

    objects: tuple[ObjectSpec, ...]
    """The object(s) to photograph (the object file provides them)."""
    name: str = ""
    """Name of the scene (the object file's stem, or the user path)."""
    description: str = ""
    """One line for listings."""
    object_radius: float = 0.12
    """Default bounding-sphere radius [m] every object is normalised to."""
    object_xy: tuple[float, float] = (0.45, 0.0)
    """Where [m] the object (group) stands on its support, in the world."""
    object_clearance: float = 0.01
    """How far [m] the arm keeps from the object(s): planning, the reach filter and the
    trajectory check count anything closer as a collision. With 0 the planner passed
    paths that grazed the object in the simulator (a contact at 0.0 mm that coal, with
    its own tolerances, did not see), and the arm then stood in contact."""
    default_color: tuple[float, float, float, float] = (0.75, 0.75, 0.75, 1.0)
    """RGBA of meshes whose file gives no colour."""
    table: TableConfig | None = field(default_factory=TableConfig)
    """The table the object stands on; ``null`` puts the object on the floor."""
    ground: GroundConfig = field(default_factory=GroundConfig)
    """The floor."""
    walls: WallsConfig | None = field(default_factory=WallsConfig)
    """The room's walls (drawn only); ``null`` for none (the sky is then white)."""
    pedestal: PedestalConfig | None = field(default_factory=PedestalConfig)
    """The robot's pedestal; ``null`` for none."""
    checker_square: float = 0.1
    """Edge length [m] of one checkerboard square on the table top."""
    hemisphere: HemisphereConfig = field(default_factory=HemisphereConfig)
    """The view hemisphere."""
    source: str = ""
    """Files the scene was read from (filled in by the loader)."""

    def __post_init__(self):
        if not self.objects:
            raise ValueError("a scene needs at least one object under 'objects'")
        if self.object_radius <= 0:
            raise ValueError(f"object_radius must be positive [m], got {self.object_radius}")
        if not 0.0 <= self.object_clearance < 0.5:
            raise ValueError(f"object_clearance must be in [0, 0.5) m, got {self.object_clearance}")
        if self.walls is not None and self.walls.top_z <= self.ground.z:
            raise ValueError(f"walls.top_z ({self.walls.top_z} m) must be above the floor (ground.z = {self.ground.z} m)")
        h = self.hemisphere
        if h.radius <= 0 or not (-90.0 <= h.min_elevation_deg < h.max_elevation_deg <= 90.0):
            raise ValueError(f"hemisphere needs radius > 0 and -90 <= min_elevation_deg < max_elevation_deg <= 90, got {h}")
        for spec in self.objects:
            what = f"object '{spec.name or spec.source}'"
            if spec.radius is not None and spec.radius <= 0:
                raise ValueError(f"{what} radius must be positive [m], got {spec.radius}")
            if spec.size is not None and not spec.size > 0:
                raise ValueError(f"{what} size must be positive [m] (the bounding sphere's diameter), got {spec.size}")
            if spec.size is not None and spec.radius is not None:
                raise ValueError(f"{what} has both size ({spec.size} m) and radius ({spec.radius} m); give one")


@dataclass(frozen=True)
class CameraConfig:
    """The wrist camera's image (``sim/camera.yaml``); its mount is in the robot YAML. The
    defaults are the shipped camera's, so a camera file of one's own need only give the keys
    that differ."""

    width: int = 200
    """Image width [px]."""
    height: int = 200
    """Image height [px]."""
    fov_deg: float = 50.0
    """Vertical field of view [deg]."""
    near: float = 0.02
    """Near clipping distance [m]."""
    far: float = 3.0
    """Far clipping distance [m]; depth beyond it reads as ``far``."""
    noise_std: float = 0.0
    """Standard deviation of additive Gaussian noise on RGB, on the 0–1 scale (the paper's
    simulator used 2/255)."""
    source: str = ""
    """File it was read from."""

    def __post_init__(self):
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}×{self.height}")
        if not 0.0 < self.fov_deg < 180.0:
            raise ValueError(f"fov_deg must be in (0, 180), got {self.fov_deg}")
        if not 0.0 < self.near < self.far:
            raise ValueError(f"need 0 < near < far [m], got near={self.near}, far={self.far}")
        if self.noise_std < 0:
            raise ValueError(f"noise_std must be >= 0, got {self.noise_std}")

    @property
    def intrinsics(self):
        """:class:`arm_nbv.camera.Intrinsics` of this camera."""
        return Intrinsics.from_fov(self.width, self.height, self.fov_deg)


# ------------------------------------------------------------------------ resolved scene
@dataclass(frozen=True)
class ObjectPart:
    """One rigid visual/collision piece of an object, placed in the world.

    ``kind`` is ``"mesh"`` (``path`` + ``scale``), ``"box"`` (``size`` = edge lengths [m]),
    ``"cylinder"`` (``size`` = (radius, radius, length) [m], axis = local z) or ``"sphere"``
    (``size`` = (r, r, r) [m]).
    """

    name: str
    """Unique name within the scene (``<object>/<link>/<index>``)."""
    object_name: str
    """The object this part belongs to."""
    kind: str
    path: str = ""
    """Mesh file (absolute) for ``kind == "mesh"``."""
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Per-axis scale of the mesh's vertices (file units → metres after normalisation)."""
    size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Primitive dimensions [m] (see the class docstring)."""
    part_to_world: tuple[float, ...] = tuple(np.eye(4).ravel())
    """Pose of the part's frame in the world, row-major 4×4."""
    rgba: Rgba = (0.75, 0.75, 0.75, 1.0)
    """Colour; multiplies the texture where the mesh's material has one."""
    textured: bool = False
    """The mesh's material names a texture (PyBullet loads it with the mesh)."""

    @property
    def pose(self) -> np.ndarray:
        """``part_to_world`` as a 4×4 matrix."""
        return np.reshape(self.part_to_world, (4, 4))


@dataclass(frozen=True)
class Scene:
    """A resolved scene: parts in the world, support, hemisphere.

    Build it with :func:`load_scene`; :meth:`with_overrides` derives variants (training
    data: random colour and size) without re-reading files.
    """

    config: SceneConfig
    parts: tuple[ObjectPart, ...]
    table: Box | None
    """The table top slab (the checkerboard is drawn on its top face)."""
    table_legs: tuple[Box, ...]
    pedestal: Box | None
    ground: Box
    """A thin slab whose top face is the floor."""
    object_center: np.ndarray
    """Centre [m] of the bounding sphere of all object parts (the hemisphere's centre)."""
    object_radius: float
    """Radius [m] of that bounding sphere."""
    support_z: float
    """Height [m] of the surface the objects stand on."""

    def __hash__(self) -> int:
        return hash((self.config, self.parts))

    def __eq__(self, other) -> bool:
        return isinstance(other, Scene) and self.config == other.config and self.parts == other.parts

    @property
    def name(self) -> str:
        return self.config.name

    @property
    def hemisphere(self):
        """The view hemisphere (:class:`arm_nbv.views.Hemisphere`) around the object."""
        h = self.config.hemisphere
        return Hemisphere(
            center=np.asarray(self.object_center, float).copy(),
            radius=h.radius,
            min_elevation_deg=h.min_elevation_deg,
            max_elevation_deg=h.max_elevation_deg,
        )

    @property
    def object_names(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(p.object_name for p in self.parts))

    @property
    def static_boxes(self) -> tuple[Box, ...]:
        """Table, legs, pedestal and ground: the furniture, in that order."""
        out = []
        if self.table is not None:
            out.append(self.table)
            out.extend(self.table_legs)
        if self.pedestal is not None:
            out.append(self.pedestal)
        out.append(self.ground)
        return tuple(out)

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        """Everything the arm must not touch, exactly as the simulator builds it:
        furniture boxes, then one obstacle per object part (mesh parts as :class:`Mesh`
        with the same file and scale, boxes as :class:`Box`, cylinders and spheres as the
        shipped unit meshes scaled to size)."""
        return self.static_boxes + tuple(part_obstacle(p, self.config.object_clearance) for p in self.parts)

    def with_overrides(self, color: Rgba | None = None, scale: float = 1.0) -> "Scene":
        """The same scene with every object part recoloured to ``color`` and/or the
        objects scaled by ``scale`` about the bottom of their bounding sphere's footprint
        (they stay on the support). Used by the training-data generator."""
        if scale <= 0:
            raise ValueError(f"scale must be positive, got {scale}")
        c = np.asarray(self.object_center, float)
        anchor = np.array([c[0], c[1], self.support_z])
        parts = []
        for p in self.parts:
            T = p.pose.copy()
            T[:3, 3] = anchor + scale * (T[:3, 3] - anchor)
            parts.append(
                replace(
                    p,
                    part_to_world=tuple(T.ravel()),
                    scale=tuple(scale * s for s in p.scale),
                    size=tuple(scale * s for s in p.size),
                    rgba=tuple(color) if color is not None else p.rgba,
                )
            )
        center = anchor + scale * (c - anchor)
        center.setflags(write=False)
        return replace(self, parts=tuple(parts), object_center=center, object_radius=self.object_radius * scale)


def part_obstacle(part: ObjectPart, clearance: float = 0.0) -> Obstacle:
    """The planner's obstacle for one object part (same geometry PyBullet gets), to be
    kept ``clearance`` [m] away from."""
    name = f"object:{part.name}"
    if part.kind == "mesh":
        return Mesh(name, part.path, part.scale, part.part_to_world, clearance)
    if part.kind == "box":
        return Box(name, part.size, part.part_to_world, part.rgba, clearance)
    return Mesh(name, str(primitive_mesh_path(part.kind)), part.size, part.part_to_world, clearance)


# ------------------------------------------------------------------------------ loading
def known_objects() -> list[str]:
    """Catalogue names (``sim/objects/*.yaml`` minus the template) plus ``random:000``–``random:999``."""
    return known_presets("object")


def _scene_defaults_path() -> Path:
    return preset_dir("sim") / "scene.yaml"


def _deep_merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def load_scene_config(name_or_path: str | os.PathLike, up: str | None = None, size: float | None = None,
                      **overrides) -> SceneConfig:
    """The :class:`SceneConfig` for a catalogue name, ``random:NNN``, a scene YAML path,
    or a user mesh or URDF path (:data:`USER_SUFFIXES`), merged over ``sim/scene.yaml``.

    ``up`` and ``size`` set the :class:`ObjectSpec` keys of the scene's one object (the
    CLI's ``--object-up`` and ``--object-size``); ``overrides`` are top-level keys of
    :class:`SceneConfig` (mappings merge deeply).

    Raises:
        UnknownNameError: an unknown name (the message lists the known ones).
        AssetError: a user mesh path that does not exist or has an unsupported format.
        ConfigError: a YAML file with an unknown key or a wrong value.
    """
    defaults_path = _scene_defaults_path()
    data = config_io.load_yaml(defaults_path)
    text = str(name_or_path)
    sources = [str(defaults_path)]
    m = RANDOM_PATTERN.match(text)
    path = Path(text).expanduser()
    if m:
        template_path = preset_dir("sim") / "objects" / "random.yaml"
        top = config_io.load_yaml(template_path)
        nnn = m.group(1)
        top = _substitute(top, {"NNN": nnn})
        top.setdefault("name", f"random:{nnn}")
        sources.append(str(template_path))
    elif path.suffix.lower() in (".yaml", ".yml"):
        top = config_io.load_yaml(path)
        top.setdefault("name", path.stem)
        top["objects"] = [_relative_source(o, path.parent) for o in top.get("objects", []) or []]
        sources.append(str(path))
    elif path.suffix.lower() in USER_SUFFIXES or os.sep in text or text.startswith("."):
        if not path.is_file():
            raise AssetError(text, f"no such file; give an existing {', '.join(USER_SUFFIXES)} file, or one of the "
                             f"known objects: {', '.join(known_objects())}")
        if path.suffix.lower() not in USER_SUFFIXES:
            raise AssetError(text, f"unsupported file type '{path.suffix}'; use one of {', '.join(USER_SUFFIXES)}")
        top = {"name": path.stem, "objects": [{"source": str(path.resolve()), "name": path.stem}],
               "description": f"user mesh {path}"}
        sources.append(str(path))
    else:
        p = resolve_preset("object", text, hint=f"or give a path to a {', '.join(USER_SUFFIXES)} file")
        top = config_io.load_yaml(p)
        top.setdefault("name", text)
        sources.append(str(p))
    if up is not None or size is not None:
        objects = top.get("objects") or []
        if len(objects) != 1 or not isinstance(objects[0], dict):
            raise ConfigError(sources[-1], "objects", f"--object-up and --object-size set one object's keys; "
                              f"this scene has {len(objects)}: give them in its YAML instead")
        extra = {"up": up} if up is not None else {}
        if size is not None:
            extra.update(size=size, radius=None)
        top = {**top, "objects": [{**objects[0], **extra}]}
    data = _deep_merge(data, top)
    data = _deep_merge(data, overrides)
    data["source"] = " + ".join(sources)
    return config_io.from_dict(SceneConfig, data, source=sources[-1])


def _substitute(obj, mapping: dict[str, str]):
    if isinstance(obj, str):
        for k, v in mapping.items():
            obj = obj.replace(k, v)
        return obj
    if isinstance(obj, dict):
        return {k: _substitute(v, mapping) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_substitute(v, mapping) for v in obj]
    return obj


def _relative_source(obj, base: Path):
    if isinstance(obj, dict) and isinstance(obj.get("source"), str):
        src = obj["source"]
        if not src.startswith(PYBULLET_PREFIX) and not RANDOM_PATTERN.match(src) and not os.path.isabs(src):
            candidate = base / src
            if candidate.exists():
                obj = {**obj, "source": str(candidate.resolve())}
    return obj


def load_camera_config(path: str | os.PathLike | None = None, **overrides) -> CameraConfig:
    """The wrist camera's image settings from ``sim/camera.yaml`` (or ``path``)."""
    return load_preset(CameraConfig, "camera", path, overrides)


def recorded_camera(run_config: dict, source: str = "config.yaml") -> CameraConfig | None:
    """The camera a run's ``config.yaml`` (``run_config``, read from ``source``) records in
    its ``camera`` section, whatever the camera's file holds now; ``None`` where it records
    none."""
    data = run_config.get("camera")
    if not isinstance(data, dict):
        return None
    return config_io.from_dict(CameraConfig, data, source=source, prefix="camera.")


def load_scene(name_or_path: str | os.PathLike | SceneConfig = "car", **overrides) -> Scene:
    """Resolve a scene (see :func:`load_scene_config` for what ``name_or_path`` may be)."""
    cfg = name_or_path if isinstance(name_or_path, SceneConfig) else load_scene_config(name_or_path, **overrides)
    return _resolve(cfg, _source_stamps(cfg))


def _source_stamps(cfg: SceneConfig) -> tuple:
    """Modification times of the object source files (a changed file is read again)."""
    stamps = []
    for spec in cfg.objects:
        try:
            stamps.append(os.path.getmtime(resolve_source(spec.source, cfg.source)))
        except (AssetError, OSError):
            stamps.append(None)  # reported with its reason when resolved
    return tuple(stamps)


@lru_cache(maxsize=64)
def _resolve(cfg: SceneConfig, stamps: tuple = ()) -> Scene:
    support_z = cfg.table.top_z if cfg.table is not None else cfg.ground.z
    parts: list[ObjectPart] = []
    used_names: set[str] = set()
    tops: dict[str, float] = {}
    for spec, stamp in zip(cfg.objects, stamps or (None,) * len(cfg.objects)):
        raw = raw_parts(spec.source, cfg.source, stamp)
        obj_name = spec.name or _default_name(spec.source)
        base = obj_name
        k = 1
        while obj_name in used_names:
            k += 1
            obj_name = f"{base}_{k}"
        used_names.add(obj_name)
        if spec.stands_on and spec.stands_on not in tops:
            raise ConfigError(cfg.source, f"objects.{obj_name}.stands_on",
                              f"'{spec.stands_on}' is not an object listed before this one; listed: {', '.join(tops) or '(none)'}")
        placed = _place(raw, spec, obj_name, cfg, tops[spec.stands_on] if spec.stands_on else support_z)
        tops[obj_name] = float(np.concatenate([_part_world_points(p) for p in placed])[:, 2].max())
        parts.extend(placed)
    table = legs = pedestal = None
    if cfg.table is not None:
        t = cfg.table
        table = Box("table", t.size, pose_matrix((t.center_xy[0], t.center_xy[1], t.top_z - t.size[2] / 2)), t.color)
        legs = _table_legs(t, cfg.ground.z)
    if cfg.pedestal is not None:
        ph = 0.0 - cfg.ground.z
        pedestal = Box("pedestal", (*cfg.pedestal.size_xy, ph), pose_matrix((0.0, 0.0, cfg.ground.z + ph / 2)),
                       cfg.pedestal.color)
    g = cfg.ground
    ground = Box("ground", (g.size, g.size, 0.02), pose_matrix((0.0, 0.0, g.z - 0.01)), (0.8, 0.8, 0.8, 1.0))
    center, radius = bounding_sphere(np.concatenate([_part_world_points(p) for p in parts]))
    center.setflags(write=False)
    return Scene(cfg, tuple(parts), table, tuple(legs or ()), pedestal, ground, center, radius, support_z)


def _table_legs(t: TableConfig, ground_z: float) -> list[Box]:
    if not t.legs:
        return []
    h = (t.top_z - t.size[2]) - ground_z
    if h <= 0:
        return []
    w = 0.05
    out = []
    for i, (sx, sy) in enumerate(((-1, -1), (-1, 1), (1, -1), (1, 1))):
        x = t.center_xy[0] + sx * (t.size[0] / 2 - w)
        y = t.center_xy[1] + sy * (t.size[1] / 2 - w)
        out.append(Box(f"table_leg_{i}", (w, w, h), pose_matrix((x, y, ground_z + h / 2)), t.color))
    return out


def _default_name(source: str) -> str:
    m = RANDOM_PATTERN.match(source)
    if m:
        return f"random_{m.group(1)}"
    return Path(source.removeprefix(PYBULLET_PREFIX)).stem


def _part_world_points(p: ObjectPart) -> np.ndarray:
    pts = local_points(p.kind, p.path, p.scale, p.size)
    T = p.pose
    return pts @ T[:3, :3].T + T[:3, 3]


_UP_ROTATIONS = {"z": (0.0, 0.0, 0.0), "y": (90.0, 0.0, 0.0), "x": (0.0, -90.0, 0.0)}  # rpy [deg] taking the axis to +z


def source_rotation(spec: ObjectSpec) -> np.ndarray:
    """The rotation (4×4) that stands ``spec``'s source upright: ``up`` first, then
    ``rpy_deg``, then ``yaw_deg`` about the vertical."""
    up = spec.up
    if up is None:
        src = spec.source.removeprefix(PYBULLET_PREFIX)
        up = "y" if Path(src).suffix.lower() in Y_UP_SUFFIXES else "z"
    R_up = pose_matrix((0, 0, 0), np.radians(_UP_ROTATIONS[up]))
    R_rpy = pose_matrix((0, 0, 0), np.radians(spec.rpy_deg))
    R_yaw = pose_matrix((0, 0, 0), (0.0, 0.0, np.radians(spec.yaw_deg)))
    return R_yaw @ R_rpy @ R_up


def _place(raw: tuple[RawPart, ...], spec: ObjectSpec, obj_name: str, cfg: SceneConfig,
           support_z: float) -> list[ObjectPart]:
    """Orient, normalise to the bounding-sphere radius and stand the object on the support."""
    R0 = source_rotation(spec)
    pts = []
    for r in raw:
        T = R0 @ r.pose
        local = local_points(r.kind, r.path, r.scale, r.size)
        pts.append(local @ T[:3, :3].T + T[:3, 3])
    pts = np.concatenate(pts)
    center, radius = bounding_sphere(pts)
    if radius <= 1e-9:
        raise AssetError(spec.source, "the object has no extent (all its geometry is one point)")
    target = spec.radius if spec.radius is not None else (spec.size / 2 if spec.size is not None else cfg.object_radius)
    s = target / radius
    lo, hi = pts.min(0), pts.max(0)
    # world = t + s * (R0 @ pose) @ (scale * v): footprint centre to object_xy + offset, bottom on the support
    t = np.array([cfg.object_xy[0] + spec.offset[0] - s * (lo[0] + hi[0]) / 2,
                  cfg.object_xy[1] + spec.offset[1] - s * (lo[1] + hi[1]) / 2,
                  support_z - s * lo[2]])
    out = []
    for i, r in enumerate(raw):
        T = R0 @ r.pose
        W = np.eye(4)
        W[:3, :3] = T[:3, :3]
        W[:3, 3] = t + s * T[:3, 3]
        rgba = spec.color or r.rgba or ((1.0, 1.0, 1.0, 1.0) if r.textured else cfg.default_color)
        out.append(
            ObjectPart(
                name=f"{obj_name}/{r.link}/{i}",
                object_name=obj_name,
                kind=r.kind,
                path=r.path,
                scale=tuple(float(s * v) for v in r.scale),
                size=tuple(float(s * v) for v in r.size),
                part_to_world=tuple(float(v) for v in W.ravel()),
                rgba=tuple(float(v) for v in rgba),
                textured=r.textured,
            )
        )
    log.debug("object '%s' from %s: %d parts, scale %.4g", obj_name, spec.source, len(out), s)
    return out

