"""The reachability filter: the verdict on every candidate view.

The filter
----------
1. Every candidate is solved from the current configuration ``q_now`` at the
   ``first_pass_rolls`` rolls (of ``n_rolls``; the view does not fix the roll) that turn
   the camera least from its current orientation. Converged solutions are
   collision-checked in order of joint-space distance to ``q_now``; the first free one is
   the answer (the closest collision-free solution among those found).
2. Candidates without a free solution are solved again, in one batch: at the other
   rolls from ``q_now``; from the solutions of their nearest reachable neighbours
   (``n_neighbour_seeds``); from seeded random configurations (``n_random_seeds`` per
   candidate, rolls in turn); and from ``q_now`` with the position limits ignored. A
   candidate that only the last reaches is reachable only outside the limits
   (``JOINT_LIMITS``); one that nothing reaches is ``NO_IK``.
3. Candidates nearly reached (their solutions collide, or lie only outside the limits)
   get ``n_extra_seeds`` more random starts, and their limit-violating solution pulled
   back inside the limits as one more start; out-of-reach (``NO_IK``) ones do not.

A candidate whose solutions all collide gets ``SELF_COLLISION`` or
``ENVIRONMENT_COLLISION`` (the kind of the closest colliding solution).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from ..robot import CollisionResult, Robot
from ..validation import check_pose_array, check_q
from ..views import sample_global
from .ik import _CONTINUE_ERROR, Reason, ReachOptions, _Solver
from .kinematics import _kinematics

log = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class ReachResult:
    """The verdict on one candidate view.

    For a reachable view ``q`` is the configuration and ``camera_to_world`` its camera
    pose (= ``target`` turned by ``roll`` about the optical axis, within tolerance). For
    an unreachable one they describe the closest attempt: the colliding solution, the
    solution outside the limits, or the IK's last iterate.
    """

    index: int
    """Position of the candidate in the input."""
    target: np.ndarray
    """``(4, 4)`` candidate ``camera_to_world`` as given (roll 0 from the samplers)."""
    reason: Reason
    q: np.ndarray
    """``(nq,)`` configuration [rad]."""
    roll: float
    """Rotation [rad] about the optical axis applied to ``target``."""
    camera_to_world: np.ndarray
    """``(4, 4)`` camera pose at ``q`` (forward kinematics)."""
    position_error: float = math.inf
    """Distance [m] between the pose at ``q`` and the rolled target."""
    orientation_error: float = math.inf
    """Angle [rad] between the pose at ``q`` and the rolled target."""
    collision_pair: tuple[str, ...] = ()
    """The two geometries in contact, for the collision reasons."""

    @property
    def reachable(self) -> bool:
        return self.reason is Reason.REACHABLE


def roll_values(n_rolls: int) -> np.ndarray:
    """The rolls [rad] tried about the optical axis: ``2π k / n_rolls``."""
    return 2.0 * math.pi * np.arange(n_rolls) / n_rolls


def _roll_about_z(rolls: np.ndarray) -> np.ndarray:
    c, s = np.cos(rolls), np.sin(rolls)
    R = np.zeros((len(rolls), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    return R


@dataclass(frozen=True, eq=False)
class _Solution:
    """One IK answer for a candidate, kept while :func:`filter` looks for a better one."""

    rank: float
    """What "better" compares, smaller first: for a converged solution its joint-space
    distance to ``q_now`` [rad], for an attempt that did not converge its position plus
    orientation error [m + rad]."""
    q: np.ndarray
    """``(nq,)`` [rad]."""
    roll: float
    """[rad] about the optical axis, applied to the candidate's target."""
    position_error: float
    """[m]"""
    orientation_error: float
    """[rad]"""
    collision: CollisionResult | None = None
    """For a colliding solution, what touches (``kind`` ``"self"`` or ``"environment"``, and the pair)."""


@dataclass
class _Candidate:
    """Book-keeping of one candidate during :func:`filter`."""

    best_collision: _Solution | None = None
    """The converged, colliding solution closest to ``q_now``."""
    best_limits: _Solution | None = None
    """The closest solution found only with the position limits ignored (wrapped by ±2π)."""
    best_attempt: _Solution | None = None
    """The non-converged attempt with the smallest error."""
    result: ReachResult | None = None
    """The verdict, once a collision-free solution within the limits is found."""


