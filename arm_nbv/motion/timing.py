"""Ruckig timing of one path segment, and the pass-through velocities at the waypoints.

Timing through waypoints (the community Ruckig has no intermediate waypoints)
-----------------------------------------------------------------------------
Each path segment W_k → W_k+1 is one Ruckig problem with prescribed boundary states
(W_k, V_k, 0) → (W_k+1, V_k+1, 0), concatenated exactly. The ends are at rest. With
zero velocity at both ends of a segment, Ruckig's Phase synchronization keeps it on its
straight line (the one collision-checked by :func:`~arm_nbv.motion.plan`). At an interior
waypoint the pass-through velocity V_k points along the bisector of the two adjacent unit
directions; a joint that changes direction there (or does not move on one side) gets
zero velocity; each joint is capped by its velocity limit and by the speed from which it
could still stop, jerk-limited, within either adjacent segment's share of its travel; of
that largest admissible velocity, the fraction (0, ¼, ½, ¾, 1) that makes the two
adjacent Ruckig segments shortest is taken, waypoint by waypoint from stop-and-go, in two
sweeps, so the duration never exceeds stopping at every waypoint (how close it comes to
TOPPRA's time-optimal duration: ``docs/motion.md``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, Synchronization
from ruckig import Trajectory as RuckigTrajectory

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _Segment:
    """One Ruckig problem's solution: per joint, pieces (start time from the segment start
    [s], position [rad], velocity [rad/s], acceleration [rad/s²], jerk [rad/s³])."""

    duration: float
    pieces: tuple[np.ndarray, ...]  # per joint (P, 5)
    straight: bool


_RUCKIG: dict[int, tuple] = {}


def _ruckig(n: int):
    if n not in _RUCKIG:
        _RUCKIG[n] = (Ruckig(n), InputParameter(n), RuckigTrajectory(n))
    return _RUCKIG[n]


def _solve(q0, v0, q1, v1, vmax, amax, jmax):
    """Ruckig's time-optimal jerk-limited motion (q0, v0, 0) → (q1, v1, 0): its trajectory
    (reused buffer, valid until the next call) and whether both ends are at rest, or None.

    Phase synchronization when both ends are at rest (the motion stays on the straight
    line), Time synchronization otherwise.
    """
    n = len(q0)
    otg, inp, traj = _ruckig(n)
    inp.current_position = list(map(float, q0))
    inp.current_velocity = list(map(float, v0))
    inp.current_acceleration = [0.0] * n
    inp.target_position = list(map(float, q1))
    inp.target_velocity = list(map(float, v1))
    inp.target_acceleration = [0.0] * n
    inp.max_velocity = list(map(float, vmax))
    inp.max_acceleration = list(map(float, amax))
    inp.max_jerk = list(map(float, jmax))
    at_rest = not np.any(v0) and not np.any(v1)
    inp.synchronization = Synchronization.Phase if at_rest else Synchronization.Time
    result = otg.calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        log.debug("Ruckig failed (%s) for a segment", result)
        return None
    return traj, at_rest


def _ruckig_segment(q0, v0, q1, v1, vmax, amax, jmax) -> _Segment | None:
    """The pieces of :func:`_solve`'s motion, or None if Ruckig fails."""
    solved = _solve(q0, v0, q1, v1, vmax, amax, jmax)
    if solved is None:
        return None
    traj, at_rest = solved
    duration = float(traj.duration)
    pieces = []
    for profile in traj.profiles[0]:
        if profile.brake.duration > 0 or profile.accel.duration > 0:
            return None  # boundary states are within limits: never expected; fall back to rest
        rows = []
        cursor = 0.0
        for k in range(7):
            dt = profile.t[k]
            if dt > 0:
                rows.append((cursor, profile.p[k], profile.v[k], profile.a[k], profile.j[k]))
                cursor += dt
        if not rows or cursor < duration - 1e-12:  # Ruckig continues with constant acceleration
            rows.append((cursor, profile.pf, profile.vf, profile.af, 0.0))
        pieces.append(np.array(rows, float))
    return _Segment(duration, tuple(pieces), at_rest)


