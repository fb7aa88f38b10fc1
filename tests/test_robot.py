"""Robot: camera FK against PyBullet, frame Jacobian against finite differences, coal collisions."""

import math

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from arm_nbv.geometry import Box, Mesh, pose_matrix
from arm_nbv.presets import preset_dir
from arm_nbv.robot import Robot, known_robots, load_robot_config

ROBOTS = known_robots()  # every preset: adding a robot YAML adds it to these tests


@pytest.fixture(scope="module")
def robots():
    return {name: Robot(name) for name in ROBOTS}


def _pybullet_fk(robot: Robot, configurations):
    """Tool-link pose in the world for each configuration, computed by PyBullet (own FK)."""
    import pybullet as pb

    client = pb.connect(pb.DIRECT)
    try:
        base = robot.base_to_world
        body = pb.loadURDF(robot.urdf_path, base[:3, 3].tolist(), Rotation.from_matrix(base[:3, :3]).as_quat().tolist(),
                           useFixedBase=True, physicsClientId=client)
        joints, tool = {}, None
        for j in range(pb.getNumJoints(body, physicsClientId=client)):
            info = pb.getJointInfo(body, j, physicsClientId=client)
            joints[info[1].decode()] = j
            if info[12].decode() == robot.config.tool_frame:
                tool = j
        assert tool is not None
        out = []
        for q in configurations:
            for name, value in zip(robot.joint_names, q):
                pb.resetJointState(body, joints[name], float(value), physicsClientId=client)
            for name, value in robot.config.locked_joints.items():
                pb.resetJointState(body, joints[name], value, physicsClientId=client)
            state = pb.getLinkState(body, tool, computeForwardKinematics=True, physicsClientId=client)
            T = np.eye(4)
            T[:3, :3] = np.reshape(pb.getMatrixFromQuaternion(state[5]), (3, 3))
            T[:3, 3] = state[4]  # URDF link frame, not the inertial frame
            out.append(T)
        return out
    finally:
        pb.disconnect(client)


@pytest.mark.parametrize("name", ROBOTS)
def test_camera_fk_agrees_with_pybullet(robots, name):
    robot = robots[name]
    rng = np.random.default_rng(0)
    qs = [robot.random_configuration(rng) for _ in range(25)]
    tool_to_camera = robot.config.tool_to_camera.matrix
    for q, T_pb in zip(qs, _pybullet_fk(robot, qs)):
        T_tool = robot.frame_pose(q, robot.config.tool_frame)
        assert np.abs(T_tool[:3, 3] - T_pb[:3, 3]).max() < 1e-6
        assert np.abs(T_tool[:3, :3] - T_pb[:3, :3]).max() < 1e-6
        T_cam = robot.camera_pose(q)
        expected = T_pb @ tool_to_camera
        assert np.abs(T_cam[:3, 3] - expected[:3, 3]).max() < 1e-6
        assert np.abs(T_cam[:3, :3] - expected[:3, :3]).max() < 1e-6


def _moved_base_robot(tmp_path, name="ur5"):
    data = yaml.safe_load((preset_dir("robots") / f"{name}.yaml").read_text())
    data["base_pose"] = {"xyz": [0.3, -0.2, 0.75], "rpy_deg": [0.0, 10.0, 35.0]}
    path = tmp_path / f"{name}_moved.yaml"
    path.write_text(yaml.safe_dump(data))
    return Robot(load_robot_config(path))


def test_camera_fk_with_a_moved_base_agrees_with_pybullet(robots, tmp_path):
    robot = _moved_base_robot(tmp_path)
    rng = np.random.default_rng(1)
    qs = [robot.random_configuration(rng) for _ in range(10)]
    for q, T_pb in zip(qs, _pybullet_fk(robot, qs)):
        np.testing.assert_allclose(robot.camera_pose(q), T_pb @ robot.config.tool_to_camera.matrix, atol=1e-6)
        # Same arm, same joint values: only the base pose differs.
        np.testing.assert_allclose(robot.camera_pose(q), robot.base_to_world @ robots["ur5"].camera_pose(q), atol=1e-12)


def _vee(W):
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2.0


def _finite_difference_jacobians(robot, q, h=1e-6):
    J_world = np.zeros((6, robot.nq))
    J_local = np.zeros((6, robot.nq))
    T = robot.camera_pose(q)
    R = T[:3, :3]
    for i in range(robot.nq):
        dq = np.zeros(robot.nq)
        dq[i] = h
        Tp, Tm = robot.camera_pose(q + dq), robot.camera_pose(q - dq)
        v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h)
        J_world[:3, i], J_world[3:, i] = v, _vee(dR @ R.T)
        J_local[:3, i], J_local[3:, i] = R.T @ v, _vee(R.T @ dR)
    return J_world, J_local


