"""The simulated world: the arm, its wrist camera, the scene, and trajectory execution.

:class:`World` connects a PyBullet client (DIRECT by default, GUI on request), loads
the same example-robot-data URDF that :class:`~arm_nbv.robot.Robot` plans with, fixed at
the robot YAML's base pose, and the scene (:mod:`arm_nbv.sim.objects`: floor, pedestal,
table and object parts, the same geometry the planner's coal model checks).

* :meth:`World.capture` renders the wrist camera. Its pose is computed from PyBullet's
  link state of the tool frame times the YAML's ``tool_to_camera``; the image is rendered
  synchronously from that pose, so the image and the pose returned with it always agree.
  The segmentation comes with it: the object's pixels and the arm's.
* :meth:`World.execute` follows a trajectory that :func:`arm_nbv.motion.check` accepted,
  either kinematically (joint states set sample by sample at the simulation rate) or with
  physics (``POSITION_CONTROL`` motors stepped at the simulation rate, gravity on), and
  reports every contact between the robot and the scene with where and when it happened,
  the tracking error, and whether it ended within the goal tolerance. Under physics it
  also measures, at every simulation step, how far the arm strays from the commanded
  one (joint origins and camera, by Pinocchio's forward kinematics of both
  configurations; to first order a link's displacement is affine along it, so a point on
  the segment between two of them strays no farther than they do, and the link's radius
  adds only its rotation's share) and how close it comes to the object; it stops where the stray
  exceeds ``tracking_margin``, the margin the mission added to the object's clearance.

Execution settings are in ``sim/world.yaml`` (:class:`ExecutionSettings`).
"""

from __future__ import annotations

import enum
import logging
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from .. import config as config_io
from ..camera import Intrinsics, look_at
from ..errors import ArmNbvError, TrajectoryRejected
from ..presets import preset_dir
from ..robot import BOX_CORNERS, Robot, geometry_triangles
from ..scene import CameraConfig, Scene, load_camera_config, load_scene
from .objects import SceneBodies, load_into
from .render import LIGHTING, Lighting, render_view

log = logging.getLogger(__name__)

__all__ = [
    "World",
    "Capture",
    "Contact",
    "ExecutionResult",
    "ExecutionStatus",
    "ExecutionSettings",
    "SimError",
    "load_execution_settings",
]


class SimError(ArmNbvError, ValueError):
    """The simulator was asked for something it cannot do (wrong configuration size,
    no display for a GUI, an unknown execution mode)."""


@dataclass(frozen=True)
class ExecutionSettings:
    """How :meth:`World.execute` follows a trajectory (``sim/world.yaml``)."""

    time_step: float = 1.0 / 240.0
    """Simulation period [s] (PyBullet's default 240 Hz); kinematic mode samples at it too."""
    goal_tolerance: float = 0.01
    """Largest joint error [rad] at the end for the goal to count as reached."""
    kinematic_goal_tolerance: float = 1e-6
    """The same for kinematic execution, which sets the joints exactly [rad]."""
    contact_distance: float = 0.0
    """A robot–scene pair closer than this [m] counts as a contact (0: touching or
    penetrating; negative values tolerate that much penetration)."""
    position_gain: float = 0.5
    """PyBullet motor position gain (``POSITION_CONTROL``)."""
    velocity_gain: float = 1.0
    """PyBullet motor velocity gain."""
    settle_time: float = 0.5
    """Longest time [s] the motors hold the goal after the trajectory's end (physics)."""
    gravity: float = 9.81
    """Gravity [m/s²] along −z in physics mode."""
    stop_on_contact: bool = True
    """Stop executing at the first contact (the robot stays where it touched)."""
    tracking_margin: float = 0.01
    """[m] How far the simulated arm may stray from the commanded one in physics mode: the
    mission plans ``--execution physics`` motions with the object's clearance widened by
    this much, and execution stops (``ExecutionStatus.LEFT_TUBE``) when any joint origin
    or the camera strays farther, so that the arm never uses up the clearance itself."""
    distance_probe: float = 0.1
    """[m] Physics mode: object distances beyond this are not resolved
    (``ExecutionResult.object_distance`` is then ``inf``); each simulation step costs more
    the more of the object lies within it."""
    source: str = ""
    """File it was read from."""

    def __post_init__(self):
        if self.time_step <= 0 or self.goal_tolerance <= 0 or self.kinematic_goal_tolerance <= 0:
            raise ValueError("time_step and goal tolerances must be positive")
        if self.settle_time < 0:
            raise ValueError(f"settle_time must be >= 0 [s], got {self.settle_time}")
        if not 0.0 <= self.tracking_margin < 0.5 or not self.distance_probe > 0:
            raise ValueError(f"need 0 <= tracking_margin < 0.5 and distance_probe > 0 [m], got "
                             f"{self.tracking_margin} and {self.distance_probe}")


