"""Tests of arm_nbv.motion: OMPL paths, Ruckig timing, pre-execution checks.

References are derived, not recorded: paths start and end where asked and every
segment is re-checked independently at a finer resolution with the robot's own
collision checker; timed samples are differentiated numerically and compared with the
limits; durations are compared with the bound max_i |Δq_i| / v_i; Trajectory evaluation
is compared with Ruckig's own; the sweep bound with the motion of geometry points.
"""

from __future__ import annotations

import copy
import itertools
import json
import math

import numpy as np
import pinocchio as pin
import pytest

from arm_nbv import motion
from arm_nbv.bench.motion import enclosed_goal, invalid_endpoints
from arm_nbv.errors import ArmNbvError, ConfigError
from arm_nbv.geometry import Box, pose_matrix
from arm_nbv.robot import Robot

DT = 1.0 / 1000.0  # [s] finite-difference step of the limit tests


@pytest.fixture(scope="module")
def ur5():
    return Robot("ur5")


@pytest.fixture(scope="module")
def settings():
    return motion.load_motion_settings()


# A base rotation whose straight joint-space line sweeps the forearm through a box.
Q_A = np.array([-1.2, -1.0, 1.2, -1.5, -1.57, 0.0])
Q_B = np.array([1.2, -1.0, 1.2, -1.5, -1.57, 0.0])
BLOCK = (Box("block", (0.3, 0.3, 0.6), pose_matrix((0.5, 0.0, 0.3))),)


def _segments_free(robot, path, obstacles, resolution=0.004):
    """Independent check: every segment at a finer resolution, with the robot's checker."""
    checker = robot.collision_checker(obstacles)
    radii = motion.sweep_radii(robot)
    for a, b in zip(path[:-1], path[1:]):
        n = motion.segment_steps(radii, a, b, resolution)
        for k in range(n + 1):
            q = a + (b - a) * (k / n)
            if not (robot.within_limits(q) and checker.is_free(q)):
                return False
    return True


_UNIT_CUBE = np.array(list(itertools.product((0.0, 1.0), repeat=3)))  # (8, 3)


def _local_corners(robot) -> list[np.ndarray]:
    """Per robot geometry, the ``(8, 3)`` corners [m] of its local bounding box (coal's AABB)."""
    corners = []
    for k in range(robot.n_robot_geoms):
        shape = robot.geom_model.geometryObjects[k].geometry
        shape.computeLocalAABB()
        lo, hi = np.asarray(shape.aabb_local.min_, float), np.asarray(shape.aabb_local.max_, float)
        corners.append(lo + _UNIT_CUBE * (hi - lo))
    return corners


def _placed(placement, points: np.ndarray) -> np.ndarray:
    """``points`` ``(K, 3)`` moved by a Pinocchio SE3 ``placement``."""
    return points @ np.asarray(placement.rotation).T + np.asarray(placement.translation)


def _finite_differences(trajectory, dt=DT):
    t = np.arange(-3, int(math.ceil(trajectory.duration / dt)) + 4) * dt
    q = trajectory.sample(t)[0]
    return [np.diff(q, n=k, axis=0) / dt**k for k in (1, 2, 3)]


def _within(values, limits, order, dt=DT, rel=1e-6):
    rounding = 4 * np.finfo(float).eps * 2**order / dt**order * 4.0
    return bool(np.all(np.abs(values) <= limits * (1 + rel) + rounding))


# ------------------------------------------------------------------------------ settings
def test_settings_load_and_refuse_unknown_keys(tmp_path):
    s = motion.load_motion_settings()
    assert s.planner == "rrt_connect" and s.collision_resolution > 0 and s.source.endswith("motion.yaml")
    bad = tmp_path / "m.yaml"
    bad.write_text("planner: rrt_connect\ntime_limt: 1.0\n")
    with pytest.raises(ConfigError) as err:
        motion.load_motion_settings(bad)
    assert "time_limt" in str(err.value) and str(bad) in str(err.value)
    bad.write_text("planner: astar\n")
    with pytest.raises(ConfigError, match="planner"):
        motion.load_motion_settings(bad)
    with pytest.raises(ConfigError, match="velocity_scale"):
        motion.load_motion_settings(velocity_scale=1.5)


