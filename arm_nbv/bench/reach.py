"""``arm-nbv bench reach``: the reachability filter against PyBullet's IK, in the ``car`` scene.

For every seed: the arm starts at a reachable random view of the scene's hemisphere
(``q_now``), 50 local candidates are drawn around it (view change ≤ 60°, as in a
mission step), and

- ``reach.filter`` judges them (IK over 8 rolls, random restarts, coal collision checks
  with the arm, its camera housing, the table and the object): time per candidate and
  the share found reachable;
- the same filter with PyBullet's ``calculateInverseKinematics`` as the IK (from
  ``q_now``, rolls in turn, same tolerance, limits and collision checks): the same two
  figures;
- IK success on targets known to be reachable (``success_rate``): the camera poses of
  random collision-free configurations within ±0.5 rad of ``q_now``; both solvers start
  at ``q_now``; an answer succeeds when Pinocchio's FK of it is within 1 mm / 1 mrad of
  the target and within the position limits (revolute joints wrapped by 2π first).
  ``candidate_success_rate``: the same on the local candidates that either filter found
  reachable, at the roll it used.

The figures are medians over seeds (times) and pooled rates, all measured in this run.
``ms_per_candidate`` is wall-clock time; ``cpu_ms_per_candidate`` is this process's CPU
time over the same calls (the steadier figure on a machine shared with other jobs).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .. import reach, views
from ..robot import Robot
from ..scene import load_scene
from ._report import Report

PERTURBATION = 0.5  # [rad] half-width of the box around q_now the known-reachable targets come from


@dataclass(frozen=True)
class Settings:
    """What ``arm-nbv bench reach`` measures (one flag per field)."""

    robot: str = "ur5"
    """Robot preset."""
    scene: str = "car"
    """Scene preset."""
    seeds: int = 5
    """Repetitions with different seeds."""
    candidates: int = 50
    """Local candidates per seed."""
    targets: int = 50
    """Known-reachable IK targets per seed."""


class PyBulletIk:
    """PyBullet's IK for the camera of ``robot``: same URDF, a DIRECT client, fixed base."""

    def __init__(self, robot: Robot):
        import pybullet as pb  # the baseline solver, only when compared

        self.pb = pb
        self.robot = robot
        self.client = pb.connect(pb.DIRECT)
        base = robot.base_to_world
        self.body = pb.loadURDF(robot.urdf_path, base[:3, 3].tolist(), Rotation.from_matrix(base[:3, :3]).as_quat().tolist(),
                                useFixedBase=True, physicsClientId=self.client)
        names = {}
        self.movable = []
        tool_link = None
        for j in range(pb.getNumJoints(self.body, physicsClientId=self.client)):
            info = pb.getJointInfo(self.body, j, physicsClientId=self.client)
            names[info[1].decode()] = j
            if info[2] != pb.JOINT_FIXED:
                self.movable.append(info[1].decode())
            if info[12].decode() == robot.config.tool_frame:
                tool_link = j
        if tool_link is None:
            raise RuntimeError(f"PyBullet has no link '{robot.config.tool_frame}' in {robot.urdf_path}")
        self.tool_link = tool_link
        self.joint_ids = [names[n] for n in robot.joint_names]
        self.locked = {names[n]: v for n, v in robot.config.locked_joints.items()}
        self.ik_index = [self.movable.index(n) for n in robot.joint_names]
        # PyBullet's IK drives the link's URDF frame (checked: aiming its inertial frame
        # instead misses the Panda hand by centimetres): aim it where the tool frame must be.
        self.camera_to_tool = np.linalg.inv(robot.config.tool_to_camera.matrix)

    def solve(self, camera_to_world: np.ndarray, q_start: np.ndarray) -> np.ndarray:
        """PyBullet's answer for camera pose ``camera_to_world``, starting at ``q_start``."""
        pb = self.pb
        for j, v in zip(self.joint_ids, q_start):
            pb.resetJointState(self.body, j, float(v), physicsClientId=self.client)
        for j, v in self.locked.items():
            pb.resetJointState(self.body, j, v, physicsClientId=self.client)
        T = camera_to_world @ self.camera_to_tool
        sol = pb.calculateInverseKinematics(
            self.body, self.tool_link, T[:3, 3].tolist(), Rotation.from_matrix(T[:3, :3]).as_quat().tolist(),
            maxNumIterations=100, residualThreshold=1e-6, physicsClientId=self.client)
        return np.array([sol[i] for i in self.ik_index])

    def close(self):
        self.pb.disconnect(self.client)