def _stop_velocity(distance: np.ndarray, amax: np.ndarray, jmax: np.ndarray) -> np.ndarray:
    """Largest speed [rad/s] from which a jerk-limited stop (starting at zero acceleration)
    travels at most ``distance`` [rad]: d = v·sqrt(v/j) below v = a²/j, else
    d = v²/(2a) + v·a/(2j)."""
    short = distance <= amax**3 / jmax**2
    v_short = np.cbrt(distance**2 * jmax)
    v_long = -amax**2 / (2 * jmax) + np.sqrt(amax**4 / (4 * jmax**2) + 2 * amax * distance)
    return np.where(short, v_short, v_long)


def _segment_duration(q0, v0, q1, v1, vmax, amax, jmax) -> float:
    """Duration [s] of :func:`_solve`'s motion (inf when Ruckig fails)."""
    solved = _solve(q0, v0, q1, v1, vmax, amax, jmax)
    return math.inf if solved is None else float(solved[0].duration)


BLEND_FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)
"""Fractions of the largest admissible pass-through velocity tried at each waypoint."""


def _blend_candidates(w: np.ndarray, k: int, vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray) -> np.ndarray:
    """The largest admissible pass-through velocity ``(nq,)`` [rad/s] at interior waypoint ``k``.

    Direction: the bisector of the unit directions of the two adjacent segments; a joint
    that turns back there (or rests on one side) gets 0. Magnitude: scaled up until some
    joint reaches its cap, each joint clipped to its cap = min(velocity limit, the speed
    from which it can still stop, jerk-limited, within either adjacent segment's travel).
    """
    d_in, d_out = w[k] - w[k - 1], w[k + 1] - w[k]
    b = d_in / np.linalg.norm(d_in) + d_out / np.linalg.norm(d_out)
    b = np.where(d_in * d_out > 0, b, 0.0)
    moving = np.abs(b) > 1e-12
    if not np.any(moving):
        return np.zeros_like(b)
    cap = np.minimum(vmax, _stop_velocity(np.minimum(np.abs(d_in), np.abs(d_out)), amax, jmax))
    scale = float(np.max(cap[moving] / np.abs(b[moving])))
    return np.clip(scale * b, -cap, cap)


def _blend_velocities(w: np.ndarray, vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray,
                      sweeps: int = 2) -> np.ndarray:
    """Pass-through velocities ``(M, nq)`` [rad/s] at the waypoints (0 at both ends).

    Starting from rest at every waypoint (stop-and-go), each interior waypoint in turn
    takes the fraction (:data:`BLEND_FRACTIONS`) of its largest admissible velocity that
    minimises the duration of its two adjacent Ruckig segments, the neighbours fixed;
    ``sweeps`` passes. The total duration never increases along the way, so the result is
    at least as fast as stopping at every waypoint.
    """
    m = len(w)
    out = np.zeros_like(w)
    if m < 3:
        return out
    full = [None] + [_blend_candidates(w, k, vmax, amax, jmax) for k in range(1, m - 1)] + [None]
    for _ in range(sweeps):
        changed = False
        for k in range(1, m - 1):
            if not np.any(full[k]):
                continue
            best, best_v = math.inf, out[k]
            for f in BLEND_FRACTIONS:
                v = full[k] * f
                d = (_segment_duration(w[k - 1], out[k - 1], w[k], v, vmax, amax, jmax)
                     + _segment_duration(w[k], v, w[k + 1], out[k + 1], vmax, amax, jmax))
                if d < best - 1e-9:
                    best, best_v = d, v
            if not np.array_equal(best_v, out[k]):
                out[k] = best_v
                changed = True
        if not changed:
            break
    return out


def _estimated_duration(q: np.ndarray, limits, blend: bool) -> float:
    """[s] to traverse waypoints ``q`` as :func:`~arm_nbv.motion.time_parametrize` would before its
    collision re-check (blending through the waypoints, or stopping at each)."""
    v = _blend_velocities(q, *limits) if blend else np.zeros_like(q)
    return sum(_segment_duration(q[k], v[k], q[k + 1], v[k + 1], *limits) for k in range(len(q) - 1))
