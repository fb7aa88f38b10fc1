"""Tests of arm_nbv.sim: rendering, the wrist camera, execution in PyBullet.

References are derived: a camera looking straight down at a plane sees it at one depth
along the optical axis (its height above it); the object's bounding-sphere centre
projects to the image centre for a view that looks at it; the simulator's camera pose
is compared with Pinocchio's FK; a trajectory planned by OMPL and timed by Ruckig ends
where it was planned to; one driven into the table is reported, where coal says it
collides.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pybullet as p
import pytest

from arm_nbv import motion, reach, views
from arm_nbv.camera import look_at, project
from arm_nbv.errors import ArmNbvError, TrajectoryRejected
from arm_nbv.geometry import angle_between_rotations
from arm_nbv.robot import Robot
from arm_nbv.scene import load_camera_config, load_scene
from arm_nbv.sim import ExecutionStatus, World
from arm_nbv.sim.objects import load_into, remove
from arm_nbv.sim.render import linearize_depth, render_view
from arm_nbv.sim.world import ExecutionSettings, SimError

CATALOGUE = ["car", "duck", "teddy", "mug", "indoor", "random:000", "random:500"]


@pytest.fixture(scope="module")
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(cid)


@pytest.fixture(scope="module")
def camera():
    return load_camera_config()


@pytest.fixture(scope="module")
def ur5():
    return Robot("ur5")


@pytest.fixture(scope="module")
def panda():
    return Robot("panda")


@pytest.fixture(scope="module")
def ur5_world(ur5):
    with World(ur5, "car") as w:
        yield w


def _view(scene, elevation_deg, azimuth_deg, radius=None, roll=0.0):
    c = np.asarray(scene.object_center)
    r = scene.config.hemisphere.radius if radius is None else radius
    e, a = np.radians(elevation_deg), np.radians(azimuth_deg)
    return look_at(c + r * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)]), c, roll=roll)


# ------------------------------------------------------------------------- rendering
def test_depth_of_a_plane_seen_straight_down_is_the_height(client, camera):
    scene = load_scene("duck", table=None, walls=None)  # the object on the floor, nothing else around
    p.resetSimulation(physicsClientId=client)
    load_into(client, scene)
    ground = scene.config.ground.z
    for height in (0.3, 0.8, 1.7):
        T = look_at(np.array([1.2, 1.0, ground + height]), np.array([1.2, 1.0, ground]), up=np.array([1.0, 0, 0]))
        rgb, depth, seg = render_view(client, T, camera.intrinsics, camera.near, camera.far)
        assert rgb.dtype == np.float32 and rgb.shape == (200, 200, 3) and 0 <= rgb.min() and rgb.max() <= 1
        # every pixel sees the floor at the same depth along the optical axis (to the z-buffer's precision)
        np.testing.assert_allclose(depth, height - 5e-4, atol=2e-3 * height)
        assert rgb.std() > 0.05  # the checkerboard is there (squares of 0.8 and 0.6 grey: std 0.1)


def test_table_top_depth_and_checkerboard(client, camera):
    scene = load_scene("car")
    p.resetSimulation(physicsClientId=client)
    bodies = load_into(client, scene)
    top = scene.config.table.top_z
    h = 0.4  # the view's footprint stays on the table top, clear of the object
    T = look_at(np.array([0.72, 0.3, top + h]), np.array([0.72, 0.3, top]), up=np.array([1.0, 0, 0]))
    rgb, depth, seg = render_view(client, T, camera.intrinsics, camera.near, camera.far)
    np.testing.assert_allclose(depth, h - 5e-4, atol=2e-3)
    assert not np.isin(seg, bodies.object_ids).any()
    grey = rgb.mean(-1)
    assert (grey > 0.72).mean() > 0.3 and (grey < 0.68).mean() > 0.3  # light (0.8) and dark (0.6) squares
    # squares of checker_square seen from h: about checker_square / h * fy pixels wide
    fy = camera.intrinsics.fy
    row = grey[100] > 0.7
    edges = np.flatnonzero(np.diff(row.astype(int)))
    assert len(edges) >= 2
    assert np.median(np.diff(edges)) == pytest.approx(scene.config.checker_square / h * fy, rel=0.1)


def test_walls_leave_no_empty_sky_and_are_no_obstacle(client, camera):
    scene = load_scene("car")
    p.resetSimulation(physicsClientId=client)
    bodies = load_into(client, scene)
    assert "walls" in bodies.names.values() and "walls" not in [o.name for o in scene.obstacles]
    assert all(bodies.names[b] != "walls" for b in bodies.collision_bodies)
    lowest = scene.config.hemisphere.min_elevation_deg
    for azimuth in range(0, 360, 45):
        for roll in (0.0, np.pi / 4):  # a rolled camera shows the most above the horizon in a corner
            T = _view(scene, lowest, azimuth, radius=1.2 * scene.config.hemisphere.radius, roll=roll)
            rgb, depth, seg = render_view(client, T, camera.intrinsics, camera.near, camera.far)
            assert depth.max() < camera.far - 0.05, (azimuth, roll)  # every pixel hits a surface
            assert rgb.max() < 0.98  # and none is saturated
    # the sky is back without them: the same low view sees past the floor
    p.resetSimulation(physicsClientId=client)
    load_into(client, load_scene("car", walls=None))
    _, depth, _ = render_view(client, _view(scene, lowest, 0.0, radius=1.2 * scene.config.hemisphere.radius),
                              camera.intrinsics, camera.near, camera.far)
    assert (depth >= camera.far - 1e-3).mean() > 0.02


def test_linearize_depth_inverts_the_projection():
    near, far = 0.02, 3.0
    z = np.array([0.02, 0.1, 0.5, 2.9])
    zbuf = (far + near) / (far - near) / 2 + 0.5 - far * near / (far - near) / z
    np.testing.assert_allclose(linearize_depth(zbuf, near, far), z, rtol=1e-4)


@pytest.mark.parametrize("name", CATALOGUE)
def test_every_catalogue_object_covers_a_sensible_share_of_the_image(client, camera, name):
    scene = load_scene(name)
    p.resetSimulation(physicsClientId=client)
    bodies = load_into(client, scene)
    K = camera.intrinsics
    for elevation, azimuth in ((20, 180), (50, 60), (85, 300)):
        T = _view(scene, elevation, azimuth)
        rgb, depth, seg = render_view(client, T, K, camera.near, camera.far)
        mask = np.isin(seg, bodies.object_ids)
        share = mask.mean()
        assert 0.03 < share < 0.6, (name, elevation, azimuth, share)
        # not clipped by the image border: the object stays inside a 2-pixel frame
        assert not (mask[:2].any() or mask[-2:].any() or mask[:, :2].any() or mask[:, -2:].any()) or name == "indoor"
        # the bounding-sphere centre projects to the image centre, and the mask is around it
        uv, _ = project(np.asarray(scene.object_center)[None], T, K)
        np.testing.assert_allclose(uv[0], [K.cx, K.cy], atol=1e-6)
        vs, us = np.nonzero(mask)
        assert abs(us.mean() - K.cx) < 0.25 * K.width and abs(vs.mean() - K.cy) < 0.25 * K.height
        # the object is nearer than the hemisphere radius + its radius, farther than radius − its radius
        d = depth[mask]
        r, R = scene.object_radius, scene.config.hemisphere.radius
        assert d.min() > R - r - 0.02 and d.min() < R + 0.01
        # object pixels are not black and not the background
        assert rgb[mask].mean() > 0.08


def test_remove_takes_the_scene_out_of_the_client(client):
    p.resetSimulation(physicsClientId=client)
    bodies = load_into(client, load_scene("mug"))
    assert p.getNumBodies(physicsClientId=client) == len(bodies.names) > 0
    remove(bodies)
    assert not bodies.names and not bodies.part_bodies
    assert p.getNumBodies(physicsClientId=client) == 0


def test_user_mesh_loads_and_renders(tmp_path, client, camera):
    h = 0.5
    v = [(x, y, z) for x in (-h, h) for y in (-h, h) for z in (-h, h)]
    faces = [(1, 2, 4), (1, 4, 3), (5, 7, 8), (5, 8, 6), (1, 5, 6), (1, 6, 2), (3, 4, 8), (3, 8, 7), (1, 3, 7),
             (1, 7, 5), (2, 6, 8), (2, 8, 4)]
    (tmp_path / "box.obj").write_text("\n".join(["v %g %g %g" % q for q in v] + ["f %d %d %d" % f for f in faces]))
    scene = load_scene(str(tmp_path / "box.obj"))
    p.resetSimulation(physicsClientId=client)
    bodies = load_into(client, scene)
    rgb, depth, seg = render_view(client, _view(scene, 30, 180), camera.intrinsics)
    mask = np.isin(seg, bodies.object_ids)
    assert mask.mean() > 0.03
    np.testing.assert_allclose(rgb[mask].max(0), scene.config.default_color[:3], atol=0.3)


# ------------------------------------------------------------------------ the world
@pytest.mark.parametrize("robot_name", ["ur5", "panda"])
def test_sim_camera_pose_equals_pinocchio_fk(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    rng = np.random.default_rng(11)
    with World(robot, "duck") as world:
        for _ in range(25):
            q = robot.random_configuration(rng)
            world.set_configuration(q)
            T_sim, T_fk = world.camera_pose(), robot.camera_pose(q)
            assert np.linalg.norm(T_sim[:3, 3] - T_fk[:3, 3]) < 1e-3  # [m]
            assert angle_between_rotations(T_sim[:3, :3], T_fk[:3, :3]) < 1e-3  # [rad]
            np.testing.assert_allclose(world.configuration(), q, atol=1e-9)


def test_capture_is_of_the_pose_it_reports(ur5_world, ur5):
    w = ur5_world
    res = [r for r in reach.filter(ur5, views.sample_global(w.scene.hemisphere, 8, np.random.default_rng(2)),
                                   ur5.home, w.scene.obstacles) if r.reachable]
    assert res
    for r in res[:3]:
        w.set_configuration(r.q)
        cap = w.capture()
        np.testing.assert_allclose(cap.camera_to_world, ur5.camera_pose(r.q), atol=1e-6)
        np.testing.assert_allclose(cap.camera_to_world, r.camera_to_world, atol=2e-3)
        np.testing.assert_allclose(cap.q, r.q, atol=1e-9)
        # rendering the reported pose again in a fresh client gives the same image
        cid = p.connect(p.DIRECT)
        try:
            bodies = load_into(cid, w.scene)
            rgb, depth, seg = render_view(cid, cap.camera_to_world, cap.intrinsics, w.camera.near, w.camera.far)
        finally:
            p.disconnect(cid)
        fresh_mask = np.isin(seg, bodies.object_ids)
        if w.robot_in_view():  # drawn with the arm, which can only hide parts of the object
            assert not (cap.mask & ~fresh_mask).any()
        else:
            np.testing.assert_array_equal(rgb, cap.rgb)
            np.testing.assert_array_equal(fresh_mask, cap.mask)
            np.testing.assert_array_equal(depth, cap.depth)
        assert cap.mask.mean() > 0.03 and cap.depth.dtype == np.float32


def test_robot_in_view_has_no_false_negatives(panda):
    """Where the test says the arm is out of view, a render with the arm shows none of it."""
    rng = np.random.default_rng(5)
    with World(panda, "car") as w:
        flagged = 0
        for _ in range(30):
            w.set_configuration(panda.random_configuration(rng))
            _, _, seg = render_view(w.client_id, w.camera_pose(), w.intrinsics, w.camera.near, w.camera.far)
            seen = bool((seg == w.robot_id).any())
            flag = w.robot_in_view()
            flagged += flag
            assert flag or not seen
        assert flagged < 30  # and it is not always a false alarm


def test_sensor_noise_is_seeded_gaussian(ur5):
    with World(ur5, "duck", noise_std=2.0 / 255.0, seed=3) as a, World(ur5, "duck", noise_std=2.0 / 255.0, seed=3) as b, \
            World(ur5, "duck", noise_std=0.0) as clean:
        ca, cb, cc = a.capture(), b.capture(), clean.capture()
        np.testing.assert_array_equal(ca.rgb, cb.rgb)
        diff = (ca.rgb - cc.rgb)[(cc.rgb > 0.05) & (cc.rgb < 0.95)]
        assert diff.std() == pytest.approx(2.0 / 255.0, rel=0.1)
        assert abs(diff.mean()) < 1e-3
        assert ca.rgb.dtype == np.float32 and ca.rgb.min() >= 0 and ca.rgb.max() <= 1


def test_third_person_image_shows_arm_and_object(ur5_world):
    img = ur5_world.third_person_image(160, 120)
    assert img.shape == (120, 160, 3) and img.dtype == np.float32
    assert img.std() > 0.1


def test_world_input_errors(ur5):
    with World(ur5, "duck") as w:
        with pytest.raises(SimError, match="6 joint values"):
            w.set_configuration(np.zeros(5))
        with pytest.raises(SimError, match="mode"):
            w.execute(None, mode="teleport")
    assert issubclass(SimError, ArmNbvError)


def test_gui_without_display_is_a_clear_error(ur5, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(SimError, match="display"):
        World(ur5, "duck", gui=True)


# ----------------------------------------------------------------------- execution
@pytest.fixture(scope="module")
def planned(ur5, ur5_world):
    """An OMPL path from home to a reachable view, timed by Ruckig."""
    settings = motion.load_motion_settings()
    obstacles = ur5_world.scene.obstacles
    poses = views.sample_global(ur5_world.scene.hemisphere, 12, np.random.default_rng(4))
    results = [r for r in reach.filter(ur5, poses, ur5.home, obstacles) if r.reachable]
    q_goal = max(results, key=lambda r: np.abs(r.q - ur5.home).max()).q
    plan = motion.plan(ur5, ur5.home, q_goal, obstacles, settings, np.random.default_rng(0))
    assert plan.ok, plan.message
    return motion.time_parametrize(plan.path, ur5, settings, obstacles), q_goal


@pytest.mark.parametrize("mode", ["kinematic", "physics"])
def test_planned_trajectory_ends_at_the_goal_touching_nothing(ur5_world, ur5, planned, mode):
    traj, q_goal = planned
    w = ur5_world
    w.set_configuration(ur5.home)
    result = w.execute(traj, mode=mode)
    assert result.status is ExecutionStatus.SUCCESS, result.message
    assert result.ok and result.contacts == ()
    tol = w.settings.goal_tolerance if mode == "physics" else w.settings.kinematic_goal_tolerance
    assert result.goal_error <= tol
    np.testing.assert_allclose(w.configuration(), q_goal, atol=tol)
    assert result.simulated_time >= traj.duration - w.settings.time_step
    if mode == "physics":
        assert 0 < result.tracking_error < 0.05  # [rad] position control follows closely
    cap = w.capture()
    assert np.linalg.norm(cap.camera_to_world[:3, 3] - ur5.camera_pose(q_goal)[:3, 3]) < (0.01 if mode == "physics"
                                                                                         else 1e-6)


def test_physics_execution_measures_how_far_the_arm_strays_and_stops_outside_the_tube(ur5_world, ur5, planned):
    """The stray [m] is the largest distance between a joint origin (or the camera) where PyBullet
    has it and where the commanded configuration puts it: recomputed here from the final state
    of a motion cut short. A weak position gain makes the arm lag; with a 1 mm tube it stops."""
    traj, _ = planned
    w = ur5_world
    w.set_configuration(ur5.home)
    ok = w.execute(traj, mode="physics")
    assert ok.ok and 0 < ok.tracking_error_m < w.settings.tracking_margin
    # the stray in metres is at most the joint error times the arm's reach (a crude bound)
    from arm_nbv.validation import robot_reach

    assert ok.tracking_error_m <= ok.tracking_error * 3 * robot_reach(ur5)
    assert ok.object_distance > 0  # nothing closer than distance_probe: inf
    settings = w.settings
    w.settings = dataclasses.replace(settings, tracking_margin=0.001, position_gain=0.05)
    try:
        w.set_configuration(ur5.home)
        cut = w.execute(traj, mode="physics")
    finally:
        w.settings = settings
    assert cut.status is ExecutionStatus.LEFT_TUBE and not cut.ok and "strayed" in cut.message
    assert 0.001 < cut.tracking_error_m < 0.01
    assert cut.simulated_time < traj.duration  # it stopped where the arm left the tube
    kin = w.execute(_back_home(w, ur5), mode="kinematic")
    assert kin.tracking_error_m == 0.0 and np.isnan(kin.object_distance)


def _back_home(w, ur5):
    """A timed path from where the arm stands back home."""
    settings = motion.load_motion_settings()
    plan = motion.plan(ur5, w.configuration(), ur5.home, w.scene.obstacles, settings, np.random.default_rng(0))
    assert plan.ok, plan.message
    return motion.time_parametrize(plan.path, ur5, settings, w.scene.obstacles)


def _into_the_table(robot, obstacles):
    """A straight joint-space line from home to a configuration where coal says the arm is in the table."""
    rng = np.random.default_rng(0)
    checker = robot.collision_checker(obstacles)
    for _ in range(5000):
        q = robot.random_configuration(rng)
        res = checker.check(q)
        if res.kind == "environment" and res.pair[1] == "obstacle:table":
            return np.stack([robot.home + (q - robot.home) * s for s in np.linspace(0.0, 1.0, 6)])
    raise AssertionError("no configuration in the table found")


@pytest.mark.parametrize("mode", ["kinematic", "physics"])
def test_trajectory_through_the_table_is_a_reported_contact(ur5_world, ur5, mode):
    w = ur5_world
    obstacles = w.scene.obstacles
    path = _into_the_table(ur5, obstacles)
    traj = motion.time_parametrize(path, ur5, motion.load_motion_settings(), ())
    report = motion.check(traj, ur5, obstacles, w.settings.time_step)
    assert not report.ok
    w.set_configuration(ur5.home)
    with pytest.raises(TrajectoryRejected):
        w.execute(traj, mode=mode)
    settings = w.settings
    w.settings = dataclasses.replace(settings, tracking_margin=0.0)  # no tube: the arm goes on into the table
    try:
        result = w.execute(traj, mode=mode, verify=False)
    finally:
        w.settings = settings
    assert result.status is ExecutionStatus.CONTACT and not result.ok
    first = result.contacts[0]
    assert first.body == "table" and first.distance <= 0.0
    assert first.robot_link in {"upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link",
                                "ee_link", "tool0"}
    assert 0.0 < first.time < traj.duration
    # where coal finds the first collision along the same samples
    checker = ur5.collision_checker(obstacles)
    t, q, _, _ = traj.sample_uniform(w.settings.time_step)
    k = next(i for i in range(len(t)) if not checker.is_free(q[i]))
    assert abs(first.time - t[k]) < 0.1
    # the position is on the table top (within the penetration)
    assert abs(first.position[2] - w.scene.config.table.top_z) < 0.03
    assert "table" in result.message and "touched" in str(first)


def test_goal_missed_is_reported(ur5, planned):
    traj, _ = planned
    strict = ExecutionSettings(goal_tolerance=1e-12, settle_time=0.0)
    with World(ur5, "car", settings=strict) as w:
        result = w.execute(traj, mode="physics")
    assert result.status is ExecutionStatus.GOAL_MISSED
    assert result.goal_error > 1e-12 and not result.contacts


def test_execution_must_start_where_the_robot_is(ur5_world, ur5, planned):
    traj, q_goal = planned
    ur5_world.set_configuration(q_goal)
    with pytest.raises(SimError, match="starts"):
        ur5_world.execute(traj)
    ur5_world.set_configuration(ur5.home)


def _colliding_path(robot, obstacles, accept, seed=0):
    """A straight line from home to the first random configuration whose coal collision ``accept``s."""
    rng = np.random.default_rng(seed)
    checker = robot.collision_checker(obstacles)
    for _ in range(20000):
        q = robot.random_configuration(rng)
        res = checker.check(q)
        if res.kind == "environment" and accept(res.pair):
            return np.stack([robot.home + (q - robot.home) * s for s in np.linspace(0.0, 1.0, 6)]), res.pair
    raise AssertionError("no such configuration found")


@pytest.mark.parametrize("what", ["object", "housing"])
def test_contacts_with_the_object_and_of_the_camera_housing_are_reported(ur5_world, ur5, what):
    w = ur5_world
    # real contacts only: without the planner's clearance around the object
    obstacles = tuple(dataclasses.replace(ob, clearance=0.0) for ob in w.scene.obstacles)
    if what == "object":
        accept = lambda pair: pair[1].startswith("obstacle:object:")  # noqa: E731
    else:
        accept = lambda pair: pair[0] == "camera_housing"  # noqa: E731
    path, pair = _colliding_path(ur5, obstacles, accept)
    traj = motion.time_parametrize(path, ur5, motion.load_motion_settings(), ())
    w.set_configuration(ur5.home)
    result = w.execute(traj, mode="kinematic", verify=False)
    w.set_configuration(ur5.home)
    assert result.status is ExecutionStatus.CONTACT
    # at the configuration where coal finds the collision, PyBullet finds the same pair
    w.set_configuration(path[-1])
    found = {(c.robot_link, c.body) for c in w.contacts()}
    w.set_configuration(ur5.home)
    link = "camera_housing" if pair[0] == "camera_housing" else pair[0].rsplit("_", 1)[0]
    assert (link, pair[1].removeprefix("obstacle:")) in found, (pair, found)


def test_bench_prints_a_table_then_the_figures(capsys):
    import argparse
    import json

    from arm_nbv.commands.bench import sim as bench

    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--views", "3", "--repeats", "1", "--trajectories", "1"])
    assert bench.main(args) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    figures = json.loads(lines[-1])
    for key in ("capture_ms", "kinematic_exec_realtime_factor", "physics_exec_realtime_factor"):
        assert figures[key] > 0
    assert figures["trajectories"] == 1 and figures["kinematic_success"] == 1 == figures["physics_success"]
    assert any("capture" in line for line in lines[:-1])


def test_camera_pose_with_a_moved_base():
    import dataclasses

    from arm_nbv.geometry import Pose
    from arm_nbv.robot import load_robot_config

    robot = Robot(dataclasses.replace(load_robot_config("ur5"), base_pose=Pose((0.1, 0.2, 0.05), (0.0, 0.0, 30.0))))
    rng = np.random.default_rng(1)
    with World(robot, "duck") as world:
        for _ in range(10):
            q = robot.random_configuration(rng)
            world.set_configuration(q)
            T_sim, T_fk = world.camera_pose(), robot.camera_pose(q)
            assert np.linalg.norm(T_sim[:3, 3] - T_fk[:3, 3]) < 1e-3
            assert angle_between_rotations(T_sim[:3, :3], T_fk[:3, :3]) < 1e-3
