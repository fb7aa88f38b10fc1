"""The arm: a Pinocchio model from example-robot-data, its wrist camera and coal collisions.

A robot is described by ``robots/<name>.yaml`` (:class:`RobotConfig`). :class:`Robot`
loads the URDF of that example-robot-data model, locks the joints the YAML names (a
gripper's fingers), adds a ``camera`` frame at the YAML's tool → camera mount, and builds
the collision model: self-collision pairs from the URDF's collision meshes minus the
SRDF's disabled pairs and adjacent links, plus run-time obstacles (:mod:`arm_nbv.geometry`)
checked against every moving link.

Frames: the model's universe is the robot base; ``base_to_world`` (YAML ``base_pose``)
places it in the world, so every pose this class returns is in the world frame.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
from example_robot_data.robots_loader import ROBOTS

from .errors import AssetError, ConfigError
from .geometry import Box, Mesh, Obstacle, Pose
from .presets import known_presets, load_preset
from .validation import LIMIT_TOL, check_q

log = logging.getLogger(__name__)

__all__ = ["RobotConfig", "Robot", "CollisionChecker", "CollisionResult", "known_robots", "load_robot_config",
           "BOX_CORNERS", "BOX_TRIANGLES", "geometry_triangles"]


@dataclass(frozen=True)
class RobotConfig:
    """One robot preset (``robots/<name>.yaml``)."""

    name: str
    """Name of the preset (the file stem)."""
    loader: str
    """example-robot-data model name, as in ``example_robot_data.load(loader)``."""
    tool_frame: str
    """Frame of the URDF the camera is mounted on (its z axis is the approach axis)."""
    tool_to_camera: Pose
    """Camera mount: pose of the camera (OpenCV axes, z = optical axis) in the tool frame."""
    acceleration_limits: tuple[float, ...]
    """Per-joint acceleration limits [rad/s²]; the YAML says where they come from."""
    jerk_limits: tuple[float, ...]
    """Per-joint jerk limits [rad/s³]; the YAML says where they come from."""
    home: tuple[float, ...]
    """Home configuration [rad], collision-free."""
    base_pose: Pose = Pose()
    """Pose of the robot base in the world frame."""
    locked_joints: dict[str, float] = field(default_factory=dict)
    """Joints fixed at a value [rad or m] and removed from the planning model (fingers)."""
    lower_limits: tuple[float, ...] | None = None
    """Narrowed lower position limits [rad]; the URDF's when omitted."""
    upper_limits: tuple[float, ...] | None = None
    """Narrowed upper position limits [rad]; the URDF's when omitted."""
    velocity_limits: tuple[float, ...] | None = None
    """Velocity limits [rad/s]; the URDF's when omitted."""
    camera_box_size: tuple[float, float, float] | None = None
    """Edge lengths [m] of the camera housing, a box added to the collision model on the
    tool's link (x, y along the image axes, z along the optical axis). It extends from the
    camera origin (the lens) backwards along the optical axis, so that the camera itself can
    be driven neither into the object nor into the table. ``None``: no housing."""
    srdf: str | None = None
    """SRDF for disabled collision pairs, relative to example-robot-data's ``robots``
    folder; the loader's own SRDF when omitted."""
    source: str = ""
    """File the preset was read from (filled in by the loader)."""


def known_robots() -> list[str]:
    """Names of the robot presets shipped in ``robots/``."""
    return known_presets("robot")


def load_robot_config(name_or_path: str | os.PathLike) -> RobotConfig:
    """Read a robot preset by name (``ur5``) or by path to a YAML file."""
    cfg = load_preset(RobotConfig, "robot", name_or_path, name_key="name")
    return _validate(cfg, cfg.source)


def _validate(cfg: RobotConfig, source: str) -> RobotConfig:
    if cfg.loader not in ROBOTS:
        raise ConfigError(source, "loader", f"unknown example-robot-data model '{cfg.loader}'; known: {', '.join(sorted(ROBOTS))}")
    return RobotConfig(**{**cfg.__dict__, "source": source})


@dataclass(frozen=True)
class CollisionResult:
    """Outcome of one collision check.

    ``kind`` is ``"free"``, ``"self"`` (two links of the arm) or ``"environment"`` (a
    link and an obstacle); ``pair`` names the two geometries of the first contact found.
    """

    kind: str
    pair: tuple[str, str] | None = None

    @property
    def free(self) -> bool:
        return self.kind == "free"


