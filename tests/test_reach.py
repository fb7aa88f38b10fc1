"""IK and the reachability filter: FK∘IK round trips, typed reasons, determinism."""

import math

import numpy as np
import pytest
import yaml

from arm_nbv import reach, views
from arm_nbv.geometry import Box, angle_between_rotations, pose_matrix
from arm_nbv.presets import preset_dir
from arm_nbv.reach import Reason, ReachOptions
from arm_nbv.robot import Robot, load_robot_config

TOL_P, TOL_O = 1e-3, 1e-3  # [m], [rad]


@pytest.fixture(scope="module")
def ur5():
    return Robot("ur5")


@pytest.fixture(scope="module")
def panda():
    return Robot("panda")


def _errors(T, target):
    return np.linalg.norm(T[:3, 3] - target[:3, 3]), angle_between_rotations(T[:3, :3], target[:3, :3])


def _free_configurations(robot, n, rng, obstacles=()):
    checker = robot.collision_checker(obstacles)
    out = []
    while len(out) < n:
        q = robot.random_configuration(rng)
        if checker.is_free(q):
            out.append(q)
    return out


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_batched_kinematics_equals_pinocchio(name, ur5, panda):
    robot = {"ur5": ur5, "panda": panda}[name]
    kin = reach.BatchKinematics(robot)
    qs = np.array([robot.random_configuration(np.random.default_rng(i)) for i in range(20)])
    R, p, J = kin.camera_pose_and_jacobian(qs)
    for i, q in enumerate(qs):
        T = robot.world_to_base @ robot.camera_pose(q)
        np.testing.assert_allclose(R[i], T[:3, :3], atol=1e-12)
        np.testing.assert_allclose(p[i], T[:3, 3], atol=1e-12)
        np.testing.assert_allclose(J[i], robot.camera_jacobian(q), atol=1e-12)


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_ik_round_trip_from_home(name, ur5, panda):
    """Targets: FK of random collision-free configurations; start: home (far from most)."""
    robot = {"ur5": ur5, "panda": panda}[name]
    rng = np.random.default_rng(11)
    qs = _free_configurations(robot, 150, rng)
    successes = 0
    for i, q in enumerate(qs):
        target = robot.camera_pose(q)
        res = reach.solve_ik(robot, target, robot.home, obstacles=(), rng=np.random.default_rng(i))
        if res.success:
            successes += 1
            e_p, e_o = _errors(robot.camera_pose(res.q), target)
            assert e_p <= TOL_P and e_o <= TOL_O
            assert res.position_error == pytest.approx(e_p, abs=1e-9)
            assert robot.within_limits(res.q)
            assert robot.collision_checker(()).is_free(res.q)
            assert res.reason is Reason.REACHABLE
    assert successes / len(qs) >= 0.99


def test_ik_from_a_nearby_start_returns_the_nearby_solution(ur5):
    rng = np.random.default_rng(3)
    for q in _free_configurations(ur5, 20, rng):
        q_start = np.clip(q + rng.uniform(-0.05, 0.05, 6), ur5.lower, ur5.upper)
        res = reach.solve_ik(ur5, ur5.camera_pose(q), q_start, obstacles=(), exhaustive=True)
        assert res.success
        # Among all starts (random ones too), the solution closest to the start: the original branch.
        assert np.linalg.norm(res.q - q) < 1e-2
        assert res.n_starts == 1 + ReachOptions().single_target_seeds


def test_unreachable_pose_is_no_ik_not_none(ur5):
    far = pose_matrix((3.0, 0.0, 0.5))
    res = reach.solve_ik(ur5, far, ur5.home)
    assert not res.success and res.reason is Reason.NO_IK and res.position_error > 1.0
    assert res.q.shape == (6,)


@pytest.fixture(scope="module")
def scene():
    """A table in front of the UR5 (its top 1 cm below the base) and a box object on it."""
    table = Box("table", (0.8, 1.0, 0.04), pose_matrix((0.55, 0.0, -0.03)))
    obj = Box("object", (0.16, 0.1, 0.08), pose_matrix((0.45, 0.0, 0.03)))
    hemi = views.Hemisphere((0.45, 0.0, 0.03), 0.4, 15.0)
    return (table, obj), hemi