# -------------------------------------------------------------------- resolution bound
def test_sweep_bound_covers_the_motion_of_every_geometry_point(ur5):
    """Points on the bounding spheres of the geometries (their AABB corners) never move
    more than sweep_radii @ |Δq| between two configurations."""
    rng = np.random.default_rng(3)
    radii = motion.sweep_radii(ur5)
    assert radii.shape == (ur5.nq,) and np.all(radii > 0)
    assert radii[0] > 0.8 and np.all(np.diff(radii) <= 1e-12)  # base joint carries the most
    data = ur5.model.createData()
    gd = pin.GeometryData(ur5.geom_model)
    corners = _local_corners(ur5)

    def points(q):
        pin.updateGeometryPlacements(ur5.model, data, ur5.geom_model, gd, q)
        return np.concatenate([_placed(gd.oMg[k], corners[k]) for k in range(ur5.n_robot_geoms)])

    worst = 0.0
    for _ in range(200):
        q = ur5.random_configuration(rng)
        dq = rng.normal(0, 0.5, ur5.nq)
        moved = np.max(np.linalg.norm(points(q + dq) - points(q), axis=1))
        bound = radii @ np.abs(dq)
        worst = max(worst, moved / bound)
    assert worst <= 1.0
    assert worst > 0.3  # the bound is not vacuous


def test_culled_checks_equal_full_checks(ur5):
    from arm_nbv.scene import load_scene

    obstacles = load_scene("car").obstacles
    edge = motion.sweep._EdgeValidator(ur5, obstacles, 0.01)
    full = ur5.collision_checker(obstacles)
    rng = np.random.default_rng(0)
    qs = np.array([ur5.random_configuration(rng) for _ in range(300)])
    verdicts = np.array([full.is_free(q) for q in qs])
    assert 0.2 < verdicts.mean() < 0.95  # both outcomes occur
    assert np.array_equal(verdicts, [edge.state_free(q) for q in qs])
    first = edge.first_collision_among(qs)
    assert first == int(np.argmin(verdicts))
    for k in range(40):
        a = qs[k]
        if not verdicts[k]:
            continue
        b = a + rng.normal(0, 0.3, ur5.nq)
        n = motion.segment_steps(edge.levers, a, b, 0.01)
        brute = ur5.within_limits(b) and all(full.is_free(a + (b - a) * (j / n)) for j in range(1, n + 1))
        assert (edge.first_collision(a, b) is None) == brute


# ------------------------------------------------------------------------------ planning
def test_free_straight_line_is_returned_directly(ur5, settings):
    q_goal = ur5.home + np.array([0.4, -0.2, 0.3, 0.1, -0.3, 0.5])
    result = motion.plan(ur5, ur5.home, q_goal, (), settings)
    assert result.ok and result.planner == "direct"
    assert np.array_equal(result.path, np.stack([ur5.home, q_goal]))
    assert result.simplify_s == 0.0 and result.collision_checks > 10


def test_line_through_a_box_collides_and_the_planned_path_does_not(ur5, settings):
    assert ur5.collision_checker(BLOCK).is_valid(Q_A) and ur5.collision_checker(BLOCK).is_valid(Q_B)
    assert not ur5.collision_checker(BLOCK).is_free((Q_A + Q_B) / 2)
    hit = motion.first_collision_on_segment(ur5, Q_A, Q_B, BLOCK)
    assert hit is not None and 0.0 < hit < 1.0
    result = motion.plan(ur5, Q_A, Q_B, BLOCK, settings, rng=np.random.default_rng(1))
    assert result.ok, result.message
    assert result.planner == "rrt_connect" and len(result.path) >= 3
    assert np.array_equal(result.path[0], Q_A) and np.array_equal(result.path[-1], Q_B)
    assert _segments_free(ur5, result.path, BLOCK)
    assert not _segments_free(ur5, np.stack([Q_A, Q_B]), BLOCK)


