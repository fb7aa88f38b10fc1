"""The simulated world: the arm, its wrist camera and the scene in PyBullet.

:class:`World` connects a PyBullet client (DIRECT by default, GUI on request), loads
the same example-robot-data URDF that :class:`~arm_nbv.robot.Robot` plans with, fixed at
the robot YAML's base pose, and the scene (:mod:`arm_nbv.sim.objects`: floor, pedestal,
table and object parts, the same geometry the planner's coal model checks).

* :meth:`World.capture` renders the wrist camera. Its pose is computed from PyBullet's
  link state of the tool frame times the YAML's ``tool_to_camera``; the image is rendered
  synchronously from that pose, so the image and the pose returned with it always agree.
  The segmentation comes with it: the object's pixels and the arm's. Whether the arm can
  be in the picture at all is :mod:`arm_nbv.sim.visibility`'s.
* :meth:`World.execute` follows a checked trajectory (:mod:`arm_nbv.sim.execution`).
"""

from __future__ import annotations

import logging
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from ..camera import Intrinsics, look_at
from ..robot import Robot
from ..scene import CameraConfig, Scene, load_camera_config, load_scene
from ..validation import check_q
from . import SimError, SimInputError
from .execution import (Contact, ExecutionResult, ExecutionSettings, ExecutionStatus, execute,
                        load_execution_settings)
from .objects import SceneBodies, load_into
from .render import LIGHTING, Lighting, render_view
from .visibility import ArmVisibility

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
            raise SimInputError("noise_std", f"must be >= 0, got {self.noise_std}")
        self.settings = settings if settings is not None else load_execution_settings()
        self.lighting = lighting
        self._noise_rng = np.random.default_rng(seed)
        self._visibility: ArmVisibility | None = None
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
        return check_q("q", q, self.robot, SimInputError)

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
    def robot_in_view(self, camera_to_world: np.ndarray | None = None) -> bool:
        """Whether a link of the arm may appear in the wrist camera's image (at its current
        pose, or at ``camera_to_world``) at the current configuration: conservative, see
        :class:`arm_nbv.sim.visibility.ArmVisibility` (margin 1 cm)."""
        if self._visibility is None:
            self._visibility = ArmVisibility(self.robot, self.intrinsics, self.camera.near)
        T = self.camera_pose() if camera_to_world is None else np.asarray(camera_to_world, float)
        return self._visibility.in_view(self.configuration(), T)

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
        """Follow ``trajectory``: :func:`arm_nbv.sim.execution.execute` in this world."""
        return execute(self, trajectory, mode, verify)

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