def _start(robot, hemi, obstacles):
    rng = np.random.default_rng(0)
    results = reach.filter(robot, views.sample_global(hemi, 10, rng), robot.home, obstacles)
    start = next(r for r in results if r.reachable)
    return start


def test_filter_verdicts_are_consistent(ur5, scene):
    obstacles, hemi = scene
    start = _start(ur5, hemi, obstacles)
    cands = views.sample_local(hemi, start.camera_to_world, 50, np.random.default_rng(1))
    results = reach.filter(ur5, cands, start.q, obstacles, rng=np.random.default_rng(2))
    assert len(results) == 50 and [r.index for r in results] == list(range(50))
    checker = ur5.collision_checker(obstacles)
    rolls = reach.roll_values(ReachOptions().n_rolls)
    n_reachable = 0
    for r, target in zip(results, cands):
        assert isinstance(r.reason, Reason) and r.q.shape == (6,) and r.camera_to_world.shape == (4, 4)
        np.testing.assert_array_equal(r.target, target)
        if not r.reachable:
            continue
        n_reachable += 1
        assert np.min(np.abs(rolls - r.roll)) < 1e-12
        np.testing.assert_allclose(r.camera_to_world, ur5.camera_pose(r.q), atol=1e-12)
        rolled = target.copy()
        rolled[:3, :3] = target[:3, :3] @ np.array([[math.cos(r.roll), -math.sin(r.roll), 0],
                                                   [math.sin(r.roll), math.cos(r.roll), 0], [0, 0, 1]])
        e_p, e_o = _errors(r.camera_to_world, rolled)
        assert e_p <= TOL_P and e_o <= TOL_O
        # The roll only turns the image: the optical axis still passes through the centre.
        axis = r.camera_to_world[:3, 2]
        to_center = np.array(hemi.center) - r.camera_to_world[:3, 3]
        assert np.linalg.norm(np.cross(axis, to_center / np.linalg.norm(to_center))) < 2e-3
        assert ur5.within_limits(r.q) and checker.is_free(r.q)
    assert n_reachable >= 25  # most local views around a reachable one are reachable


def test_filter_is_deterministic(ur5, scene):
    obstacles, hemi = scene
    start = _start(ur5, hemi, obstacles)
    cands = views.sample_local(hemi, start.camera_to_world, 20, np.random.default_rng(4))
    a = reach.filter(ur5, cands, start.q, obstacles, rng=np.random.default_rng(5))
    b = reach.filter(ur5, cands, start.q, obstacles, rng=np.random.default_rng(5))
    assert [x.reason for x in a] == [x.reason for x in b]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.q, y.q)
        assert x.roll == y.roll


def test_filter_prefers_the_solution_nearest_the_current_configuration(ur5):
    q_now = np.array([0.3, -1.2, 1.4, -1.8, -1.5708, 0.2])
    target = ur5.camera_pose(q_now)
    (r,) = reach.filter(ur5, target[None], q_now)
    assert r.reachable and r.roll == 0.0
    np.testing.assert_allclose(r.q, q_now, atol=1e-3)


def test_reasons_no_ik_self_and_environment_collision(ur5):
    only_here = ReachOptions(n_rolls=1, n_random_seeds=0)
    # Out of reach.
    (r,) = reach.filter(ur5, pose_matrix((2.5, 0.0, 0.3))[None], ur5.home)
    assert r.reason is Reason.NO_IK and not r.reachable and r.position_error > 1.0
    # A folded configuration: the pose it gives is reached by it (from itself) and it collides.
    folded = np.array([0.0, -1.5708, 3.1, -1.5708, -1.5708, 0.0])
    (r,) = reach.filter(ur5, ur5.camera_pose(folded)[None], folded, options=only_here)
    assert r.reason is Reason.SELF_COLLISION and len(r.collision_pair) == 2
    # A box around the camera's target position: every solution puts the camera in it.
    target = ur5.camera_pose(ur5.home)
    block = Box("block", (0.1, 0.1, 0.1), pose_matrix(target[:3, 3]))
    (r,) = reach.filter(ur5, target[None], ur5.home, (block,))
    assert r.reason is Reason.ENVIRONMENT_COLLISION and "obstacle:block" in r.collision_pair