def test_planning_is_deterministic_for_a_seed(ur5, settings):
    a = motion.plan(ur5, Q_A, Q_B, BLOCK, settings, rng=np.random.default_rng(7))
    b = motion.plan(ur5, Q_A, Q_B, BLOCK, settings, rng=np.random.default_rng(7))
    assert a.ok and b.ok and np.array_equal(a.path, b.path)


@pytest.mark.parametrize("planner", ["rrt", "rrt_star", "bit_star", "prm"])
def test_every_planner_choice_solves_the_box_problem(ur5, planner):
    # rrt and prm return at their first solution (the limit only bounds a slow machine);
    # rrt_star and bit_star optimise for the whole limit
    limit = 0.5 if planner in ("rrt_star", "bit_star") else 3.0
    s = motion.MotionSettings(planner=planner, time_limit=limit, try_direct=False)
    result = motion.plan(ur5, Q_A, Q_B, BLOCK, s, rng=np.random.default_rng(0))
    assert result.ok and result.planner == planner, result.message
    assert np.array_equal(result.path[0], Q_A) and np.array_equal(result.path[-1], Q_B)
    assert _segments_free(ur5, result.path, BLOCK)


def test_invalid_start_or_goal_are_typed_failures_found_before_any_search(ur5, settings):
    (in_cage, home, cage), (_, into_cage, _), (beyond, _, free) = invalid_endpoints(ur5)
    result = motion.plan(ur5, in_cage, home, cage, settings)
    assert result.status is motion.PlanStatus.START_INVALID and not result.ok
    assert "cage" in result.message and result.path.shape == (0, ur5.nq)
    assert result.planner == "" and result.collision_checks == 1  # the start alone was checked
    result = motion.plan(ur5, home, into_cage, cage, settings)
    assert result.status is motion.PlanStatus.GOAL_INVALID and "cage" in result.message
    assert result.planner == "" and result.collision_checks == 2
    result = motion.plan(ur5, beyond, home, free, settings)
    assert beyond[1] > ur5.upper[1]
    assert result.status is motion.PlanStatus.START_INVALID and "shoulder_lift_joint" in result.message
    assert result.planner == "" and result.collision_checks == 0  # out of limits: not even checked


def test_goal_enclosed_in_obstacles_is_no_path_within_the_time_limit(ur5):
    q_start, q_goal, walls = enclosed_goal(ur5)
    checker = ur5.collision_checker(walls)
    assert checker.is_valid(q_start) and checker.is_valid(q_goal)
    assert motion.first_collision_on_segment(ur5, q_start, q_goal, walls) is not None
    s = motion.MotionSettings(time_limit=0.3)
    result = motion.plan(ur5, q_start, q_goal, walls, s)
    assert result.status is motion.PlanStatus.NO_PATH and result.path.shape == (0, 6)
    assert result.planner == "rrt_connect" and "0.3 s" in result.message
    assert result.collision_checks > 100  # the planner searched before giving up


def test_bad_inputs_are_clear_errors(ur5, settings):
    with pytest.raises(motion.MotionInputError, match="6 joint values"):
        motion.plan(ur5, np.zeros(5), ur5.home, (), settings)
    with pytest.raises(motion.MotionInputError, match="finite"):
        motion.plan(ur5, np.full(6, np.nan), ur5.home, (), settings)
    failed = motion.PlanResult(motion.PlanStatus.NO_PATH, np.zeros((0, 6)), 0.1, 0.0, "none")
    with pytest.raises(motion.MotionInputError, match="failed plan"):
        motion.time_parametrize(failed, ur5, settings)
    with pytest.raises(motion.MotionInputError, match="waypoints"):
        motion.time_parametrize(np.zeros((3, 4)), ur5, settings)
    assert issubclass(motion.MotionInputError, ArmNbvError)


