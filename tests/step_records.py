"""Complete :class:`arm_nbv.records.StepRecord` values for tests that write a run directory
by hand: every key a step's line holds, and the optional ones of each kind."""

from __future__ import annotations

import dataclasses

import numpy as np

from arm_nbv.records import (Candidate, Choice, Execution, Motion, MotionAttempt, StepRecord, Timings, TrajectoryCheck,
                             matrix)


def pose(x: float, y: float, z: float) -> tuple:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return matrix(T)


def candidate(i: int, reason: str, score: float | None = None, **arm) -> Candidate:
    """A candidate at ``(0.1 i, 0, 0.3)``; a reachable one gets joints, a roll and ``score``."""
    if reason != "REACHABLE":
        return Candidate(index=i, reason=reason, camera_to_world=pose(0.1 * i, 0.0, 0.3), **arm)
    return Candidate(index=i, reason=reason, camera_to_world=pose(0.1 * i, 0.0, 0.3), q=(0.1 * i,) * 6, roll=1.5,
                     score=score, **arm)


EXECUTED = MotionAttempt(
    candidate=0, rank=1, status="SUCCESS", plan_s=0.25, simplify_s=0.125, message="rrt_connect: 3 waypoints",
    waypoints=3, duration_s=1.5,
    check=TrajectoryCheck(ok=True, summary="ok: 1.500 s", failures=()),
    execution=Execution(ok=True, status="SUCCESS", tracking_error=0.0, tracking_error_m=0.0, object_distance=None,
                        goal_error=0.0, simulated_time=1.5, wall_time=0.03125, mode="kinematic", message="reached the goal",
                        contacts=(), n_contacts=0))
NO_PATH = MotionAttempt(candidate=3, rank=0, status="NO_PATH", plan_s=1.0, simplify_s=0.0,
                        message="no exact solution within 1 s", waypoints=0)


def step(k: int, candidates: list[Candidate] | None = None, score_name: str = "utility", utility: float | None = 0.02,
         **changes) -> StepRecord:
    """Step ``k`` (``initial`` below 2, then ``planned``), its motion one failed plan and
    one executed trajectory; ``changes`` replace fields."""
    if candidates is None:
        candidates = [candidate(0, "REACHABLE", 0.02), candidate(1, "NO_IK")]
    reasons: dict[str, int] = {}
    for c in candidates:
        reasons[c.reason] = reasons.get(c.reason, 0) + 1
    record = StepRecord(
        step=k, kind="planned" if k >= 2 else "initial", planner="uncertainty" if k >= 2 else "random",
        n_sampled=len(candidates), n_reachable=reasons.get("REACHABLE", 0), reasons=reasons,
        candidates=tuple(candidates), score_name=score_name,
        ranking=tuple(c.index for c in candidates if c.reachable),
        choice=Choice(candidate=0, rank=1, score=utility, utility=utility, utility_without_arm=utility,
                      camera_to_world=pose(0.0, 0.0, 0.3), q=(0.0,) * 6, roll=1.5),
        motion=Motion(attempts=(NO_PATH, EXECUTED), duration_s=1.5),
        q_start=(0.0,) * 6, q_final=(0.1,) * 6, camera_to_world=pose(0.4, 0.0, 0.4), pose_error_m=0.0001,
        pose_error_rad=0.0002, reached=True, arm_fraction=0.0,
        camera_path=((0.0, 0.0, 0.5), (0.4, 0.0, 0.4)),
        image=f"images/{k:03d}.png", depth=f"depth/{k:03d}.png", mask=f"masks/{k:03d}.png",
        trajectory=f"trajectories/{k:03d}.npz",
        timings=Timings(sample_s=0.0, reach_s=0.5, score_s=1.0, motion_s=0.1, execute_s=0.0, capture_s=0.0, map_s=0.0,
                        frames_s=0.0, record_s=0.0, plan_step_s=1.6))
    return dataclasses.replace(record, **changes)
