"""Trajectory execution in the simulated world: kinematic or with physics.

:func:`execute` (what :meth:`World.execute` runs) follows a trajectory that
:func:`arm_nbv.motion.check` accepted, either kinematically (joint states set sample by
sample at the simulation rate) or with physics (``POSITION_CONTROL`` motors stepped at the
simulation rate, gravity on), and reports every contact between the robot and the scene
with where and when it happened, the tracking error, and whether it ended within the goal
tolerance. Under physics it also measures, at every simulation step, how far the arm strays
from the commanded one (joint origins and camera, by Pinocchio's forward kinematics of both
configurations; to first order a link's displacement is affine along it, so a point on the
segment between two of them strays no farther than they do, and the link's radius adds
only its rotation's share) and how close it comes to the object; it stops where the stray
exceeds ``tracking_margin``, the margin the mission added to the object's clearance.

Execution settings are in ``sim/world.yaml`` (:class:`ExecutionSettings`).
"""

from __future__ import annotations

import enum
import logging
import os
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin
import pybullet as p

from .. import motion
from ..errors import TrajectoryRejected
from ..presets import load_preset
from ..robot import Robot
from . import SimInputError

if TYPE_CHECKING:
    from .world import World

log = logging.getLogger(__name__)

__all__ = ["ExecutionSettings", "load_execution_settings", "ExecutionStatus", "Contact", "ExecutionResult", "execute",
           "key_points"]


@dataclass(frozen=True)
class ExecutionSettings:
    """How :func:`execute` follows a trajectory (``sim/world.yaml``)."""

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
    return load_preset(ExecutionSettings, "execution", path, overrides)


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
    """Outcome of :func:`execute`.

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


def execute(world: "World", trajectory, mode: str = "kinematic", verify: bool = True) -> ExecutionResult:
    """Follow ``trajectory`` (an :class:`arm_nbv.motion.Trajectory`) in ``world``.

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
        SimInputError: an unknown mode, a trajectory for another robot, or one that does
            not start where the robot is.
    """
    if mode not in ("kinematic", "physics"):
        raise SimInputError("mode", f"execution mode must be 'kinematic' or 'physics', got '{mode}'")
    s = world.settings
    if verify:
        report = motion.check(trajectory, world.robot, world.scene.obstacles, s.time_step)
        if not report.ok:
            raise TrajectoryRejected(report)
    t, q, qd, _ = trajectory.sample_uniform(s.time_step)
    q = np.asarray(q, float)
    qd = np.asarray(qd, float)
    if q.ndim != 2 or q.shape[1] != world.robot.nq:
        raise SimInputError("trajectory", f"trajectory has {q.shape[-1]} joints, {world.robot.config.name} has "
                            f"{world.robot.nq}")
    q_goal = np.asarray(trajectory.q_end, float)
    offset = float(np.max(np.abs(world.configuration() - q[0])))
    if offset > s.goal_tolerance:
        raise SimInputError("trajectory", f"the trajectory starts {offset:.4f} rad away from the robot's "
                            f"configuration (tolerance {s.goal_tolerance:g} rad); plan from World.configuration()")
    start = time.perf_counter()
    if mode == "kinematic":
        track = _execute_kinematic(world, t, q, qd)
        tol = s.kinematic_goal_tolerance
    else:
        track = _execute_physics(world, t, q, qd, q_goal)
        tol = s.goal_tolerance
    contacts = track.contacts
    wall = time.perf_counter() - start
    q_final = world.configuration()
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


def key_points(robot: Robot, data, q: np.ndarray) -> np.ndarray:
    """``(njoints, 3)`` [m] world positions of every joint origin and of the camera at ``q``
    (Pinocchio's model of the arm PyBullet simulates; ``data`` its ``createData()``)."""
    pin.forwardKinematics(robot.model, data, q)
    pin.updateFramePlacement(robot.model, data, robot.camera_frame_id)
    pts = [data.oMi[j].translation for j in range(1, robot.model.njoints)]
    pts.append(data.oMf[robot.camera_frame_id].translation)
    return np.asarray(pts, float)


def _execute_kinematic(world: "World", t, q, qd) -> _Tracking:
    track = _Tracking(object_distance=float("nan"))
    for k in range(len(t)):
        world.set_configuration(q[k], qd[k])
        found = world.contacts(t[k])
        if found:
            track.contacts.extend(found)
            if world.settings.stop_on_contact:
                break
    world.set_configuration(world.configuration())  # zero velocities: the robot stands still
    track.sim_time = float(t[-1]) if len(t) else 0.0
    return track

def _execute_physics(world: "World", t, q, qd, q_goal) -> _Tracking:
    cid, s, body, idx = world.client_id, world.settings, world.robot_id, world.joint_indices
    n = len(idx)
    p.setGravity(0, 0, -s.gravity, physicsClientId=cid)
    kp, kv = [s.position_gain] * n, [s.velocity_gain] * n
    track = _Tracking()
    data = world.robot.model.createData()

    def follow(k_time: float, q_cmd: np.ndarray) -> bool:
        """One simulated step's bookkeeping; whether execution must stop."""
        q_sim = world.configuration()
        track.tracking = max(track.tracking, float(np.max(np.abs(q_sim - q_cmd))))
        stray = float(np.max(np.linalg.norm(key_points(world.robot, data, q_sim) - key_points(world.robot, data, q_cmd), axis=1)))
        track.tracking_m = max(track.tracking_m, stray)
        track.object_distance = min(track.object_distance, world.object_distance())
        found = world.contacts(k_time)
        if found:
            track.contacts.extend(found)
            return s.stop_on_contact
        if s.tracking_margin > 0 and stray > s.tracking_margin:
            track.left_at = k_time
            return True
        return False

    try:
        world.set_configuration(q[0], qd[0])
        for k in range(1, len(t)):
            p.setJointMotorControlArray(body, idx, p.POSITION_CONTROL, targetPositions=list(q[k]),
                                        targetVelocities=list(qd[k]), forces=world.max_forces,
                                        positionGains=kp, velocityGains=kv, physicsClientId=cid)
            p.stepSimulation(physicsClientId=cid)
            world._sync_housing()
            track.sim_time += s.time_step
            if follow(float(t[k]), q[k]):
                return track
        # hold the goal until the joints settle within tolerance (or settle_time runs out)
        zeros = [0.0] * n
        for _ in range(int(round(s.settle_time / s.time_step))):
            if np.max(np.abs(world.configuration() - q_goal)) < 0.1 * s.goal_tolerance:
                break
            p.setJointMotorControlArray(body, idx, p.POSITION_CONTROL, targetPositions=list(q_goal),
                                        targetVelocities=zeros, forces=world.max_forces,
                                        positionGains=kp, velocityGains=kv, physicsClientId=cid)
            p.stepSimulation(physicsClientId=cid)
            world._sync_housing()
            track.sim_time += s.time_step
            if follow(float(t[-1]) + track.sim_time, q_goal):
                break
        return track
    finally:
        p.setGravity(0, 0, 0, physicsClientId=cid)
        p.setJointMotorControlArray(body, idx, p.VELOCITY_CONTROL, forces=[0.0] * n, physicsClientId=cid)
        world.set_configuration(world.configuration())