def _judge(robot: Robot, q: np.ndarray, target: np.ndarray, options: reach.ReachOptions) -> tuple[bool, np.ndarray]:
    """(success, q wrapped into the limits): FK within tolerance and q within the limits."""
    two_pi = 2.0 * math.pi
    q = np.array(q, float)
    for shift in (-two_pi, two_pi):
        moved = q + shift
        fix = ((q > robot.upper) | (q < robot.lower)) & (moved >= robot.lower) & (moved <= robot.upper)
        q = np.where(fix, moved, q)
    T = robot.camera_pose(q)
    e_p = np.linalg.norm(T[:3, 3] - target[:3, 3])
    cos = np.clip((np.trace(T[:3, :3].T @ target[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    ok = e_p <= options.position_tolerance and math.acos(cos) <= options.orientation_tolerance
    return bool(ok and robot.within_limits(q)), q


def _rolled(pose: np.ndarray, roll: float) -> np.ndarray:
    c, s = math.cos(roll), math.sin(roll)
    out = pose.copy()
    out[:3, :3] = pose[:3, :3] @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return out


def pybullet_filter(ik: PyBulletIk, robot: Robot, poses: np.ndarray, q_now: np.ndarray, obstacles,
                    options) -> list[float | None]:
    """The reach filter with PyBullet's IK: rolls in turn from ``q_now``, first free answer
    wins; the roll used per candidate, ``None`` when unreachable."""
    checker = robot.collision_checker(obstacles)
    out = []
    for pose in poses:
        found = None
        for roll in reach.roll_values(options.n_rolls):
            target = _rolled(pose, roll)
            ok, q = _judge(robot, ik.solve(target, q_now), target, options)
            if ok and checker.is_free(q):
                found = float(roll)
                break
        out.append(found)
    return out


def _start(robot: Robot, hemisphere, obstacles, rng) -> reach.ReachResult:
    """A reachable random view of the hemisphere, solved from home: where the arm starts."""
    for _ in range(20):
        results = reach.filter(robot, views.sample_global(hemisphere, 10, rng), robot.home, obstacles, rng=rng)
        ok = [r for r in results if r.reachable]
        if ok:
            return ok[0]
    raise RuntimeError("no reachable view on the hemisphere from home")


def _targets(robot: Robot, q_now: np.ndarray, obstacles, n: int, rng) -> np.ndarray:
    checker = robot.collision_checker(obstacles)
    out = []
    while len(out) < n:
        q = np.clip(q_now + rng.uniform(-PERTURBATION, PERTURBATION, robot.nq), robot.lower, robot.upper)
        if checker.is_free(q):
            out.append(robot.camera_pose(q))
    return np.array(out)


def run(opts: Settings) -> Report:
    """Time the filter and both IK solvers (see the module docstring)."""
    robot = Robot(opts.robot)
    scene = load_scene(opts.scene)
    obstacles = tuple(scene.obstacles)
    hemisphere = scene.hemisphere
    options = reach.ReachOptions()
    robot.collision_checker(obstacles)  # build (and load the meshes) before timing
    ik = PyBulletIk(robot)
    rows = []
    ours_ms, pb_ms, ours_ik_ms, pb_ik_ms, ours_cpu, pb_cpu = [], [], [], [], [], []
    n_reach = n_pb_reach = n_cand = 0
    n_ok = n_pb_ok = n_targets = 0
    n_union = n_union_ok = n_union_pb_ok = 0
    reasons = {r: 0 for r in reach.Reason}
    try:
        # Warm-up (imports, caches) outside the timings.
        reach.filter(robot, views.sample_global(hemisphere, 2, np.random.default_rng(99)), robot.home, obstacles)
        for seed in range(opts.seeds):
            rng = np.random.default_rng(seed)
            start = _start(robot, hemisphere, obstacles, rng)
            q_now = start.q
            cands = views.sample_local(hemisphere, start.camera_to_world, opts.candidates, rng)

            t0, c0 = time.perf_counter(), time.process_time()
            results = reach.filter(robot, cands, q_now, obstacles, options, rng=np.random.default_rng(seed))
            ms = (time.perf_counter() - t0) * 1e3 / len(cands)
            cpu_ms = (time.process_time() - c0) * 1e3 / len(cands)
            t0, c0 = time.perf_counter(), time.process_time()
            pb_results = pybullet_filter(ik, robot, cands, q_now, obstacles, options)
            pms = (time.perf_counter() - t0) * 1e3 / len(cands)
            pcpu_ms = (time.process_time() - c0) * 1e3 / len(cands)

            targets = _targets(robot, q_now, obstacles, opts.targets, rng)
            t0 = time.perf_counter()
            ours = [reach.solve_ik(robot, T, q_now, options=options, rng=np.random.default_rng(seed)) for T in targets]
            ik_ms = (time.perf_counter() - t0) * 1e3 / len(targets)
            ok = sum(_judge(robot, r.q, T, options)[0] and r.success for r, T in zip(ours, targets))
            t0 = time.perf_counter()
            answers = [ik.solve(T, q_now) for T in targets]
            pik_ms = (time.perf_counter() - t0) * 1e3 / len(targets)
            pb_ok = sum(_judge(robot, q, T, options)[0] for q, T in zip(answers, targets))
            # Second target set: the candidates either filter reached, at the roll it used.
            union = [_rolled(r.target, r.roll) if r.reachable else _rolled(r.target, pr)
                     for r, pr in zip(results, pb_results) if r.reachable or pr is not None]
            u_ok = sum(reach.solve_ik(robot, T, q_now, options=options, rng=np.random.default_rng(seed)).success
                       for T in union)
            u_pb_ok = sum(_judge(robot, ik.solve(T, q_now), T, options)[0] for T in union)
            n_union += len(union)
            n_union_ok += u_ok
            n_union_pb_ok += u_pb_ok

            reach_n = sum(r.reachable for r in results)
            for r in results:
                reasons[r.reason] += 1
            ours_ms.append(ms)
            pb_ms.append(pms)
            ours_cpu.append(cpu_ms)
            pb_cpu.append(pcpu_ms)
            ours_ik_ms.append(ik_ms)
            pb_ik_ms.append(pik_ms)
            n_reach += reach_n
            n_pb_reach += sum(r is not None for r in pb_results)
            n_cand += len(cands)
            n_ok += ok
            n_pb_ok += pb_ok
            n_targets += len(targets)
            rows.append({
                "seed": seed,
                "filter_ms/cand": ms,
                "cpu_ms/cand": cpu_ms,
                "reachable": f"{reach_n}/{len(cands)}",
                "pybullet_ms/cand": pms,
                "pb_cpu_ms/cand": pcpu_ms,
                "pb_reachable": f"{sum(r is not None for r in pb_results)}/{len(cands)}",
                "ik_success": f"{ok}/{len(targets)}",
                "ik_ms": ik_ms,
                "pb_ik_success": f"{pb_ok}/{len(targets)}",
                "pb_ik_ms": pik_ms,
            })
    finally:
        ik.close()
    figures = {
        "robot": opts.robot,
        "scene": opts.scene,
        "seeds": opts.seeds,
        "candidates_per_seed": opts.candidates,
        "ms_per_candidate": float(np.median(ours_ms)),
        "reachable_fraction": n_reach / n_cand,
        "pybullet_ms_per_candidate": float(np.median(pb_ms)),
        "cpu_ms_per_candidate": float(np.median(ours_cpu)),
        "pybullet_cpu_ms_per_candidate": float(np.median(pb_cpu)),
        "pybullet_reachable_fraction": n_pb_reach / n_cand,
        "success_rate": n_ok / n_targets,
        "pybullet_success_rate": n_pb_ok / n_targets,
        "candidate_success_rate": n_union_ok / max(n_union, 1),
        "pybullet_candidate_success_rate": n_union_pb_ok / max(n_union, 1),
        "ik_ms_per_target": float(np.median(ours_ik_ms)),
        "pybullet_ik_ms_per_target": float(np.median(pb_ik_ms)),
        "speedup_vs_pybullet_filter": float(np.median(pb_ms) / np.median(ours_ms)),
        "reasons": {r.value: n for r, n in reasons.items()},
    }
    title = (f"reach filter, {opts.robot} in '{opts.scene}': {opts.candidates} local candidates (≤60° view change) per seed; "
             f"IK success on {opts.targets} known-reachable targets (FK of random free configurations within "
             f"±{PERTURBATION} rad of q_now), tolerance {options.position_tolerance * 1e3:g} mm / "
             f"{options.orientation_tolerance * 1e3:g} mrad, within limits")
    return Report([(title, rows)], figures)