# -------------------------------------------------------------------------------- timing
def _random_path(robot, rng, n, step=0.6):
    q = [robot.home]
    while len(q) < n:
        nxt = np.clip(q[-1] + rng.normal(0, step, robot.nq), robot.lower, robot.upper)
        q.append(nxt)
    return np.array(q)


@pytest.mark.parametrize("n_waypoints", [2, 3, 5])
def test_timed_samples_respect_every_limit_and_the_duration_bound(ur5, settings, n_waypoints):
    rng = np.random.default_rng(n_waypoints)
    vmax, amax, jmax = ur5.velocity_limits, ur5.acceleration_limits, ur5.jerk_limits
    for _ in range(4):
        path = _random_path(ur5, rng, n_waypoints)
        trajectory = motion.time_parametrize(path, ur5, settings)
        vel, acc, jerk = _finite_differences(trajectory)
        assert _within(vel, vmax, 1) and _within(acc, amax, 2) and _within(jerk, jmax, 3)
        # each segment needs at least max_i |Δq_i| / v_i, blended or not
        bound = sum(np.max(np.abs(np.diff(path, axis=0)) / vmax, axis=1))
        assert trajectory.duration >= bound - 1e-9
        for t in (0.0, trajectory.duration):
            _, qd, qdd = trajectory.sample(t)
            assert np.all(qd == 0) and np.all(qdd == 0)
        assert np.array_equal(trajectory.q_start, path[0]) and np.array_equal(trajectory.q_end, path[-1])
        through = trajectory.sample(trajectory.waypoint_times)[0]
        assert np.max(np.abs(through - path)) < 1e-9
        # the limits are used, not only respected: time-optimal in at least one joint
        assert trajectory.peak_ratios()["acceleration"] > 0.999


def test_speed_scales_bound_the_trajectory(ur5):
    path = _random_path(ur5, np.random.default_rng(5), 3)
    full = motion.time_parametrize(path, ur5, motion.MotionSettings())
    slow = motion.time_parametrize(path, ur5, motion.MotionSettings(velocity_scale=0.3, acceleration_scale=0.5,
                                                                   jerk_scale=0.5))
    vel, acc, jerk = _finite_differences(slow)
    assert _within(vel, 0.3 * ur5.velocity_limits, 1) and _within(acc, 0.5 * ur5.acceleration_limits, 2)
    assert _within(jerk, 0.5 * ur5.jerk_limits, 3)
    assert slow.duration > full.duration * 1.3


def test_rest_to_rest_segment_is_straight_and_equals_ruckig(ur5, settings):
    from ruckig import InputParameter, Ruckig, Synchronization
    from ruckig import Trajectory as RuckigTrajectory

    q0, q1 = ur5.home, ur5.home + np.array([0.9, -0.4, 0.2, 0.0, 0.6, -1.1])
    trajectory = motion.time_parametrize(np.stack([q0, q1]), ur5, settings)
    t = np.linspace(0, trajectory.duration, 301)
    q = trajectory.sample(t)[0]
    d = q1 - q0
    lam = (q - q0) @ d / (d @ d)
    assert np.max(np.abs(q - q0 - np.outer(lam, d))) < 1e-12
    assert np.all(np.diff(lam) >= -1e-12)
    inp = InputParameter(6)
    inp.current_position, inp.target_position = list(q0), list(q1)
    inp.max_velocity, inp.max_acceleration = list(ur5.velocity_limits), list(ur5.acceleration_limits)
    inp.max_jerk = list(ur5.jerk_limits)
    inp.synchronization = Synchronization.Phase
    ref = RuckigTrajectory(6)
    Ruckig(6).calculate(inp, ref)
    assert trajectory.duration == pytest.approx(ref.duration, abs=1e-12)
    for tk in t[::10]:
        p, v, a = ref.at_time(tk)
        mq, mv, ma = trajectory.sample(tk)
        assert np.allclose(mq, p, atol=1e-10) and np.allclose(mv, v, atol=1e-9) and np.allclose(ma, a, atol=1e-8)