def filter(
    robot: Robot,
    candidate_poses: np.ndarray,
    q_now: np.ndarray,
    obstacles=(),
    options: ReachOptions | None = None,
    rng: np.random.Generator | None = None,
) -> list[ReachResult]:
    """The verdict on every candidate view, in input order (see the module docstring).

    Args:
        robot: The arm.
        candidate_poses: ``(N, 4, 4)`` ``camera_to_world`` targets (world frame).
        q_now: ``(nq,)`` current configuration [rad], the first IK start and the
            reference for "closest".
        obstacles: Environment obstacles (:mod:`arm_nbv.geometry`), e.g. ``scene.obstacles``.
        options: IK and filter settings.
        rng: Generator for the random restarts (``default_rng(0)`` when omitted, so that
            the filter is deterministic either way).

    Returns:
        ``N`` :class:`ReachResult`, never ``None``.
    """
    options = options or ReachOptions()
    rng = rng if rng is not None else np.random.default_rng(0)
    poses = check_pose_array("candidate_poses", candidate_poses)
    q_now = check_q("q_now", q_now, robot)
    checker = robot.collision_checker(tuple(obstacles))
    solver = _Solver(robot, _kinematics(robot), options)
    N, nq = len(poses), robot.nq
    if N == 0:
        return []
    rolls = roll_values(options.n_rolls)
    n_r = len(rolls)
    base_poses = robot.world_to_base @ poses
    R_roll = _roll_about_z(rolls)
    # Targets (N, n_r): R* = R_view Rz(roll), p* = p_view.
    R_all = base_poses[:, None, :3, :3] @ R_roll[None]
    p_all = np.broadcast_to(base_poses[:, None, :3, 3], (N, n_r, 3))
    cands = [_Candidate() for _ in range(N)]

    def consider(idx: np.ndarray, roll_idx: np.ndarray, q: np.ndarray, e_p: np.ndarray, e_o: np.ndarray):
        """Record attempts; collision-check converged ones closest-first per candidate."""
        ok = solver.converged(e_p, e_o)
        dist = np.linalg.norm(q - q_now, axis=-1)
        err = e_p + e_o
        for k in np.flatnonzero(~ok):
            c = cands[idx[k]]
            if c.best_attempt is None or err[k] < c.best_attempt.rank:
                c.best_attempt = _Solution(err[k], q[k], rolls[roll_idx[k]], e_p[k], e_o[k])
        order = np.flatnonzero(ok)
        order = order[np.lexsort((dist[order], idx[order]))]
        for k in order:
            c = cands[idx[k]]
            if c.result is not None:
                continue
            res = checker.check(q[k])
            if res.free:
                c.result = _reachable(robot, idx[k], poses[idx[k]], q[k], rolls[roll_idx[k]], e_p[k], e_o[k])
            elif c.best_collision is None or dist[k] < c.best_collision.rank:
                c.best_collision = _Solution(dist[k], q[k], rolls[roll_idx[k]], e_p[k], e_o[k], collision=res)

    # 1. From q_now, the rolls that turn the camera least from its current orientation
    #    (their solutions are the nearest in joint space, as the wrist turns least).
    R_now = (robot.world_to_base @ robot.camera_pose(q_now))[:3, :3]
    closeness = np.einsum("ij,nrij->nr", R_now, R_all)  # trace(R_nowᵀ R*) = 1 + 2 cos(angle)
    order = np.argsort(-closeness, axis=1, kind="stable")
    k1 = min(max(options.first_pass_rolls, 1), n_r)
    idx = np.repeat(np.arange(N), k1)
    roll_idx = order[:, :k1].reshape(-1)
    q, e_p, e_o = solver.solve(R_all[idx, roll_idx], p_all[idx, roll_idx], np.tile(q_now, (len(idx), 1)), groups=idx,
                               max_iterations=min(options.first_pass_iterations, options.max_iterations))
    consider(idx, roll_idx, q, e_p, e_o)
    unresolved = np.array([c.result is None for c in cands])
    going = unresolved[idx] & ~solver.converged(e_p, e_o) & (e_p + e_o < _CONTINUE_ERROR)
    cont_idx, cont_roll, cont_q = idx[going], roll_idx[going], q[going]
    # The other rolls, from q_now, join the second pass.
    rest = np.flatnonzero(unresolved)
    cont_idx = np.concatenate([cont_idx, np.repeat(rest, n_r - k1)])
    cont_roll = np.concatenate([cont_roll, order[rest, k1:].reshape(-1)])
    cont_q = np.vstack([cont_q, np.tile(q_now, (len(rest) * (n_r - k1), 1))])

    # 2. For candidates without a free solution, in one batch: random restarts (inside
    #    the limits), and the limits ignored from q_now (every roll), which tells
    #    JOINT_LIMITS from NO_IK should the restarts find nothing either.
    todo = np.array([i for i in range(N) if cands[i].result is None], int)
    S = options.n_random_seeds
    L = n_r if options.classify_joint_limits else 0
    if len(todo) and S + L + len(cont_idx):
        idx_r = np.repeat(todo, S)
        roll_r = (np.tile(np.arange(S), len(todo)) + rng.integers(0, n_r, len(idx_r))) % n_r
        seeds = rng.uniform(robot.lower, robot.upper, (len(idx_r), nq))
        idx_l = np.repeat(todo, L)
        roll_l = np.tile(np.arange(L), len(todo))
        nb_idx, nb_roll, nb_q = _neighbour_starts(cands, todo, poses, rolls, options.n_neighbour_seeds, nq)
        idx_r = np.concatenate([cont_idx, nb_idx, idx_r])
        roll_r = np.concatenate([cont_roll, nb_roll, roll_r])
        seeds = np.vstack([cont_q, nb_q, seeds])
        idx = np.concatenate([idx_r, idx_l])
        roll_idx = np.concatenate([roll_r, roll_l])
        starts = np.vstack([seeds, np.tile(q_now, (len(idx_l), 1))])
        clip = np.arange(len(idx)) < len(idx_r)
        # Groups: the restarts of a candidate are independent tries (no grace); its
        # limits-ignored rolls form one group.
        groups = np.where(clip, np.arange(len(idx)) + N, idx)
        q, e_p, e_o = solver.solve(R_all[idx, roll_idx], p_all[idx, roll_idx], starts, clip=clip, groups=groups)
        r = len(idx_r)
        consider(idx[:r], roll_idx[:r], q[:r], e_p[:r], e_o[:r])
        ok = solver.converged(e_p[r:], e_o[r:])
        dist = np.linalg.norm(q[r:] - q_now, axis=-1)
        for k in np.flatnonzero(ok):
            c = cands[idx[r + k]]
            qk = solver.wrap_into_limits(q[r + k])
            if robot.within_limits(qk):
                # Reached only without the projection; a genuine solution (rare).
                if c.result is None and checker.is_free(qk):
                    c.result = _reachable(robot, idx[r + k], poses[idx[r + k]], qk, rolls[roll_idx[r + k]], e_p[r + k],
                                          e_o[r + k])
                continue
            if c.best_limits is None or dist[k] < c.best_limits.rank:
                c.best_limits = _Solution(dist[k], qk, rolls[roll_idx[r + k]], e_p[r + k], e_o[r + k])

    # 3. Candidates nearly reached (solutions that collide, or only outside the limits):
    #    more random starts, and the limit-violating solution pulled inside the limits.
    near = np.array([i for i, c in enumerate(cands) if c.result is None
                     and (c.best_collision is not None or c.best_limits is not None)], int)
    E = options.n_extra_seeds
    if len(near) and E:
        idx = np.repeat(near, E)
        roll_idx = (np.tile(np.arange(E), len(near)) + rng.integers(0, n_r, len(idx))) % n_r
        starts = rng.uniform(robot.lower, robot.upper, (len(idx), nq))
        pulled = [i for i in near if cands[i].best_limits is not None]
        if pulled:
            idx = np.concatenate([idx, pulled])
            roll_idx = np.concatenate([roll_idx, [int(np.argmin(np.abs(rolls - cands[i].best_limits.roll))) for i in pulled]])
            starts = np.vstack([starts, np.clip([cands[i].best_limits.q for i in pulled], robot.lower, robot.upper)])
        q, e_p, e_o = solver.solve(R_all[idx, roll_idx], p_all[idx, roll_idx], starts)
        consider(idx, roll_idx, q, e_p, e_o)

    out = []
    for i, c in enumerate(cands):
        if c.result is not None:
            out.append(c.result)
        elif c.best_collision is not None:
            s = c.best_collision
            reason = Reason.SELF_COLLISION if s.collision.kind == "self" else Reason.ENVIRONMENT_COLLISION
            out.append(_unreachable(robot, i, poses[i], reason, s, tuple(s.collision.pair or ())))
        elif c.best_limits is not None:
            out.append(_unreachable(robot, i, poses[i], Reason.JOINT_LIMITS, c.best_limits))
        else:
            out.append(_unreachable(robot, i, poses[i], Reason.NO_IK, c.best_attempt))
    if log.isEnabledFor(logging.DEBUG):
        counts = {r: sum(x.reason is r for x in out) for r in Reason}
        log.debug("reach filter: %d candidates, %s", N, {r.value: n for r, n in counts.items() if n})
    return out