def load_execution_settings(path: str | os.PathLike | None = None, **overrides) -> ExecutionSettings:
    """Execution settings from ``sim/world.yaml`` (or ``path``)."""
    path = Path(path) if path is not None else preset_dir("sim") / "world.yaml"
    data = config_io.load_yaml(path)
    data.update(overrides)
    data["source"] = str(path)
    return config_io.from_dict(ExecutionSettings, data, source=str(path))


@dataclass(frozen=True, eq=False)
class Capture:
    """One wrist-camera image and where it was taken.

    Attributes:
        rgb: ``(H, W, 3)`` float32 in [0, 1] (with sensor noise when configured).
        depth: ``(H, W)`` float32 [m] along the optical axis (``far`` where nothing is seen).
        mask: ``(H, W)`` bool, pixels showing the object (segmentation).
        camera_to_world: 4×4, OpenCV axes, from the simulator's link state.
        intrinsics: The camera's intrinsics.
        q: ``(nq,)`` joint configuration [rad] of the robot at the capture.
        arm_mask: ``(H, W)`` bool, pixels showing the arm or its camera housing
            (segmentation; all false when :meth:`World.robot_in_view` ruled the arm out).
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    camera_to_world: np.ndarray
    intrinsics: Intrinsics
    q: np.ndarray
    arm_mask: np.ndarray | None = None

    @property
    def arm_fraction(self) -> float:
        """Share of the image's pixels that show the arm."""
        return float(np.mean(self.arm_mask)) if self.arm_mask is not None else 0.0


class ExecutionStatus(enum.Enum):
    """How an execution ended."""

    SUCCESS = "success"
    """Followed to the end, touched nothing, ended within the goal tolerance."""
    CONTACT = "contact"
    """The robot touched the scene (see ``contacts``)."""
    GOAL_MISSED = "goal_missed"
    """Touched nothing but ended farther than the tolerance from the goal."""
    LEFT_TUBE = "left_tube"
    """Physics mode: the simulated arm strayed farther than ``tracking_margin`` from the
    commanded one, out of what the pre-execution check covered; it stopped there."""


@dataclass(frozen=True)
class Contact:
    """One contact point between a robot link and a scene body."""

    time: float
    """Trajectory time [s] of the sample where it was detected."""
    robot_link: str
    """The robot link (URDF name)."""
    body: str
    """The scene body (``table``, ``ground``, ``pedestal``, ``object:<part>``)."""
    position: tuple[float, float, float]
    """Contact point on the robot, world frame [m]."""
    distance: float
    """Signed distance [m] (negative = penetration)."""

    def __str__(self) -> str:
        x, y, z = self.position
        return (f"{self.robot_link} touched {self.body} at t={self.time:.3f} s, "
                f"({x:.3f}, {y:.3f}, {z:.3f}) m, distance {self.distance * 1e3:.1f} mm")


@dataclass
class _Tracking:
    """What an execution loop measured so far."""

    contacts: list = field(default_factory=list)
    tracking: float = 0.0  # [rad]
    tracking_m: float = 0.0  # [m]
    object_distance: float = float("inf")  # [m]
    sim_time: float = 0.0  # [s]
    left_at: float | None = None  # [s] trajectory time at which the arm left the tube


@dataclass(frozen=True, eq=False)
class ExecutionResult:
    """Outcome of :meth:`World.execute`.

    Attributes:
        status: How it ended.
        contacts: Contacts found (the samples where they happened; empty on success).
        tracking_error: Largest joint error [rad] between commanded and simulated
            configuration during the motion (0 in kinematic mode).
        tracking_error_m: Largest distance [m] between where a joint origin or the camera
            is and where the commanded configuration puts it (0 in kinematic mode).
        object_distance: Physics mode: smallest distance [m] between the arm (camera
            housing included) and the object during the motion, as PyBullet measures it;
            ``inf`` beyond ``distance_probe``. NaN in kinematic mode (not measured: the
            arm is where the checked trajectory puts it).
        goal_error: Largest joint error [rad] at the end with respect to the trajectory's end.
        q_final: ``(nq,)`` configuration [rad] the robot ended at.
        simulated_time: Simulated seconds (trajectory plus settling).
        wall_time: Wall-clock seconds the execution took.
        mode: ``"kinematic"`` or ``"physics"``.
        message: One line for logs.
    """

    status: ExecutionStatus
    contacts: tuple[Contact, ...]
    tracking_error: float
    goal_error: float
    q_final: np.ndarray
    simulated_time: float
    wall_time: float
    mode: str
    message: str = ""
    tracking_error_m: float = 0.0
    object_distance: float = float("nan")

    @property
    def ok(self) -> bool:
        return self.status is ExecutionStatus.SUCCESS

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.simulated_time / self.wall_time if self.wall_time > 0 else float("inf")