def test_blending_is_faster_than_stopping_and_never_slower(ur5):
    rng = np.random.default_rng(11)
    gains = []
    for _ in range(5):
        path = _random_path(ur5, rng, 4, step=0.4)
        blended = motion.time_parametrize(path, ur5, motion.MotionSettings(blend=True))
        stopping = motion.time_parametrize(path, ur5, motion.MotionSettings(blend=False))
        assert blended.duration <= stopping.duration + 1e-9
        assert np.all(stopping.waypoint_velocities == 0)
        gains.append(stopping.duration / blended.duration)
    assert max(gains) > 1.05


def test_a_colliding_blend_falls_back_and_the_result_is_checked(ur5, settings):
    """A 6 mm pin where the blended corner passes but neither straight segment does."""
    a = np.array([-0.8, -1.2, 1.2, -1.5, -1.57, 0.0])
    b = np.array([0.0, -1.9, 1.7, -1.2, -1.57, 0.0])
    c = np.array([0.8, -1.2, 1.2, -1.5, -1.57, 0.0])
    path = np.stack([a, b, c])
    free_blend = motion.time_parametrize(path, ur5, settings, ())
    assert np.any(free_blend.waypoint_velocities[1])
    t = np.linspace(0, free_blend.duration, 200)
    q = free_blend.sample(t)[0]

    def off_path(x):
        return min(np.linalg.norm(x - p - np.clip((x - p) @ (r - p) / ((r - p) @ (r - p)), 0, 1) * (r - p))
                   for p, r in ((a, b), (b, c)))

    data = ur5.model.createData()
    gd = pin.GeometryData(ur5.geom_model)
    corners = _local_corners(ur5)
    pin_box = None
    for k in np.argsort([-off_path(x) for x in q])[:10]:
        pin.updateGeometryPlacements(ur5.model, data, ur5.geom_model, gd, q[k])
        for g in range(ur5.n_robot_geoms):
            if ur5.geom_model.geometryObjects[g].parentJoint < 4:
                continue
            for p in _placed(gd.oMg[g], corners[g]):
                box = (Box("pin", (0.006,) * 3, pose_matrix(p)),)
                if (not ur5.collision_checker(box).is_free(q[k])
                        and motion.first_collision_on_segment(ur5, a, b, box, 0.002) is None
                        and motion.first_collision_on_segment(ur5, b, c, box, 0.002) is None):
                    pin_box = box
                    break
            if pin_box:
                break
        if pin_box:
            break
    assert pin_box is not None
    assert not motion.check(free_blend, ur5, pin_box).ok
    trajectory = motion.time_parametrize(path, ur5, settings, pin_box)
    report = motion.check(trajectory, ur5, pin_box)
    assert report.ok, report.summary()
    stopping = motion.time_parametrize(path, ur5, motion.MotionSettings(blend=False), pin_box)
    assert free_blend.duration < trajectory.duration <= stopping.duration + 1e-9


def test_save_load_round_trips_exactly(ur5, settings, tmp_path):
    path = _random_path(ur5, np.random.default_rng(2), 4)
    trajectory = motion.time_parametrize(path, ur5, settings)
    written = trajectory.save(tmp_path / "step_003")
    assert written.suffix == ".npz" and written.is_file()
    loaded = motion.Trajectory.load(written)
    assert loaded.duration == trajectory.duration and loaded.joint_names == tuple(ur5.joint_names)
    for name in ("waypoints", "waypoint_times", "waypoint_velocities", "velocity_limits", "jerk_limits"):
        assert np.array_equal(getattr(loaded, name), getattr(trajectory, name))
    for a, b in zip(trajectory.sample_uniform(1 / 240), loaded.sample_uniform(1 / 240)):
        assert np.array_equal(a, b)
    t = np.random.default_rng(0).uniform(-0.1, trajectory.duration + 0.1, 500)
    for a, b in zip(trajectory.sample(t), loaded.sample(t)):
        assert np.array_equal(a, b)
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ArmNbvError):
        motion.Trajectory.load(tmp_path / "junk.npz")