def _neighbour_starts(cands: list[_Candidate], todo: np.ndarray, poses: np.ndarray, rolls: np.ndarray, k: int,
                      nq: int):
    """Starts for the unresolved candidates ``todo`` from the solutions of the ``k`` nearest
    reachable candidates (nearest camera positions), at the roll each of those used:
    neighbouring views have neighbouring solutions, often on a branch ``q_now`` missed."""
    solved = [i for i, c in enumerate(cands) if c.result is not None]
    if not solved or k <= 0 or not len(todo):
        return np.zeros(0, int), np.zeros(0, int), np.zeros((0, nq))
    positions = poses[:, :3, 3]
    d = np.linalg.norm(positions[todo][:, None] - positions[solved][None], axis=-1)  # (T, S)
    nearest = np.argsort(d, axis=1)[:, :k]
    idx, roll_idx, qs = [], [], []
    for t, row in zip(todo, nearest):
        for j in row:
            r = cands[solved[j]].result
            idx.append(t)
            roll_idx.append(int(np.argmin(np.abs(rolls - r.roll))))
            qs.append(r.q)
    return np.array(idx, int), np.array(roll_idx, int), np.array(qs)


def _reachable(robot: Robot, index: int, target: np.ndarray, q: np.ndarray, roll: float, e_p: float, e_o: float) -> ReachResult:
    q = np.array(q, float)
    return ReachResult(int(index), target, Reason.REACHABLE, q, float(roll), robot.camera_pose(q), float(e_p), float(e_o))