def test_reason_joint_limits(tmp_path):
    data = yaml.safe_load((preset_dir("robots") / "ur5.yaml").read_text())
    data["lower_limits"] = [-0.2, -3.1416, -3.1416, -3.1416, -3.1416, -3.1416]
    data["upper_limits"] = [0.2, 0.0, 3.1416, 3.1416, 3.1416, 3.1416]
    path = tmp_path / "ur5_narrow.yaml"
    path.write_text(yaml.safe_dump(data))
    narrow, wide = Robot(load_robot_config(path)), Robot("ur5")
    # A pose beside the robot: base joint at 1.2 rad (or 1.2 − π reaching over), both outside ±0.2.
    q = np.array([1.2, -1.3, 1.5, -1.8, -1.5708, 0.0])
    (r,) = reach.filter(narrow, wide.camera_pose(q)[None], narrow.home)
    assert r.reason is Reason.JOINT_LIMITS
    assert not narrow.within_limits(r.q)
    np.testing.assert_allclose(wide.camera_pose(r.q)[:3, 3], wide.camera_pose(q)[:3, 3], atol=TOL_P)
    # The same pose is fine for the full robot.
    (r,) = reach.filter(wide, wide.camera_pose(q)[None], wide.home)
    assert r.reachable


def test_moved_base_is_handled(tmp_path):
    data = yaml.safe_load((preset_dir("robots") / "ur5.yaml").read_text())
    data["base_pose"] = {"xyz": [0.2, 0.1, 0.5], "rpy_deg": [0.0, 0.0, 90.0]}
    path = tmp_path / "ur5_moved.yaml"
    path.write_text(yaml.safe_dump(data))
    robot = Robot(load_robot_config(path))
    rng = np.random.default_rng(6)
    for q in _free_configurations(robot, 10, rng):
        res = reach.solve_ik(robot, robot.camera_pose(q), robot.home, obstacles=(), rng=rng)
        assert res.success
        e_p, e_o = _errors(robot.camera_pose(res.q), robot.camera_pose(q))
        assert e_p <= TOL_P and e_o <= TOL_O


def test_bad_input_is_a_clear_error(ur5):
    with pytest.raises(ValueError, match=r"shape \(N, 4, 4\)"):
        reach.filter(ur5, np.zeros((3, 3)), ur5.home)
    with pytest.raises(ValueError, match="6 joint values"):
        reach.filter(ur5, np.eye(4)[None], np.zeros(5))
    with pytest.raises(ValueError, match="rigid"):
        reach.filter(ur5, 2 * np.eye(4)[None], ur5.home)
    with pytest.raises(ValueError, match="NaN"):
        reach.filter(ur5, np.full((1, 4, 4), np.nan), ur5.home)
    with pytest.raises(ValueError, match="n_rolls"):
        ReachOptions(n_rolls=0)
    assert reach.filter(ur5, np.zeros((0, 4, 4)), ur5.home) == []


def test_reachable_fraction():
    assert reach.reachable_fraction([]) == 0.0


def test_bench_prints_a_table_then_one_json_line(capsys):
    import argparse
    import json

    from arm_nbv.commands.bench import reach as bench

    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    args = parser.parse_args(["--seeds", "1", "--candidates", "8", "--targets", "4"])
    assert bench.main(args) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    figures = json.loads(lines[-1])
    for key in ("ms_per_candidate", "success_rate", "pybullet_ms_per_candidate", "pybullet_success_rate",
                "reachable_fraction", "cpu_ms_per_candidate"):
        assert key in figures
    assert 0.0 <= figures["reachable_fraction"] <= 1.0 and 0.0 <= figures["success_rate"] <= 1.0
    assert figures["ms_per_candidate"] > 0 and sum(figures["reasons"].values()) == 8
    assert any("seed" in line for line in lines[:-1])