@pytest.mark.parametrize("name", ROBOTS + ["moved"])
def test_camera_jacobian_matches_finite_differences(robots, name, tmp_path):
    robot = _moved_base_robot(tmp_path) if name == "moved" else robots[name]
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = robot.random_configuration(rng)
        J_world_fd, J_local_fd = _finite_difference_jacobians(robot, q)
        np.testing.assert_allclose(robot.camera_jacobian(q), J_world_fd, atol=1e-7)
        np.testing.assert_allclose(robot.camera_jacobian(q, reference="local"), J_local_fd, atol=1e-7)
    with pytest.raises(ValueError, match="reference"):
        robot.camera_jacobian(q, reference="base")


@pytest.mark.parametrize("name", ROBOTS)
def test_home_is_collision_free_and_within_limits(robots, name):
    robot = robots[name]
    checker = robot.collision_checker(())
    assert checker.check(robot.home).kind == "free"
    assert checker.is_valid(robot.home) and robot.is_valid(robot.home)
    assert robot.within_limits(robot.home)
    assert robot.camera_geom_id is not None


def test_folded_ur5_is_a_self_collision(robots):
    robot = robots["ur5"]
    checker = robot.collision_checker(())
    # Elbow folded all the way back: the forearm lies on the upper arm, the wrist in the shoulder.
    folded = np.array([0.0, -1.5708, 3.1, -1.5708, -1.5708, 0.0])
    res = checker.check(folded)
    assert res.kind == "self" and not checker.is_free(folded)
    assert res.pair is not None and len(res.pair) == 2
    # Wrist bent into the base: forearm pointing down past the base.
    into_base = np.array([0.0, -0.3, 2.9, 1.2, 1.57, 0.0])
    res = checker.check(into_base)
    assert res.kind == "self" and set(res.pair) == {"base_link_0", "forearm_link_0"}
    # The same arm stretched out is free.
    assert checker.check(np.array([0.0, -1.5708, 0.0, -1.5708, 0.0, 0.0])).kind == "free"


def test_folded_panda_is_a_self_collision(robots):
    robot = robots["panda"]
    checker = robot.collision_checker(())
    # Elbow folded shut (joint 4 at -3 rad): the hand comes back onto the shoulder.
    res = checker.check(np.array([0.0, 0.0, 0.0, -3.0, 0.0, 0.5, 0.0]))
    assert res.kind == "self" and set(res.pair) == {"panda_link1_0", "panda_link7_0"}


def test_a_box_on_the_forearms_path_is_an_environment_collision(robots):
    robot = robots["ur5"]
    q = robot.home.copy()
    # A 6 cm box centred on the midpoint of the forearm (between the elbow and wrist_1 origins).
    elbow = robot.frame_pose(q, "forearm_link")[:3, 3]
    wrist = robot.frame_pose(q, "wrist_1_link")[:3, 3]
    box = Box("block", (0.06, 0.06, 0.06), pose_matrix((elbow + wrist) / 2.0))
    checker = robot.collision_checker((box,))
    res = checker.check(q)
    assert res.kind == "environment" and "obstacle:block" in res.pair
    assert not checker.is_free(q) and not robot.is_free(q, (box,))
    # Moved 30 cm sideways (away from every link) it is not hit.
    far = Box("block", (0.06, 0.06, 0.06), pose_matrix((elbow + wrist) / 2.0 + np.array([0.0, 0.0, 0.6])))
    assert robot.collision_checker((far,)).check(q).kind == "free"


def test_an_obstacles_clearance_counts_as_contact(robots):
    robot = robots["ur5"]
    q = robot.home
    up = np.array([0.0, 0.0, 1.0])
    T = robot.camera_pose(q)

    def plate(depth: float, clearance: float = 0.0) -> Box:
        # a large horizontal plate whose top lies `depth` [m] below the camera
        return Box("plate", (2.0, 2.0, 0.1), pose_matrix(T[:3, 3] - (depth + 0.05) * up), clearance=clearance)

    lo, hi = 0.0, 1.0  # depth below the camera of the robot's lowest point near it, by bisection
    for _ in range(30):
        mid = (lo + hi) / 2
        lo, hi = (lo, mid) if robot.collision_checker((plate(mid),)).is_free(q) else (mid, hi)
    contact = hi
    assert robot.collision_checker((plate(contact + 0.005),)).is_free(q)
    near = robot.collision_checker((plate(contact + 0.005, clearance=0.01),))
    assert near.check(q).kind == "environment" and not near.is_free(q) and not near.is_free_pairwise(q)
    assert robot.collision_checker((plate(contact + 0.015, clearance=0.01),)).is_free(q)
    with pytest.raises(ValueError, match="clearance"):
        Box("plate", (1.0, 1.0, 1.0), clearance=-0.01)