class World:
    """PyBullet world of one robot and one scene.

    Args:
        robot: The arm (or a robot preset name).
        scene: The scene (or a name / path understood by :func:`arm_nbv.scene.load_scene`).
        camera: Wrist camera image settings; ``sim/camera.yaml`` when omitted.
        gui: Open PyBullet's GUI (needs a display) instead of DIRECT mode.
        noise_std: Gaussian RGB noise std on the 0–1 scale; the camera config's when ``None``.
        seed: Seed of the noise generator (same seed, same noisy images).
        settings: Execution settings; ``sim/world.yaml`` when omitted.
        lighting: Render lighting (the fixed default of :mod:`arm_nbv.sim.render`).

    Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, robot: Robot | str, scene: Scene | str, camera: CameraConfig | None = None, gui: bool = False,
                 noise_std: float | None = None, seed: int = 0, settings: ExecutionSettings | None = None,
                 lighting: Lighting = LIGHTING):
        self.robot = robot if isinstance(robot, Robot) else Robot(robot)
        self.scene = scene if isinstance(scene, Scene) else load_scene(scene)
        self.camera = camera if camera is not None else load_camera_config()
        self.intrinsics = self.camera.intrinsics
        self.noise_std = float(self.camera.noise_std if noise_std is None else noise_std)
        if self.noise_std < 0:
            raise SimError(f"noise_std must be >= 0, got {self.noise_std}")
        self.settings = settings if settings is not None else load_execution_settings()
        self.lighting = lighting
        self._noise_rng = np.random.default_rng(seed)
        self.client_id = self._connect(gui)
        self.gui = gui
        cid = self.client_id
        try:
            p.setTimeStep(self.settings.time_step, physicsClientId=cid)
            p.setGravity(0, 0, 0, physicsClientId=cid)
            self.bodies: SceneBodies = load_into(cid, self.scene)
            self._load_robot()
            # The wrist camera renders in a second client that holds the scene without the
            # arm (see capture()); same bodies, created in the same order.
            self._view_client = p.connect(p.DIRECT)
            self._view_bodies = load_into(self._view_client, self.scene)
        except Exception:
            p.disconnect(cid)
            if getattr(self, "_view_client", None) is not None:
                p.disconnect(self._view_client)
            raise
        self.set_configuration(self.robot.home)
        if gui:
            c = np.asarray(self.scene.object_center, float)
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=cid)
            p.resetDebugVisualizerCamera(1.4, 35.0, -30.0, (0.5 * c).tolist(), physicsClientId=cid)

    # ------------------------------------------------------------------ set-up
    @staticmethod
    def _connect(gui: bool) -> int:
        if gui:
            if sys.platform.startswith("linux") and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
                raise SimError("--gui needs a display (DISPLAY is not set); run without --gui for DIRECT mode")
            cid = p.connect(p.GUI)
        else:
            cid = p.connect(p.DIRECT)
        if cid < 0:
            raise SimError("could not connect to PyBullet" + (" (GUI mode: is a display available?)" if gui else ""))
        return cid

    def _load_robot(self) -> None:
        cid = self.client_id
        robot = self.robot
        T = robot.base_to_world
        quat = Rotation.from_matrix(T[:3, :3]).as_quat()
        search = robot.package_dirs[0] if robot.package_dirs else str(Path(robot.urdf_path).parent)
        p.setAdditionalSearchPath(search, physicsClientId=cid)
        body = p.loadURDF(robot.urdf_path, basePosition=list(T[:3, 3]), baseOrientation=list(quat),
                          useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=cid)
        if body < 0:
            raise SimError(f"PyBullet could not load {robot.urdf_path}")
        self.robot_id = body
        joints_by_name, links_by_name, parent_joint_type, parent_index = {}, {}, {}, {}
        root = p.getBodyInfo(body, physicsClientId=cid)[0].decode()
        links_by_name[root] = -1
        for j in range(p.getNumJoints(body, physicsClientId=cid)):
            info = p.getJointInfo(body, j, physicsClientId=cid)
            joints_by_name[info[1].decode()] = j
            links_by_name[info[12].decode()] = j
            parent_joint_type[j] = info[2]
            parent_index[j] = info[16]
            p.changeDynamics(body, j, linearDamping=0.0, angularDamping=0.0, physicsClientId=cid)
        self._link_names = {v: k for k, v in links_by_name.items()}
        missing = [n for n in robot.joint_names if n not in joints_by_name]
        if missing:
            raise SimError(f"joints {missing} of the Pinocchio model are not in PyBullet's {Path(robot.urdf_path).name}")
        self.joint_indices = [joints_by_name[n] for n in robot.joint_names]
        self.locked = {joints_by_name[n]: v for n, v in robot.config.locked_joints.items()}
        tool = robot.config.tool_frame
        if tool in links_by_name:
            self.tool_link = links_by_name[tool]
        elif tool in joints_by_name:
            self.tool_link = joints_by_name[tool]
        else:
            raise SimError(f"tool frame '{tool}' is neither a link nor a joint of {Path(robot.urdf_path).name}")
        self.tool_to_camera = robot.config.tool_to_camera.matrix
        self.max_forces = []
        for j in self.joint_indices:
            effort = p.getJointInfo(body, j, physicsClientId=cid)[10]
            self.max_forces.append(float(effort) if effort > 0 else 500.0)

        # Links that no actuated joint moves (the base and what is fixed to it) stand on the
        # pedestal by construction, as in the planner's collision model: never a contact.
        moving = set()
        for j in sorted(parent_joint_type):
            if parent_joint_type[j] != p.JOINT_FIXED or parent_index[j] in moving:
                moving.add(j)
        self.static_links = {-1} | {j for j in parent_joint_type if j not in moving}
        for j, value in self.locked.items():
            p.resetJointState(body, j, value, 0.0, physicsClientId=cid)
            p.setJointMotorControl2(body, j, p.POSITION_CONTROL, targetPosition=value, force=200.0, physicsClientId=cid)
        self._housing_id = None
        if getattr(robot.config, "camera_box_size", None):
            # The camera housing of the robot's collision model (a box behind the lens): a
            # separate body that follows the camera link, drawn and checked like the arm.
            size = np.asarray(robot.config.camera_box_size, float)
            half = list(size / 2)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=[0.15, 0.15, 0.17, 1.0], physicsClientId=cid)
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            self._housing_id = p.createMultiBody(0, col, vis, physicsClientId=cid)
            camera_to_housing = np.eye(4)
            camera_to_housing[2, 3] = -size[2] / 2
            tool_to_housing = self.tool_to_camera @ camera_to_housing
            self._tool_to_housing = (tool_to_housing[:3, 3].tolist(),
                                     Rotation.from_matrix(tool_to_housing[:3, :3]).as_quat().tolist())
            for link in range(-1, p.getNumJoints(body, physicsClientId=cid)):
                p.setCollisionFilterPair(body, self._housing_id, link, -1, 0, physicsClientId=cid)
        # Motors of PyBullet's default velocity controller would resist: disable them until driven.
        p.setJointMotorControlArray(body, self.joint_indices, p.VELOCITY_CONTROL, forces=[0.0] * len(self.joint_indices),
                                    physicsClientId=cid)

    # ------------------------------------------------------------------- state
    def _check_q(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.robot.nq,):
            raise SimError(f"a configuration of {self.robot.config.name} has {self.robot.nq} values "
                           f"({', '.join(self.robot.joint_names)}), got {q.size}")
        if not np.all(np.isfinite(q)):
            raise SimError(f"configuration has non-finite values: {q}")
        return q

    def set_configuration(self, q, qd=None) -> None:
        """Put the robot at ``q`` [rad] (and joint velocities ``qd`` [rad/s]) instantly."""
        q = self._check_q(q)
        qd = np.zeros_like(q) if qd is None else np.asarray(qd, float).reshape(q.shape)
        p.resetJointStatesMultiDof(self.robot_id, self.joint_indices, targetValues=[[float(v)] for v in q],
                                   targetVelocities=[[float(v)] for v in qd], physicsClientId=self.client_id)
        self._sync_housing()

    def _sync_housing(self) -> None:
        """Move the camera housing body to the camera link's current pose."""
        if self._housing_id is None:
            return
        cid = self.client_id
        st = p.getLinkState(self.robot_id, self.tool_link, computeForwardKinematics=True, physicsClientId=cid)
        pos, quat = p.multiplyTransforms(st[4], st[5], *self._tool_to_housing)
        p.resetBasePositionAndOrientation(self._housing_id, pos, quat, physicsClientId=cid)

    def configuration(self) -> np.ndarray:
        """The robot's current joint configuration ``(nq,)`` [rad]."""
        states = p.getJointStates(self.robot_id, self.joint_indices, physicsClientId=self.client_id)
        return np.array([s[0] for s in states])

    def link_pose(self, link: int) -> np.ndarray:
        """World pose (4×4) of robot link ``link`` (its URDF frame) from PyBullet's state."""
        if link == -1:
            pos, quat = p.getBasePositionAndOrientation(self.robot_id, physicsClientId=self.client_id)
        else:
            st = p.getLinkState(self.robot_id, link, computeForwardKinematics=True, physicsClientId=self.client_id)
            pos, quat = st[4], st[5]
        T = np.eye(4)
        T[:3, :3] = np.reshape(p.getMatrixFromQuaternion(quat), (3, 3))
        T[:3, 3] = pos
        return T

    def camera_pose(self) -> np.ndarray:
        """``camera_to_world`` (OpenCV axes) of the wrist camera, from the simulator's link state."""
        return self.link_pose(self.tool_link) @ self.tool_to_camera

    def contacts(self, t: float = 0.0) -> list[Contact]:
        """Every contact between the robot and the scene at the current state.

        One broad-phase pass (``performCollisionDetection``) then the robot's contact
        points; the robot's static links (base, on the pedestal) are not contacts."""
        cid = self.client_id
        limit = self.settings.contact_distance
        p.performCollisionDetection(physicsClientId=cid)
        out = []
        names = self.bodies.names
        for c in p.getContactPoints(bodyA=self.robot_id, physicsClientId=cid):
            body, link, dist = c[2], c[3], c[8]
            if body == self.robot_id or link in self.static_links or dist > limit or body not in names:
                continue
            out.append(Contact(float(t), self._link_names.get(link, str(link)), names[body],
                               tuple(float(v) for v in c[5]), float(dist)))
        if self._housing_id is not None:
            lo, hi = p.getAABB(self._housing_id, -1, physicsClientId=cid)
            pad = max(limit, 0.0) + 1e-4
            near = p.getOverlappingObjects([v - pad for v in lo], [v + pad for v in hi], physicsClientId=cid) or ()
            for body in sorted({b for b, _ in near if b in names}):
                for c in p.getClosestPoints(self._housing_id, body, distance=max(limit, 0.0) + 1e-9, physicsClientId=cid):
                    if c[8] <= limit:
                        out.append(Contact(float(t), "camera_housing", names[body], tuple(float(v) for v in c[5]),
                                           float(c[8])))
        return out

    # ------------------------------------------------------------------ camera
    def _build_view_geometry(self, margin: float = 0.01) -> None:
        """For :meth:`robot_in_view`: every collision geometry of the arm as triangles in its
        joint's frame, pushed out by ``margin`` [m] from its centre, with the 8 corners of
        their bounding box (a quick first test)."""
        robot = self.robot
        geom = robot.geom_model
        unit = BOX_CORNERS
        cam_frame = robot.model.frames[robot.camera_frame_id]
        joint_to_camera = np.linalg.inv(cam_frame.placement.homogeneous)
        items = []
        for i in range(robot.n_robot_geoms):
            ob = geom.geometryObjects[i]
            if ob.name.startswith("camera"):
                continue  # the camera's own housing surrounds the lens
            verts, tris = geometry_triangles(ob.geometry, fallback_half=0.1)
            M = ob.placement.homogeneous
            verts = verts @ M[:3, :3].T + M[:3, 3]
            exact = verts[tris]
            centre = (verts.min(0) + verts.max(0)) / 2
            out = verts - centre
            norm = np.linalg.norm(out, axis=1, keepdims=True)
            verts = verts + margin * out / np.maximum(norm, 1e-12)
            tri_pts = verts[tris]  # (T, 3, 3) in the joint frame
            lo, hi = verts.min(0), verts.max(0)
            corners = lo + (unit + 1) / 2 * (hi - lo)
            if ob.parentJoint == cam_frame.parentJoint:
                # rigid with the camera: seen always or never, decided once on the exact
                # geometry (no margin: a hand's fingers pass close to the field of view)
                if not self._triangles_in_view(exact, joint_to_camera):
                    continue
            items.append((int(ob.parentJoint), corners, tri_pts))
        self._view_geometry = items
        self._pin_data = robot.model.createData()

    def _triangles_in_view(self, tri_pts: np.ndarray, to_camera: np.ndarray) -> bool:
        """Whether any triangle ``(T, 3, 3)`` (mapped by ``to_camera``) overlaps the image:
        each triangle is clipped by the near plane and its projection bounded by a box."""
        K, near = self.intrinsics, self.camera.near
        P = tri_pts @ to_camera[:3, :3].T + to_camera[:3, 3]
        z = P[..., 2]
        front = z >= near
        keep = front.any(1)
        if not keep.any():
            return False
        P, z, front = P[keep], z[keep], front[keep]
        pts = [np.where(front[..., None], P, np.nan)]
        for i, j in ((0, 1), (1, 2), (2, 0)):
            a, b = P[:, i], P[:, j]
            za, zb = z[:, i], z[:, j]
            cross = front[:, i] != front[:, j]
            with np.errstate(divide="ignore", invalid="ignore"):
                s_ = (near - za) / (zb - za)
                q = a + s_[:, None] * (b - a)
            pts.append(np.where(cross[:, None], q, np.nan)[:, None])
        Q = np.concatenate(pts, 1)  # (T, 6, 3): front vertices and near-plane crossings
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K.fx * Q[..., 0] / Q[..., 2] + K.cx
            v = K.fy * Q[..., 1] / Q[..., 2] + K.cy
        u0, u1 = np.nanmin(u, 1), np.nanmax(u, 1)
        v0, v1 = np.nanmin(v, 1), np.nanmax(v, 1)
        m = 2.0  # [px]
        hit = (u1 >= -m) & (u0 <= K.width + m) & (v1 >= -m) & (v0 <= K.height + m)
        return bool(hit.any())

    def robot_in_view(self, camera_to_world: np.ndarray | None = None) -> bool:
        """Whether a link of the arm may appear in the wrist camera's image.

        Every collision geometry of the arm (Pinocchio's model of the same URDF PyBullet
        draws), pushed out by 1 cm, is tested against the view frustum: first its bounding
        box in its joint's frame against the frustum's planes, then, if that cannot rule
        it out, each of its triangles, clipped by the near plane, by the box around its
        projection. Conservative: ``True`` can be a false alarm, ``False`` is certain up
        to the margin."""
        import pinocchio as pin

        if not hasattr(self, "_view_geometry"):
            self._build_view_geometry()
        T = self.camera_pose() if camera_to_world is None else np.asarray(camera_to_world, float)
        pin.forwardKinematics(self.robot.model, self._pin_data, self.configuration())
        world_to_camera = np.linalg.inv(T) @ self.robot.base_to_world
        K, near = self.intrinsics, self.camera.near
        for j, corners, tri_pts in self._view_geometry:
            M = world_to_camera @ self._pin_data.oMi[j].homogeneous
            c = corners @ M[:3, :3].T + M[:3, 3]
            x, y, z = c[:, 0], c[:, 1], c[:, 2]
            if np.all(z < near):
                continue
            if np.all(x < -K.cx * z / K.fx) or np.all(x > (K.width - K.cx) * z / K.fx):
                continue
            if np.all(y < -K.cy * z / K.fy) or np.all(y > (K.height - K.cy) * z / K.fy):
                continue
            if self._triangles_in_view(tri_pts, M):
                return True
        return False

    def capture(self, rng: np.random.Generator | None = None) -> Capture:
        """Render the wrist camera at the robot's current state; the sensor noise is drawn
        from ``rng`` (the world's own generator, seeded by ``seed``, when ``None``).

        The pose is read from PyBullet's link state and the image rendered from exactly
        that pose before returning (nothing is asynchronous).

        The arm's ~100k-triangle visual meshes would triple the render time, and a wrist
        camera looks away from its arm; so the image is rendered in a client holding the
        scene alone, unless :meth:`robot_in_view` says a link may be in the field of view,
        in which case it is rendered with the arm."""
        camera_to_world = self.camera_pose()
        if self.robot_in_view(camera_to_world):
            client, bodies = self.client_id, self.bodies
        else:
            client, bodies = self._view_client, self._view_bodies
        rgb, depth, seg = render_view(client, camera_to_world, self.intrinsics, self.camera.near, self.camera.far,
                                      self.lighting)
        if self.noise_std > 0:
            rgb = np.clip(rgb + (self._noise_rng if rng is None else rng).normal(0.0, self.noise_std, rgb.shape), 0.0, 1.0).astype(np.float32)
        mask = np.isin(seg, bodies.object_ids)
        arm = (seg == self.robot_id) if client == self.client_id else np.zeros(seg.shape, bool)
        if client == self.client_id and self._housing_id is not None:
            arm |= seg == self._housing_id
        return Capture(rgb, depth, mask, camera_to_world, self.intrinsics, self.configuration(), arm)

    def third_person_image(self, width: int = 480, height: int = 360, fov_deg: float = 50.0) -> np.ndarray:
        """An ``(height, width, 3)`` float32 image from a fixed camera beside the scene that
        shows the arm and the object (for mission videos)."""
        c = np.asarray(self.scene.object_center, float)
        target = 0.5 * c + 0.5 * np.array([0.0, 0.0, 0.25])
        eye = target + np.array([0.3, -1.05, 0.55])
        K = Intrinsics.from_fov(width, height, fov_deg)
        rgb, _, _ = render_view(self.client_id, look_at(eye, target), K, 0.05, 6.0, self.lighting)
        return rgb

    # --------------------------------------------------------------- execution
    def execute(self, trajectory, mode: str = "kinematic", verify: bool = True) -> ExecutionResult:
        """Follow ``trajectory`` (an :class:`arm_nbv.motion.Trajectory`).

        Args:
            trajectory: The timed trajectory; it must start at the robot's current configuration.
            mode: ``"kinematic"`` (joint states set sample by sample) or ``"physics"``
                (position-controlled motors stepped at the simulation rate).
            verify: Run :func:`arm_nbv.motion.check` first and refuse a failing trajectory.
                ``False`` skips it (to test the simulator's own contact detection).

        Returns:
            The outcome; contacts and a missed goal are values, not exceptions.

        Raises:
            TrajectoryRejected: ``verify`` and the pre-execution check failed.
            SimError: an unknown mode, a trajectory for another robot, or one that does not
                start where the robot is.
        """
        if mode not in ("kinematic", "physics"):
            raise SimError(f"execution mode must be 'kinematic' or 'physics', got '{mode}'")
        s = self.settings
        if verify:
            from .. import motion

            report = motion.check(trajectory, self.robot, self.scene.obstacles, s.time_step)
            if not report.ok:
                raise TrajectoryRejected(report)
        t, q, qd, _ = trajectory.sample_uniform(s.time_step)
        q = np.asarray(q, float)
        qd = np.asarray(qd, float)
        if q.ndim != 2 or q.shape[1] != self.robot.nq:
            raise SimError(f"trajectory has {q.shape[-1]} joints, {self.robot.config.name} has {self.robot.nq}")
        q_goal = np.asarray(trajectory.q_end, float)
        offset = float(np.max(np.abs(self.configuration() - q[0])))
        if offset > s.goal_tolerance:
            raise SimError(f"the trajectory starts {offset:.4f} rad away from the robot's configuration "
                           f"(tolerance {s.goal_tolerance:g} rad); plan from World.configuration()")
        start = time.perf_counter()
        if mode == "kinematic":
            track = self._execute_kinematic(t, q, qd)
            tol = s.kinematic_goal_tolerance
        else:
            track = self._execute_physics(t, q, qd, q_goal)
            tol = s.goal_tolerance
        contacts = track.contacts
        wall = time.perf_counter() - start
        q_final = self.configuration()
        goal_error = float(np.max(np.abs(q_final - q_goal)))
        if contacts:
            status = ExecutionStatus.CONTACT
            first = contacts[0]
            message = f"contact: {first}" + (f" (+{len(contacts) - 1} more points)" if len(contacts) > 1 else "")
        elif track.left_at is not None:
            status = ExecutionStatus.LEFT_TUBE
            message = (f"stopped at t={track.left_at:.3f} s: the arm strayed {track.tracking_m * 1e3:.1f} mm from the "
                       f"commanded motion (tracking_margin {s.tracking_margin * 1e3:.1f} mm)")
        elif goal_error > tol:
            status = ExecutionStatus.GOAL_MISSED
            message = f"ended {goal_error:.4f} rad from the goal (tolerance {tol:g} rad)"
        else:
            status = ExecutionStatus.SUCCESS
            message = (f"reached the goal ({goal_error:.2e} rad), max tracking error {track.tracking:.2e} rad / "
                       f"{track.tracking_m * 1e3:.2f} mm, closest to the object {track.object_distance * 1e3:.1f} mm")
        log.info("execute (%s): %s", mode, message)
        return ExecutionResult(status, tuple(contacts), float(track.tracking), goal_error, q_final,
                               float(track.sim_time), wall, mode, message, float(track.tracking_m),
                               float(track.object_distance))

    def object_distance(self) -> float:
        """Smallest distance [m] between the arm (camera housing included, its static base
        links not) and the object's parts at the current state; ``inf`` when farther than
        ``distance_probe``."""
        cid, probe = self.client_id, self.settings.distance_probe
        best = float("inf")
        for body in self.bodies.part_bodies:
            for c in p.getClosestPoints(self.robot_id, body, distance=probe, physicsClientId=cid):
                if c[3] not in self.static_links:
                    best = min(best, float(c[8]))
            if self._housing_id is not None:
                for c in p.getClosestPoints(self._housing_id, body, distance=probe, physicsClientId=cid):
                    best = min(best, float(c[8]))
        return best

    def _key_points(self, q: np.ndarray) -> np.ndarray:
        """``(njoints, 3)`` [m] world positions of every joint origin and of the camera at ``q``
        (Pinocchio's model of the arm PyBullet simulates)."""
        import pinocchio as pin

        robot = self.robot
        if not hasattr(self, "_track_data"):
            self._track_data = robot.model.createData()
        data = self._track_data
        pin.forwardKinematics(robot.model, data, q)
        pin.updateFramePlacement(robot.model, data, robot.camera_frame_id)
        pts = [data.oMi[j].translation for j in range(1, robot.model.njoints)]
        pts.append(data.oMf[robot.camera_frame_id].translation)
        return np.asarray(pts, float)

    def _execute_kinematic(self, t, q, qd) -> "_Tracking":
        track = _Tracking(object_distance=float("nan"))
        for k in range(len(t)):
            self.set_configuration(q[k], qd[k])
            found = self.contacts(t[k])
            if found:
                track.contacts.extend(found)
                if self.settings.stop_on_contact:
                    break
        self.set_configuration(self.configuration())  # zero velocities: the robot stands still
        track.sim_time = float(t[-1]) if len(t) else 0.0
        return track

    def _execute_physics(self, t, q, qd, q_goal) -> "_Tracking":
        cid, s, body, idx = self.client_id, self.settings, self.robot_id, self.joint_indices
        n = len(idx)
        p.setGravity(0, 0, -s.gravity, physicsClientId=cid)
        kp, kv = [s.position_gain] * n, [s.velocity_gain] * n
        track = _Tracking()

        def follow(k_time: float, q_cmd: np.ndarray) -> bool:
            """One simulated step's bookkeeping; whether execution must stop."""
            q_sim = self.configuration()
            track.tracking = max(track.tracking, float(np.max(np.abs(q_sim - q_cmd))))
            stray = float(np.max(np.linalg.norm(self._key_points(q_sim) - self._key_points(q_cmd), axis=1)))
            track.tracking_m = max(track.tracking_m, stray)
            track.object_distance = min(track.object_distance, self.object_distance())
            found = self.contacts(k_time)
            if found:
                track.contacts.extend(found)
                return s.stop_on_contact
            if s.tracking_margin > 0 and stray > s.tracking_margin:
                track.left_at = k_time
                return True
            return False

        try:
            self.set_configuration(q[0], qd[0])
            for k in range(1, len(t)):
                p.setJointMotorControlArray(body, idx, p.POSITION_CONTROL, targetPositions=list(q[k]),
                                            targetVelocities=list(qd[k]), forces=self.max_forces,
                                            positionGains=kp, velocityGains=kv, physicsClientId=cid)
                p.stepSimulation(physicsClientId=cid)
                self._sync_housing()
                track.sim_time += s.time_step
                if follow(float(t[k]), q[k]):
                    return track
            # hold the goal until the joints settle within tolerance (or settle_time runs out)
            zeros = [0.0] * n
            for _ in range(int(round(s.settle_time / s.time_step))):
                if np.max(np.abs(self.configuration() - q_goal)) < 0.1 * s.goal_tolerance:
                    break
                p.setJointMotorControlArray(body, idx, p.POSITION_CONTROL, targetPositions=list(q_goal),
                                            targetVelocities=zeros, forces=self.max_forces,
                                            positionGains=kp, velocityGains=kv, physicsClientId=cid)
                p.stepSimulation(physicsClientId=cid)
                self._sync_housing()
                track.sim_time += s.time_step
                if follow(float(t[-1]) + track.sim_time, q_goal):
                    break
            return track
        finally:
            p.setGravity(0, 0, 0, physicsClientId=cid)
            p.setJointMotorControlArray(body, idx, p.VELOCITY_CONTROL, forces=[0.0] * n, physicsClientId=cid)
            self.set_configuration(self.configuration())

    # --------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Disconnect the PyBullet client (idempotent)."""
        for attr in ("client_id", "_view_client"):
            cid = getattr(self, attr, None)
            if cid is not None:
                try:
                    p.disconnect(cid)
                except p.error:
                    pass
                setattr(self, attr, None)

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        return f"World(robot='{self.robot.config.name}', scene='{self.scene.name}', client={self.client_id})"