def reduce_locked_joints(config: RobotConfig, full, geometry, urdf_name: str):
    """``(model, geometry)``: ``full`` (a Pinocchio model) and its ``geometry`` model with
    the preset's ``locked_joints`` fixed at their values (a copy of ``geometry`` when none
    are locked). The collision model and the viewer's visual model go through the same
    reduction, so their frames agree."""
    lock_ids, q_ref = [], pin.neutral(full)
    for joint, value in config.locked_joints.items():
        if not full.existJointName(joint):
            raise ConfigError(config.source, f"locked_joints.{joint}", f"no such joint in {urdf_name}")
        jid = full.getJointId(joint)
        lock_ids.append(jid)
        q_ref[full.joints[jid].idx_q] = value
    if lock_ids:
        return pin.buildReducedModel(full, geometry, lock_ids, q_ref)
    return full, geometry.copy()


class Robot:
    """A fixed-base arm with a wrist camera.

    Attributes:
        config: The preset it was built from.
        model: Pinocchio model of the actuated joints (locked joints removed).
        urdf_path: The URDF file; PyBullet loads the same file.
        camera_frame_id: Pinocchio frame id of the camera.
    """

    def __init__(self, config: RobotConfig | str):
        if isinstance(config, str):
            config = load_robot_config(config)
        self.config = config
        loader = ROBOTS[config.loader]()
        self.urdf_path: str = str(Path(loader.df_path).resolve())
        self.package_dirs = [str(Path(loader.model_path).resolve().parent)] if loader.model_path else []
        self.srdf_path = self._resolve_srdf(loader)
        full = loader.robot.model
        full_geom = loader.robot.collision_model

        model, geom = reduce_locked_joints(config, full, full_geom, Path(self.urdf_path).name)
        if model.nq != model.nv:
            kinds = sorted({model.joints[i].shortname() for i in range(1, model.njoints) if model.joints[i].nq != 1})
            raise ConfigError(config.source, "loader", f"'{config.loader}' has joints of types {', '.join(kinds)} "
                              "(continuous or free joints, more than one coordinate each); only 1-dof revolute "
                              "and prismatic joints are supported: lock the others with locked_joints")
        self.model = model
        self.nq = model.nq
        self.joint_names = [model.names[i] for i in range(1, model.njoints)]
        self._check_lengths()

        if not model.existFrame(config.tool_frame):
            raise ConfigError(config.source, "tool_frame", f"no frame '{config.tool_frame}' in {Path(self.urdf_path).name}; "
                              f"frames: {', '.join(f.name for f in model.frames)}")
        tool_id = model.getFrameId(config.tool_frame)
        tool = model.frames[tool_id]
        tool_to_camera = pin.SE3(config.tool_to_camera.matrix)
        self.camera_frame_id = model.addFrame(
            pin.Frame("camera", tool.parentJoint, tool_id, tool.placement * tool_to_camera, pin.FrameType.OP_FRAME)
        )
        self.tool_frame_id = tool_id
        self.data = model.createData()

        self.lower = np.array(config.lower_limits if config.lower_limits is not None else model.lowerPositionLimit, float)
        self.upper = np.array(config.upper_limits if config.upper_limits is not None else model.upperPositionLimit, float)
        self.velocity_limits = np.array(
            config.velocity_limits if config.velocity_limits is not None else model.velocityLimit, float
        )
        self.acceleration_limits = np.array(config.acceleration_limits, float)
        self.jerk_limits = np.array(config.jerk_limits, float)
        self.home = np.array(config.home, float)
        if np.any(self.lower > self.upper):
            raise ConfigError(config.source, "lower_limits", "a lower position limit exceeds its upper limit")
        if np.any(self.home < self.lower - LIMIT_TOL) or np.any(self.home > self.upper + LIMIT_TOL):
            raise ConfigError(config.source, "home", f"home {list(self.home)} lies outside the position limits")
        self.base_to_world = config.base_pose.matrix
        self.world_to_base = np.linalg.inv(self.base_to_world)

        _use_convex_hulls(geom)
        self.geom_model = geom
        self.camera_geom_id: int | None = None
        if config.camera_box_size is not None:
            self._add_camera_box(tool.parentJoint, tool.placement * tool_to_camera)
        self._set_self_collision_pairs()
        self._checkers: dict[tuple, CollisionChecker] = {}

    # ------------------------------------------------------------------ set-up
    def _resolve_srdf(self, loader) -> str | None:
        if self.config.srdf:
            robots_dir = Path(loader.model_path) if loader.model_path else Path(".")
            for candidate in (robots_dir / self.config.srdf, Path(self.config.srdf)):
                if candidate.is_file():
                    return str(candidate.resolve())
            raise ConfigError(self.config.source, "srdf", f"SRDF '{self.config.srdf}' not found under {robots_dir}")
        return getattr(loader, "srdf_path", None) or None

    def _check_lengths(self):
        n, src = self.model.nq, self.config.source
        for key in ("acceleration_limits", "jerk_limits", "home", "lower_limits", "upper_limits", "velocity_limits"):
            value = getattr(self.config, key)
            if value is not None and len(value) != n:
                raise ConfigError(src, key, f"expected {n} values (joints {', '.join(self.joint_names)}), got {len(value)}")
            if key in ("acceleration_limits", "jerk_limits", "velocity_limits") and value is not None and min(value) <= 0:
                raise ConfigError(src, key, "limits must be positive")

    def _add_camera_box(self, joint_id: int, joint_to_camera):
        size = np.asarray(self.config.camera_box_size, float)
        if np.any(size <= 0):
            raise ConfigError(self.config.source, "camera_box_size", f"edge lengths must be positive [m], got {list(size)}")
        camera_to_box = pin.SE3(np.eye(3), np.array([0.0, 0.0, -size[2] / 2.0]))
        obj = pin.GeometryObject("camera_housing", joint_id, self.camera_frame_id, joint_to_camera * camera_to_box,
                                 coal.Box(*size))
        self.camera_geom_id = self.geom_model.addGeometryObject(obj)

    def _set_self_collision_pairs(self):
        geom = self.geom_model
        geom.removeAllCollisionPairs()
        geom.addAllCollisionPairs()
        if self.srdf_path:
            pin.removeCollisionPairs(self.model, geom, self.srdf_path)
        # Geometries on the same joint, or on joints that are parent and child, touch by
        # construction: never a collision worth reporting.
        parents = self.model.parents
        keep = []
        for cp in geom.collisionPairs:
            a, b = geom.geometryObjects[cp.first], geom.geometryObjects[cp.second]
            ja, jb = a.parentJoint, b.parentJoint
            if ja == jb or parents[ja] == jb or parents[jb] == ja:
                continue
            keep.append((cp.first, cp.second))
        geom.removeAllCollisionPairs()
        for i, j in keep:
            geom.addCollisionPair(pin.CollisionPair(i, j))
        self.n_robot_geoms = geom.ngeoms
        self.self_pairs = list(keep)

    # -------------------------------------------------------------- kinematics
    def _q(self, q) -> np.ndarray:
        return check_q("q", q, self)

    def camera_pose(self, q: np.ndarray) -> np.ndarray:
        """``camera_to_world`` (4×4, OpenCV axes) at configuration ``q`` [rad]."""
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return self.base_to_world @ self.data.oMf[self.camera_frame_id].homogeneous

    def frame_pose(self, q: np.ndarray, frame: str) -> np.ndarray:
        """Pose in the world of URDF frame ``frame`` at ``q``."""
        if not self.model.existFrame(frame):
            raise ValueError(f"no frame '{frame}' in {Path(self.urdf_path).name}; "
                             f"frames: {', '.join(f.name for f in self.model.frames)}")
        pin.framesForwardKinematics(self.model, self.data, self._q(q))
        return self.base_to_world @ self.data.oMf[self.model.getFrameId(frame)].homogeneous

    def camera_jacobian(self, q: np.ndarray, reference: str = "world") -> np.ndarray:
        """Frame Jacobian ``(6, nq)`` of the camera: rows are linear [m/rad] then angular.

        ``reference="world"``: the camera origin's velocity and the angular velocity in
        world axes (Pinocchio's LOCAL_WORLD_ALIGNED, rotated by the base pose).
        ``reference="local"``: the twist in the camera's own axes (LOCAL).
        """
        q = self._q(q)
        pin.computeJointJacobians(self.model, self.data, q)  # also updates data.oMi
        pin.updateFramePlacements(self.model, self.data)
        if reference == "local":
            return pin.getFrameJacobian(self.model, self.data, self.camera_frame_id, pin.LOCAL)
        if reference != "world":
            raise ValueError(f"reference must be 'world' or 'local', got '{reference}'")
        J = pin.getFrameJacobian(self.model, self.data, self.camera_frame_id, pin.LOCAL_WORLD_ALIGNED)
        R = self.base_to_world[:3, :3]
        return np.vstack([R @ J[:3], R @ J[3:]])

    def within_limits(self, q: np.ndarray, tol: float = LIMIT_TOL) -> bool:
        q = np.asarray(q, float)
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A configuration drawn uniformly within the position limits."""
        return rng.uniform(self.lower, self.upper)

    # --------------------------------------------------------------- collision
    def collision_checker(self, obstacles: tuple[Obstacle, ...] | list[Obstacle] = ()) -> "CollisionChecker":
        """The checker for this robot among ``obstacles`` (cached per obstacle set)."""
        key = tuple(obstacles)
        checker = self._checkers.get(key)
        if checker is None:
            if len(self._checkers) > 8:
                self._checkers.clear()
            checker = CollisionChecker(self, key)
            self._checkers[key] = checker
        return checker

    def check_collision(self, q: np.ndarray, obstacles=()) -> CollisionResult:
        """Self- and environment collision at ``q`` (see :class:`CollisionChecker`)."""
        return self.collision_checker(obstacles).check(q)

    def is_free(self, q: np.ndarray, obstacles=()) -> bool:
        """True when ``q`` touches neither the arm itself nor ``obstacles``."""
        return self.collision_checker(obstacles).is_free(q)

    def is_valid(self, q: np.ndarray, obstacles=()) -> bool:
        """Within the position limits and collision-free among ``obstacles``."""
        return self.collision_checker(obstacles).is_valid(q)

    def __repr__(self) -> str:
        return f"Robot('{self.config.name}', nq={self.nq}, urdf='{Path(self.urdf_path).name}')"


class CollisionChecker:
    """Collision checks of one robot among a fixed set of obstacles.

    Self pairs come from :class:`Robot`; every obstacle is paired with every robot
    geometry except those on the base (which stands on what it stands on).
    """

    def __init__(self, robot: Robot, obstacles: tuple[Obstacle, ...]):
        self.robot = robot
        self.obstacles = obstacles
        geom = robot.geom_model.copy()
        n_robot = robot.n_robot_geoms
        base_joint_geoms = {i for i in range(n_robot) if geom.geometryObjects[i].parentJoint == 0}
        env_pairs = []
        for ob in obstacles:
            placement = pin.SE3(robot.world_to_base @ ob.pose)
            if isinstance(ob, Box):
                shape = coal.Box(*ob.size)
            elif isinstance(ob, Mesh):
                shape = _load_coal_mesh(ob)
            else:
                raise TypeError(f"unsupported obstacle {ob!r}")
            gid = geom.addGeometryObject(pin.GeometryObject(f"obstacle:{ob.name}", 0, 0, placement, shape))
            for i in range(n_robot):
                if i not in base_joint_geoms:
                    env_pairs.append((i, gid, ob.clearance))
        for i, j, _ in env_pairs:
            geom.addCollisionPair(pin.CollisionPair(i, j))
        self.geom_model = geom
        self.n_self_pairs = len(robot.self_pairs)
        # each obstacle's clearance is coal's security margin on its pairs: closer is a contact
        margins = [(self.n_self_pairs + k, c) for k, (_, _, c) in enumerate(env_pairs) if c > 0]

        def geometry_data():
            data = pin.GeometryData(geom)
            for k, margin in margins:
                data.collisionRequests[k].security_margin = margin
            return data

        self.geom_data = geometry_data()
        self.model_data = robot.model.createData()
        # Broad phase (coal's dynamic AABB tree over the same geometries and active pairs):
        # it skips the pairs whose bounding boxes are apart (faster than testing every pair
        # among a scene's obstacles: docs/motion.md); the narrow phase over all pairs then
        # names the contact when there is one.
        self._broad_data = geometry_data()
        self._broad_model_data = robot.model.createData()
        self._broad = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(robot.model, geom, self._broad_data)

    def check(self, q: np.ndarray) -> CollisionResult:
        """First collision at ``q`` [rad], or ``CollisionResult("free")``."""
        q = np.asarray(q, float)
        if self.is_free(q):
            return CollisionResult("free")
        hit = pin.computeCollisions(self.robot.model, self.model_data, self.geom_model, self.geom_data, q, True)
        if not hit:  # the broad phase saw a contact the pairwise test does not: trust the latter
            return CollisionResult("free")
        for k, res in enumerate(self.geom_data.collisionResults):
            if res.isCollision():
                cp = self.geom_model.collisionPairs[k]
                names = (self.geom_model.geometryObjects[cp.first].name, self.geom_model.geometryObjects[cp.second].name)
                return CollisionResult("self" if k < self.n_self_pairs else "environment", names)
        return CollisionResult("self")

    def is_free(self, q: np.ndarray) -> bool:
        """True when ``q`` touches nothing (the fast path: no report)."""
        return not pin.computeCollisions(self.robot.model, self._broad_model_data, self._broad,
                                               np.asarray(q, float), True)

    def is_free_pairwise(self, q: np.ndarray) -> bool:
        """:meth:`is_free` by testing every pair (no broad phase): the reference."""
        return not pin.computeCollisions(self.robot.model, self.model_data, self.geom_model, self.geom_data,
                                               np.asarray(q, float), True)

    def is_valid(self, q: np.ndarray) -> bool:
        """Within position limits and collision-free."""
        return self.robot.within_limits(q) and self.is_free(q)


def _use_convex_hulls(geom) -> None:
    """Replace every link mesh of ``geom`` by its convex hull (in place).

    PyBullet collides a moving link's mesh as its convex hull; checking the same hulls
    here makes the planner's verdict and the simulator's contacts agree (with the raw
    meshes, coal passed configurations in which PyBullet then saw a few-mm contact).
    The hull contains the mesh, so this errs on the safe side, and convex-convex checks
    (GJK) are faster than mesh-mesh ones.
    """
    for i in range(geom.ngeoms):
        obj = geom.geometryObjects[i]
        shape = obj.geometry
        if isinstance(shape, coal.BVHModelBase) and shape.num_vertices >= 4:
            shape.buildConvexHull(False, "Qt")
            obj.geometry = shape.convex


_MESH_CACHE: dict[tuple, object] = {}


def _load_coal_mesh(ob: Mesh):
    key = (os.path.abspath(ob.path), tuple(ob.scale))
    if key not in _MESH_CACHE:
        if not os.path.isfile(ob.path):
            raise AssetError(ob.path, f"mesh file of obstacle '{ob.name}' does not exist")
        try:
            bvh = coal.MeshLoader().load(ob.path, np.asarray(ob.scale, float))
        except Exception as exc:  # assimp's messages are opaque; name the file instead
            raise AssetError(ob.path, f"coal could not read the mesh of obstacle '{ob.name}' ({exc})") from None
        if bvh.num_tris == 0:
            raise AssetError(ob.path, f"mesh of obstacle '{ob.name}' has no triangles")
        _MESH_CACHE[key] = bvh
    return _MESH_CACHE[key]


BOX_CORNERS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], float)
"""The 8 corners of the cube [-1, 1]³, ``(8, 3)``; scaled by half sizes, a box's vertices."""
BOX_TRIANGLES = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],
                          [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
"""The 12 outward triangles of :data:`BOX_CORNERS`, ``(12, 3)`` vertex indices."""


def geometry_triangles(geometry, fallback_half: float | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """A coal collision geometry as ``(vertices (V, 3) [m], triangles (T, 3))`` in its own frame.

    A mesh gives its triangles, a convex hull (a link's ``points``) the hull's faces, and a
    primitive (``halfSide``, or ``radius`` with an optional ``halfLength``) its bounding
    box. Any other geometry is a cube of half size ``fallback_half`` [m], or None.
    """
    g = geometry
    if hasattr(g, "vertices") and hasattr(g, "num_tris") and g.num_tris > 0:
        verts = np.asarray(g.vertices(), float)
        return verts, np.array([[t[0], t[1], t[2]] for t in (g.tri_indices(k) for k in range(g.num_tris))], int)
    if hasattr(g, "points") and getattr(g, "num_points", 0) >= 4:
        from scipy.spatial import ConvexHull

        verts = np.asarray(g.points(), float)
        return verts, ConvexHull(verts).simplices
    if hasattr(g, "halfSide"):
        half = np.asarray(g.halfSide, float)
    elif hasattr(g, "radius"):
        r = float(g.radius)
        half = np.array([r, r, float(getattr(g, "halfLength", r))])
    elif fallback_half is not None:
        half = np.full(3, float(fallback_half))
    else:
        return None
    return BOX_CORNERS * half, BOX_TRIANGLES