def _unreachable(robot: Robot, index: int, target: np.ndarray, reason: Reason, closest: _Solution,
                 pair: tuple[str, ...] = ()) -> ReachResult:
    q = closest.q
    return ReachResult(index, target, reason, q, float(closest.roll), robot.camera_pose(q),
                       float(closest.position_error), float(closest.orientation_error), pair)


def reachable_fraction(results: list[ReachResult]) -> float:
    """Share of ``results`` that are reachable (0 for none)."""
    return sum(r.reachable for r in results) / len(results) if results else 0.0


def sample_reachable(robot: Robot, hemisphere, count: int, rng: np.random.Generator, obstacles=(),
                     q_start: np.ndarray | None = None, max_sampled: int | None = None) -> tuple[list[ReachResult], int]:
    """Up to ``count`` views drawn uniformly in area over the hemisphere's band
    (:func:`arm_nbv.views.sample_global`) that the arm reaches from ``q_start`` (default
    its home configuration), sampled in batches until ``count`` are found or
    ``max_sampled`` (default ``40 * count``) were drawn.

    Returns:
        The first ``count`` reachable verdicts (fewer when the cap was hit) and how many
        views were drawn.
    """
    q_start = robot.home if q_start is None else q_start
    max_sampled = max_sampled or 40 * count
    chosen: list[ReachResult] = []
    sampled = 0
    while len(chosen) < count and sampled < max_sampled:
        n = min(max(2 * (count - len(chosen)), 16), max_sampled - sampled)
        poses = sample_global(hemisphere, n, rng)
        sampled += n
        chosen += [v for v in filter(robot, poses, q_start, obstacles, None, rng) if v.reachable]
    return chosen[:count], sampled