def test_sample_uniform_covers_the_duration(ur5, settings):
    trajectory = motion.time_parametrize(np.stack([ur5.home, ur5.home + 0.3]), ur5, settings)
    t, q, qd, qdd = trajectory.sample_uniform(1 / 240)
    assert t[0] == 0 and t[-1] >= trajectory.duration and t[-2] < trajectory.duration
    assert np.allclose(np.diff(t), 1 / 240)
    assert q.shape == qd.shape == qdd.shape == (len(t), 6)
    assert np.array_equal(q[-1], ur5.home + 0.3) and np.all(qd[-1] == 0)


# -------------------------------------------------------------------------------- checks
def test_check_passes_a_planned_and_timed_trajectory(ur5, settings):
    result = motion.plan(ur5, Q_A, Q_B, BLOCK, settings, rng=np.random.default_rng(1))
    trajectory = motion.time_parametrize(result, ur5, settings, BLOCK)
    report = motion.check(trajectory, ur5, BLOCK)
    assert report.ok and report.failures == ()
    assert report.summary().startswith("ok")
    assert report.dt <= 1 / 240 and report.collision_checks >= trajectory.duration * 240
    assert 0.99 < report.peak_ratios["acceleration"] <= 1 + 1e-6


def test_check_reports_collision_with_the_pair(ur5, settings):
    straight = motion.time_parametrize(np.stack([Q_A, Q_B]), ur5, settings)
    report = motion.check(straight, ur5, BLOCK)
    assert not report.ok
    assert report.failures[0].kind is motion.FailureKind.COLLISION
    assert "block" in report.summary() and "collision" in report.summary()
    assert 0 < report.failures[0].time < straight.duration
    assert "\n" not in report.summary()


def test_check_reports_limit_violations(ur5, settings):
    fast = copy.copy(ur5)  # same model, twice the limits
    fast.velocity_limits = ur5.velocity_limits * 2
    fast.acceleration_limits = ur5.acceleration_limits * 2
    fast.jerk_limits = ur5.jerk_limits * 2
    goal = ur5.home + np.array([2.5, -1.4, -2.5, 2.5, 2.5, 2.5])  # fast enough to exceed v_max
    trajectory = motion.time_parametrize(np.stack([ur5.home, goal]), fast, settings)
    assert motion.check(trajectory, fast).ok
    report = motion.check(trajectory, ur5)
    kinds = {f.kind for f in report.failures}
    assert not report.ok
    assert {motion.FailureKind.VELOCITY, motion.FailureKind.ACCELERATION, motion.FailureKind.JERK} <= kinds
    worst_velocity = next(f for f in report.failures if f.kind is motion.FailureKind.VELOCITY)
    assert 1.3 * worst_velocity.limit < abs(worst_velocity.value) <= 2 * worst_velocity.limit * (1 + 1e-6)


def test_check_reports_position_limits_and_motion_at_the_ends(ur5):
    # one joint moving at 1 rad/s with no hold: not at rest at the end, and beyond its limit
    starts = [np.array([0.0])] * 6
    coefs = [np.array([[ur5.home[i], 1.0 if i == 1 else 0.0, 0.0, 0.0]]) for i in range(6)]
    trajectory = motion.Trajectory(starts, coefs, 2.0, np.stack([ur5.home, ur5.home]), [0.0, 2.0],
                                   np.zeros((2, 6)), ur5.velocity_limits, ur5.acceleration_limits, ur5.jerk_limits)
    report = motion.check(trajectory, ur5)
    kinds = {f.kind for f in report.failures}
    assert motion.FailureKind.NOT_AT_REST in kinds and motion.FailureKind.POSITION in kinds
    position = next(f for f in report.failures if f.kind is motion.FailureKind.POSITION)
    assert position.joint == "shoulder_lift_joint" and position.limit == ur5.upper[1]