@pytest.mark.parametrize("options", [ReachOptions(n_rolls=1, n_random_seeds=0, classify_joint_limits=False),
                                     ReachOptions(first_pass_rolls=2), ReachOptions(n_rolls=3, first_pass_iterations=5)])
def test_filter_under_other_options_gives_valid_verdicts(ur5, options):
    hemi = views.Hemisphere((0.45, 0.0, 0.03), 0.4, 15.0)
    poses = views.sample_global(hemi, 12, np.random.default_rng(0))
    results = reach.filter(ur5, poses, ur5.home, options=options)
    assert len(results) == 12 and any(r.reachable for r in results)
    rolls = reach.roll_values(options.n_rolls)
    for r in results:
        if r.reachable:
            assert np.min(np.abs(rolls - r.roll)) < 1e-12
            assert r.position_error <= TOL_P and r.orientation_error <= TOL_O


def test_extra_starts_only_add_reachable_views(panda, scene):
    obstacles, hemi = scene
    start = _start(panda, hemi, obstacles)
    cands = views.sample_local(hemi, start.camera_to_world, 40, np.random.default_rng(8))
    full = reach.filter(panda, cands, start.q, obstacles, rng=np.random.default_rng(1))
    bare = reach.filter(panda, cands, start.q, obstacles, ReachOptions(n_extra_seeds=0, n_neighbour_seeds=0),
                        rng=np.random.default_rng(1))
    assert sum(r.reachable for r in full) >= sum(r.reachable for r in bare)
    checker = panda.collision_checker(obstacles)
    for r in full:
        if r.reachable:
            assert panda.within_limits(r.q) and checker.is_free(r.q)
            assert r.position_error <= TOL_P and r.orientation_error <= TOL_O


@pytest.mark.parametrize("name", ["ur5", "panda"])
def test_single_start_solver_follows_the_batched_one(name, ur5, panda):
    """Two implementations of one iteration (Pinocchio's kinematics, and the numpy batch)."""
    robot = {"ur5": ur5, "panda": panda}[name]
    solver = reach.ik._Solver(robot, reach.BatchKinematics(robot), ReachOptions())
    rng = np.random.default_rng(9)
    agree = 0
    for q in _free_configurations(robot, 20, rng):
        T = robot.world_to_base @ robot.camera_pose(q)
        q0 = np.clip(q + rng.uniform(-0.6, 0.6, robot.nq), robot.lower, robot.upper)
        qa, ea, oa = solver.solve(T[None, :3, :3], T[None, :3, 3], q0[None])
        qb, eb, ob = solver.solve_one(T, q0)
        if solver.converged(ea, oa)[0]:
            assert eb <= TOL_P and ob <= TOL_O
            agree += np.linalg.norm(qa[0] - qb) < 1e-4
    assert agree >= 18


def test_sample_reachable_draws_until_enough_views_are_reachable(ur5, scene):
    obstacles, hemi = scene
    rng = np.random.default_rng(3)
    chosen, sampled = reach.sample_reachable(ur5, hemi, 12, rng, obstacles)
    assert len(chosen) == 12 and sampled >= 24  # at least one batch of twice the count
    assert all(v.reachable for v in chosen)
    # every verdict is a hemisphere view, on the sphere and within the band
    d = views.view_direction(np.stack([v.camera_to_world for v in chosen]), hemi)
    elevation = np.degrees(np.arcsin(d[:, 2]))
    assert elevation.min() >= hemi.min_elevation_deg - 1e-9
    again, sampled_again = reach.sample_reachable(ur5, hemi, 12, np.random.default_rng(3),
                                                  obstacles)
    assert sampled_again == sampled
    assert all(np.array_equal(a.q, b.q) for a, b in zip(chosen, again))
    # a cap too small to find them all returns what it found, no more than were drawn
    few, drawn = reach.sample_reachable(ur5, hemi, 20, np.random.default_rng(3), obstacles,
                                        max_sampled=16)
    assert drawn == 16 and 0 < len(few) <= 16