def test_the_camera_housing_cannot_enter_an_obstacle(robots):
    robot = robots["ur5"]
    q = robot.home
    T = robot.camera_pose(q)
    # A thin plate 1 cm behind the lens, across the optical axis: only the housing reaches it.
    centre = T[:3, 3] - 0.01 * T[:3, 2]
    plate = Box("plate", (0.02, 0.02, 0.002), np.block([[T[:3, :3], centre[:, None]], [0, 0, 0, 1]]))
    res = robot.collision_checker((plate,)).check(q)
    assert res.kind == "environment" and "camera_housing" in res.pair
    # The same plate 3 cm in front of the lens touches nothing.
    ahead = T[:3, 3] + 0.03 * T[:3, 2]
    plate2 = Box("plate", (0.02, 0.02, 0.002), np.block([[T[:3, :3], ahead[:, None]], [0, 0, 0, 1]]))
    assert robot.collision_checker((plate2,)).check(q).kind == "free"


def test_mesh_obstacles_collide_and_missing_meshes_are_clear_errors(robots, tmp_path):
    from arm_nbv.errors import AssetError

    robot = robots["ur5"]
    # A unit cube as an OBJ mesh, scaled to 5 cm and put around the camera: its surface cuts
    # the housing (coal meshes are surfaces; a body wholly inside one would not touch it).
    obj = tmp_path / "cube.obj"
    v = [(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
    faces = [(1, 3, 4, 2), (5, 6, 8, 7), (1, 2, 6, 5), (3, 7, 8, 4), (1, 5, 7, 3), (2, 4, 8, 6)]
    lines = [f"v {x} {y} {z}" for x, y, z in v]
    for a, b, c, d in faces:
        lines += [f"f {a} {b} {c}", f"f {a} {c} {d}"]
    obj.write_text("\n".join(lines) + "\n")
    T = robot.camera_pose(robot.home)
    mesh = Mesh("cube", str(obj), (0.05, 0.05, 0.05), pose_matrix(T[:3, 3]))
    assert robot.collision_checker((mesh,)).check(robot.home).kind == "environment"
    with pytest.raises(AssetError, match="does not exist"):
        robot.collision_checker((Mesh("gone", str(tmp_path / "gone.obj")),))


def test_random_configurations_are_within_limits_and_seeded(robots):
    robot = robots["panda"]
    a = [robot.random_configuration(np.random.default_rng(5)) for _ in range(2)]
    np.testing.assert_array_equal(a[0], a[1])
    qs = np.array([robot.random_configuration(np.random.default_rng(i)) for i in range(200)])
    assert np.all(qs >= robot.lower) and np.all(qs <= robot.upper)


def test_limits_come_from_the_urdf_unless_narrowed(robots):
    ur5, panda = robots["ur5"], robots["panda"]
    np.testing.assert_allclose(ur5.lower, [-3.1416] * 6)
    np.testing.assert_allclose(ur5.upper, [3.1416, 0.0, 3.1416, 3.1416, 3.1416, 3.1416])
    np.testing.assert_allclose(panda.upper, panda.model.upperPositionLimit)
    np.testing.assert_allclose(panda.velocity_limits, panda.model.velocityLimit)
    assert panda.nq == 7 and len(panda.joint_names) == 7 and "panda_finger_joint1" not in panda.joint_names
    assert ur5.acceleration_limits.shape == ur5.jerk_limits.shape == (6,)
    assert math.isclose(ur5.velocity_limits[0], 3.15)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_broad_phase_agrees_with_testing_every_pair(robots, name, tmp_path):
    robot = robots[name]
    obj = tmp_path / "tetra.obj"
    obj.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    obstacles = (
        Box("table", (0.8, 1.0, 0.04), pose_matrix((0.55, 0.0, -0.03))),
        Box("post", (0.05, 0.05, 0.6), pose_matrix((0.35, 0.25, 0.3))),
        Mesh("tetra", str(obj), (0.3, 0.3, 0.3), pose_matrix((0.3, -0.3, 0.1))),
    )
    checker = robot.collision_checker(obstacles)
    rng = np.random.default_rng(4)
    kinds = {"free": 0, "self": 0, "environment": 0}
    for _ in range(400):
        q = robot.random_configuration(rng)
        free = checker.is_free(q)
        assert free == checker.is_free_pairwise(q)
        res = checker.check(q)
        assert res.free == free
        kinds[res.kind] += 1
    assert min(kinds.values()) > 10  # all three outcomes were exercised


def test_bad_configurations_and_frames_are_clear_errors(robots):
    robot = robots["ur5"]
    with pytest.raises(ValueError, match="6 joint values .*shoulder_pan_joint"):
        robot.camera_pose(np.zeros(7))
    with pytest.raises(ValueError, match="6 joint values"):
        robot.camera_jacobian(np.zeros(5))
    with pytest.raises(ValueError, match="no frame 'tool9'.*tool0"):
        robot.frame_pose(robot.home, "tool9")