# ----------------------------------------------------------------------------- benchmark
@pytest.mark.slow
def test_bench_prints_a_table_then_json(capsys):
    import argparse

    from arm_nbv.commands.bench import motion as bench

    parser = argparse.ArgumentParser()
    bench.add_arguments(parser)
    assert bench.main(parser.parse_args(["--pairs", "3", "--planned-pairs", "2"])) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    figures = json.loads(lines[-1])
    for key in ("plan_ms", "simplify_ms", "timing_ms", "success_rate", "trajectory_s", "toppra_trajectory_s",
                "duration_ratio_vs_toppra"):
        assert key in figures
    assert figures["success_rate"] == 1.0 and figures["planned_success_rate"] == 1.0
    assert 1.0 <= figures["duration_ratio_vs_toppra"] < 1.5
    assert figures["planned_duration_ratio_vs_toppra"] < figures["planned_stop_ratio_vs_toppra"]
    # the failures are timed there, not in these tests
    assert figures["refused_all"] is True and figures["refuse_invalid_ms"] > 0
    assert figures["no_path_status"] == "no_path" and figures["no_path_time_limit_s"] == 0.3
    assert figures["no_path_s"] > 0


def test_start_equal_to_goal_gives_a_still_trajectory(ur5, settings):
    result = motion.plan(ur5, ur5.home, ur5.home, (), settings)
    assert result.ok and len(result.path) == 2
    trajectory = motion.time_parametrize(result, ur5, settings)
    assert trajectory.duration == 0.0 and np.array_equal(trajectory.q_end, ur5.home)
    t, q, qd, _ = trajectory.sample_uniform(1 / 240)
    assert len(t) == 1 and np.all(qd == 0)
    assert motion.check(trajectory, ur5).ok


def test_check_samples_include_the_sim_instants_and_keep_every_point_within_resolution(ur5, settings):
    path = _random_path(ur5, np.random.default_rng(4), 3, step=0.8)
    trajectory = motion.time_parametrize(path, ur5, settings)
    radii = motion.sweep_radii(ur5)
    times = motion.sweep._sweep_times(trajectory, 0.0, trajectory.duration, 1 / 240, ur5.acceleration_limits, radii, 0.01)
    sim_t = trajectory.sample_uniform(1 / 240)[0]
    assert np.all(np.isin(sim_t[sim_t < trajectory.duration], times)) and times[-1] == trajectory.duration
    assert np.all(np.diff(times) > 0) and len(times) > len(sim_t)
    data = ur5.model.createData()
    gd = pin.GeometryData(ur5.geom_model)
    corners = _local_corners(ur5)

    def points(q):
        pin.updateGeometryPlacements(ur5.model, data, ur5.geom_model, gd, q)
        return np.concatenate([_placed(gd.oMg[k], corners[k]) for k in range(ur5.n_robot_geoms)])

    qs = trajectory.sample(times)[0]
    # between consecutive samples, also at the midpoint in time (the arc, not only the chord)
    mids = trajectory.sample((times[:-1] + times[1:]) / 2)[0]
    worst = 0.0
    for k in range(0, len(times) - 1, 3):
        p0, pm, p1 = points(qs[k]), points(mids[k]), points(qs[k + 1])
        worst = max(worst, np.max(np.linalg.norm(pm - p0, axis=1) + np.linalg.norm(p1 - pm, axis=1)))
    assert worst <= 0.01


def test_straight_durations_time_the_move_as_the_trajectory_does(ur5):
    settings = motion.load_motion_settings()
    q0 = np.zeros(ur5.nq)
    goals = np.stack([q0, q0 + 0.3, q0 - np.linspace(0.1, 0.6, ur5.nq)])
    d = motion.straight_durations(q0, goals, ur5, settings)
    assert d[0] == 0.0 and d[1] > 0 and d[2] > d[1] * 0.5
    for q, t in zip(goals[1:], d[1:]):
        assert motion.time_parametrize(np.stack([q0, q]), ur5, settings).duration == pytest.approx(t, rel=1e-9)
    slow = motion.load_motion_settings(velocity_scale=0.25, acceleration_scale=0.25, jerk_scale=0.25)
    assert (motion.straight_durations(q0, goals[1:], ur5, slow) > d[1:] * 1.5).all()  # slower limits, longer moves
