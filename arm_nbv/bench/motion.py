"""``arm-nbv bench motion``: OMPL planning + shortcutting + Ruckig timing between views.

A chain of reachable hemisphere views for the robot in a scene (default: UR5, ``car``,
its object and table as obstacles), each next view sampled locally around the current
one (``views.sample_local``, as the mission does) and solved by ``reach.filter``. For
every consecutive pair: ``motion.plan`` → ``motion.time_parametrize`` → ``motion.check``,
each timed, and the same path timed by TOPPRA (velocity and acceleration limits only,
cubic spline through the waypoints, chord-length parameter) as the time-optimal peer.

Figures (last line): medians of ``plan_ms``, ``simplify_ms``, ``timing_ms`` and of their
sum ``total_ms``; ``success_rate`` (a path was found, timed, and passed ``check``);
``trajectory_s`` and ``toppra_trajectory_s`` (median durations) and
``duration_ratio_vs_toppra`` (median of the per-pair ratios; ``max_`` beside it).

Between hemisphere views the straight joint-space line is nearly always free, so a
second table exercises OMPL: ``--planned-pairs`` random collision-free configurations of
the same scene whose straight line collides (figures prefixed ``planned_``, with the
ratio to TOPPRA both blending through the waypoints and stopping at each).

Two fixed UR5 problems (whatever ``--robot`` names) time how planning fails:
``refuse_invalid_ms``, the three calls that refuse an invalid start or goal (one in
collision each way, one beyond a joint limit) before any search, together, after one
warm-up call; and
``no_path_s``, the call that searches for ``no_path_time_limit_s`` and then gives up
on :func:`enclosed_goal`, a goal that no path reaches.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np

from .. import views
from ..errors import ArmNbvError
from ._report import Report


@dataclass(frozen=True)
class Settings:
    """What ``arm-nbv bench motion`` measures (one flag per field)."""

    robot: str = "ur5"
    """Robot preset (``robots/<name>.yaml``)."""
    object: str = "car"
    """Scene object (``sim/objects/<name>.yaml`` or a mesh path)."""
    pairs: int = 20
    """View pairs to plan between."""
    seed: int = 0
    """Seed of the view sampling and of planning."""
    settings: str = "motion"
    """Motion settings (``planners/<name>.yaml`` or a path)."""
    max_angle_deg: float = 60.0
    """Largest view change of a pair [deg]."""
    planned_pairs: int = 10
    """Random configuration pairs whose straight line collides (0: none)."""


def toppra_duration(path: np.ndarray, velocity_limits: np.ndarray, acceleration_limits: np.ndarray) -> float:
    """Time-optimal duration [s] of ``path`` (M, nq) under velocity and acceleration limits
    (TOPPRA on a not-a-knot cubic spline through the waypoints, chord-length parameter)."""
    import toppra as ta  # the baseline, only when compared
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    ss = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    geometric = ta.SplineInterpolator(ss / ss[-1], path)
    vel = constraint.JointVelocityConstraint(np.stack([-velocity_limits, velocity_limits], axis=1))
    acc = constraint.JointAccelerationConstraint(np.stack([-acceleration_limits, acceleration_limits], axis=1))
    instance = algo.TOPPRA([vel, acc], geometric, parametrizer="ParametrizeConstAccel",
                           gridpoints=np.linspace(0.0, 1.0, 401))
    trajectory = instance.compute_trajectory(0.0, 0.0)
    return float(trajectory.duration) if trajectory is not None else float("nan")


def _view_chain(robot, scene, n_views: int, rng: np.random.Generator, max_angle_deg: float):
    """``n_views`` reachable configurations, each a local view change from the previous."""
    from .. import reach  # pinocchio and scipy (reach, motion, robot, geometry, scene): only when it runs

    obstacles = scene.obstacles
    hemisphere = scene.hemisphere
    q_now = robot.home
    start = None
    for _ in range(20):
        found = [r for r in reach.filter(robot, views.sample_global(hemisphere, 16, rng), q_now, obstacles, rng=rng)
                 if r.reachable]
        if found:
            start = found[0]
            break
    if start is None:
        raise ArmNbvError(f"no reachable view of '{scene.name}' found for {robot!r}")
    chain = [start]
    while len(chain) < n_views:
        current = chain[-1]
        poses = views.sample_local(hemisphere, current.camera_to_world, 16, rng, 0.0, max_angle_deg)
        found = [r for r in reach.filter(robot, poses, current.q, obstacles, rng=rng) if r.reachable]
        if found:
            chain.append(found[0])
    return chain


def _colliding_pairs(robot, obstacles, n: int, rng: np.random.Generator, max_draws: int = 20000):
    """``n`` pairs of valid configurations whose straight joint-space line collides."""
    from .. import motion

    checker = robot.collision_checker(obstacles)
    pairs = []
    for _ in range(max_draws):
        if len(pairs) == n:
            break
        a, b = robot.random_configuration(rng), robot.random_configuration(rng)
        if checker.is_valid(a) and checker.is_valid(b) and \
                motion.first_collision_on_segment(robot, a, b, obstacles) is not None:
            pairs.append((a, b))
    return pairs


def _planned_figures(robot, obstacles, settings, pairs, seed: int, vmax, amax):
    from .. import motion

    rows, plan_ms, simplify_ms, timing_ms, ratios, stop_ratios = [], [], [], [], [], []
    ok = 0
    stop = motion.MotionSettings(**{**settings.__dict__, "blend": False})
    for k, (a, b) in enumerate(pairs):
        result = motion.plan(robot, a, b, obstacles, settings, rng=np.random.default_rng(seed + 1000 + k))
        row = {"pair": k, "status": result.status.value, "waypoints": len(result.path),
               "plan_ms": 1e3 * result.plan_s, "simplify_ms": 1e3 * result.simplify_s}
        if result.ok:
            t0 = time.perf_counter()
            trajectory = motion.time_parametrize(result, robot, settings, obstacles)
            t_ms = 1e3 * (time.perf_counter() - t0)
            stopping = motion.time_parametrize(result, robot, stop, obstacles)
            report = motion.check(trajectory, robot, obstacles)
            t_opt = toppra_duration(result.path, vmax, amax)
            ok += int(report.ok)
            plan_ms.append(row["plan_ms"])
            simplify_ms.append(row["simplify_ms"])
            timing_ms.append(t_ms)
            ratios.append(trajectory.duration / t_opt)
            stop_ratios.append(stopping.duration / t_opt)
            row.update(timing_ms=t_ms, trajectory_s=trajectory.duration, stop_s=stopping.duration, toppra_s=t_opt,
                       ratio=ratios[-1], check="ok" if report.ok else report.summary())
        rows.append(row)
    n = max(1, len(pairs))
    figures = {
        "planned_pairs": len(pairs),
        "planned_success_rate": ok / n,
        "planned_plan_ms": _median(plan_ms),
        "planned_simplify_ms": _median(simplify_ms),
        "planned_timing_ms": _median(timing_ms),
        "planned_duration_ratio_vs_toppra": _median(ratios),
        "planned_stop_ratio_vs_toppra": _median(stop_ratios),
    }
    return rows, figures


UR5_CROSSING = np.array([-1.2, -1.0, 1.2, -1.5, -1.57, 0.0])
"""A UR5 configuration [rad] away from its home, free of collisions."""

_UNIT_CUBE = np.array(list(itertools.product((0.0, 1.0), repeat=3)))  # (8, 3)


def _link_box_corners(robot, q: np.ndarray, first_joint: int) -> np.ndarray:
    """``(K, 3)`` [m] corners of the bounding boxes of the robot's collision geometries
    carried by joint ``first_joint`` and those after it, at ``q``."""
    import pinocchio as pin

    data = robot.model.createData()
    gd = pin.GeometryData(robot.geom_model)
    pin.updateGeometryPlacements(robot.model, data, robot.geom_model, gd, q)
    corners = []
    for k in range(robot.n_robot_geoms):
        geometry = robot.geom_model.geometryObjects[k]
        if geometry.parentJoint < first_joint:
            continue
        shape = geometry.geometry
        shape.computeLocalAABB()
        lo, hi = np.asarray(shape.aabb_local.min_, float), np.asarray(shape.aabb_local.max_, float)
        M = gd.oMg[k]
        corners.append((lo + _UNIT_CUBE * (hi - lo)) @ np.asarray(M.rotation).T + np.asarray(M.translation))
    return np.concatenate(corners)


def enclosed_goal(robot, margin: float = 0.03, wall: float = 0.02, z_open: float = 0.25):
    """A start and a goal of a UR arm that no path joins: ``(q_start, q_goal, walls)``.

    At the goal the arm stands upright inside a closed tube (four walls and a lid around
    its links above ``z_open`` [m], ``margin`` [m] clear of them, open below); at the
    start it lies stretched out under the tube's open bottom. The elbow, 0.425 m from the
    shoulder on a UR5, can only enter the tube from above its lower edge, through a wall.
    """
    from ..geometry import Box, pose_matrix

    q_goal = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
    q_start = np.zeros(6)
    pts = _link_box_corners(robot, q_goal, first_joint=2)
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    (cx, cy), top = (lo[:2] + hi[:2]) / 2, hi[2]
    h, zc = top - z_open, z_open + (top - z_open) / 2
    sx, sy = hi[0] - lo[0], hi[1] - lo[1]
    walls = (Box("wall_x-", (wall, sy + 2 * wall, h), pose_matrix((lo[0] - wall / 2, cy, zc))),
             Box("wall_x+", (wall, sy + 2 * wall, h), pose_matrix((hi[0] + wall / 2, cy, zc))),
             Box("wall_y-", (sx, wall, h), pose_matrix((cx, lo[1] - wall / 2, zc))),
             Box("wall_y+", (sx, wall, h), pose_matrix((cx, hi[1] + wall / 2, zc))),
             Box("lid", (sx + 2 * wall, sy + 2 * wall, wall), pose_matrix((cx, cy, top + wall / 2))))
    return q_start, q_goal, walls


def invalid_endpoints(robot):
    """Three (q_start, q_goal, obstacles) problems of a UR arm that ``motion.plan``
    refuses before searching: the start in a cage around the wrist, the goal in it, and
    a start with ``shoulder_lift_joint`` above its upper limit (0 rad)."""
    from ..geometry import Box, pose_matrix

    wrist = robot.frame_pose(UR5_CROSSING, "wrist_2_link")[:3, 3]
    cage = (Box("cage", (0.1, 0.1, 0.1), pose_matrix(wrist)),)
    beyond = robot.home.copy()
    beyond[1] = 0.5
    return [(UR5_CROSSING, robot.home, cage), (robot.home, UR5_CROSSING, cage), (beyond, robot.home, ())]


def _refusal_figures(settings, no_path_time_limit: float = 0.3) -> dict[str, float]:
    from .. import motion
    from ..robot import Robot

    ur5 = Robot("ur5")
    problems = invalid_endpoints(ur5)
    motion.plan(ur5, *problems[0][:2], problems[0][2], settings)  # warm-up: the cage's collision model
    t0 = time.perf_counter()
    refused = [motion.plan(ur5, a, b, obstacles, settings) for a, b, obstacles in problems]
    refuse_ms = 1e3 * (time.perf_counter() - t0)
    q_start, q_goal, walls = enclosed_goal(ur5)
    limited = motion.MotionSettings(**{**settings.__dict__, "time_limit": no_path_time_limit})
    t0 = time.perf_counter()
    result = motion.plan(ur5, q_start, q_goal, walls, limited)
    no_path_s = time.perf_counter() - t0
    return {
        "refuse_invalid_ms": refuse_ms,
        "refused_all": all(r.status is not motion.PlanStatus.SUCCESS for r in refused),
        "no_path_s": no_path_s,
        "no_path_time_limit_s": no_path_time_limit,
        "no_path_status": result.status.value,
    }


def _median(values) -> float:
    return float(np.median(values)) if values else float("nan")


def run(opts: Settings) -> Report:
    """Plan, time and check every pair (see the module docstring)."""
    from .. import motion
    from ..robot import Robot
    from ..scene import load_scene

    robot = Robot(opts.robot)
    scene = load_scene(opts.object)
    obstacles = scene.obstacles
    settings = motion.load_motion_settings(opts.settings)
    rng = np.random.default_rng(opts.seed)
    chain = _view_chain(robot, scene, opts.pairs + 1, rng, opts.max_angle_deg)
    vmax = robot.velocity_limits * settings.velocity_scale
    amax = robot.acceleration_limits * settings.acceleration_scale
    # Warm-up (imports, collision-checker construction, OMPL and Ruckig set-up) outside timing.
    motion.time_parametrize(motion.plan(robot, chain[0].q, chain[1].q, obstacles, settings), robot, settings, obstacles)

    rows, plan_ms, simplify_ms, timing_ms, total_ms, durations, toppra, ratios = [], [], [], [], [], [], [], []
    successes = 0
    for k in range(opts.pairs):
        q_a, q_b = chain[k].q, chain[k + 1].q
        result = motion.plan(robot, q_a, q_b, obstacles, settings, rng=np.random.default_rng(opts.seed + k))
        row = {"pair": k, "joint_move_rad": float(np.max(np.abs(q_b - q_a))), "planner": result.planner or "-",
               "status": result.status.value, "waypoints": len(result.path),
               "plan_ms": 1e3 * result.plan_s, "simplify_ms": 1e3 * result.simplify_s}
        if result.ok:
            t0 = time.perf_counter()
            trajectory = motion.time_parametrize(result, robot, settings, obstacles)
            t_ms = 1e3 * (time.perf_counter() - t0)
            report = motion.check(trajectory, robot, obstacles)
            t_opt = toppra_duration(result.path, vmax, amax)
            plan_ms.append(row["plan_ms"])
            simplify_ms.append(row["simplify_ms"])
            timing_ms.append(t_ms)
            total_ms.append(row["plan_ms"] + row["simplify_ms"] + t_ms)
            durations.append(trajectory.duration)
            toppra.append(t_opt)
            ratios.append(trajectory.duration / t_opt)
            successes += int(report.ok)
            row.update(timing_ms=t_ms, trajectory_s=trajectory.duration, toppra_s=t_opt,
                       ratio=trajectory.duration / t_opt, check="ok" if report.ok else report.summary())
        else:
            row.update(timing_ms=float("nan"), trajectory_s=float("nan"), toppra_s=float("nan"),
                       ratio=float("nan"), check=result.message)
        rows.append(row)

    med = _median
    planned_rows, planned = [], {}
    if opts.planned_pairs > 0:
        pairs = _colliding_pairs(robot, obstacles, opts.planned_pairs, np.random.default_rng(opts.seed + 1))
        planned_rows, planned = _planned_figures(robot, obstacles, settings, pairs, opts.seed, vmax, amax)
    refusals = _refusal_figures(settings)

    figures = {
        "robot": opts.robot,
        "object": opts.object,
        "pairs": opts.pairs,
        "plan_ms": med(plan_ms),
        "simplify_ms": med(simplify_ms),
        "timing_ms": med(timing_ms),
        "total_ms": med(total_ms),
        "max_total_ms": float(np.max(total_ms)) if total_ms else float("nan"),
        "success_rate": successes / opts.pairs,
        "direct_rate": sum(r["planner"] == "direct" for r in rows) / opts.pairs,
        "trajectory_s": med(durations),
        "toppra_trajectory_s": med(toppra),
        "duration_ratio_vs_toppra": med(ratios),
        "max_duration_ratio_vs_toppra": float(np.max(ratios)) if ratios else float("nan"),
        **planned,
        **refusals,
    }
    title = (f"motion: {opts.pairs} view pairs, {opts.robot} in '{opts.object}' "
             f"(planner {settings.planner}, resolution {settings.collision_resolution} m)")
    if planned_rows:
        return Report([(title, rows), (f"planned: {len(planned_rows)} random configuration pairs whose straight "
                                       "line collides (OMPL, shortcutting, blended Ruckig timing)", planned_rows)],
                      figures)
    return Report([(title, rows)], figures)
