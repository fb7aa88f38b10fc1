"""The :class:`Trajectory` and :func:`time_parametrize`, which builds one along a path.

Blended segments leave the straight lines, so each is re-checked densely (same
resolution rule, with a velocity bound between samples); a segment that collides or
leaves the position limits halves the blend velocities at its two ends, and after
``blend_attempts`` halvings stops there (zero velocity: straight and already checked).
The result can only be as slow as stopping at every waypoint, which is the floor.

The :class:`Trajectory` keeps Ruckig's piecewise-constant-jerk pieces (per joint: start
time, position, velocity, acceleration, jerk) and evaluates them itself, vectorized;
:meth:`Trajectory.save` writes exactly those numbers, so a loaded trajectory reproduces
every sample bit for bit.
"""

from __future__ import annotations

import logging
import math
import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..errors import AssetError
from .planning import PlanResult
from .settings import SIM_DT, MotionInputError, MotionSettings, _limits, load_motion_settings
from .sweep import _EdgeValidator, _sweep_times
from .timing import _Segment, _blend_velocities, _estimated_duration, _ruckig_segment

log = logging.getLogger(__name__)


class Trajectory:
    """A jerk-limited joint trajectory: piecewise cubic in time, per joint.

    Built by :func:`time_parametrize`; evaluated by :meth:`sample` (any time [s]; before 0
    and after :attr:`duration` it holds the end states, at rest) and
    :meth:`sample_uniform`. :meth:`save` / :meth:`load` round-trip it exactly.

    Attributes:
        duration: [s].
        waypoints: ``(M, nq)`` [rad] the path it passes through, in order.
        waypoint_times: ``(M,)`` [s] when it passes through each waypoint.
        waypoint_velocities: ``(M,)`` × nq [rad/s] the velocity there (0 at both ends).
        velocity_limits, acceleration_limits, jerk_limits: ``(nq,)`` the limits it was
            timed with (the robot's, times the speed scales).
        joint_names: the robot's joint names.
    """

    def __init__(self, starts, coefficients, duration: float, waypoints, waypoint_times, waypoint_velocities,
                 velocity_limits, acceleration_limits, jerk_limits, joint_names=()):
        self._starts = tuple(np.asarray(s, float) for s in starts)  # per joint (P,) [s]
        self._coefficients = tuple(np.asarray(c, float) for c in coefficients)  # per joint (P, 4)
        self.duration = float(duration)
        self.waypoints = np.asarray(waypoints, float)
        self.waypoint_times = np.asarray(waypoint_times, float)
        self.waypoint_velocities = np.asarray(waypoint_velocities, float)
        self.velocity_limits = np.asarray(velocity_limits, float)
        self.acceleration_limits = np.asarray(acceleration_limits, float)
        self.jerk_limits = np.asarray(jerk_limits, float)
        self.joint_names = tuple(joint_names)
        self.nq = len(self._starts)
        for s, c in zip(self._starts, self._coefficients):
            if s.ndim != 1 or c.shape != (len(s), 4) or len(s) == 0 or s[0] != 0.0 or np.any(np.diff(s) < 0):
                raise MotionInputError("pieces", "trajectory pieces are malformed: per joint, start times must "
                                       "begin at 0 and increase, with one (p, v, a, j) row each")

    # ------------------------------------------------------------------ evaluation
    @property
    def q_start(self) -> np.ndarray:
        """Configuration at t = 0 [rad]."""
        return self.sample(0.0)[0]

    @property
    def q_end(self) -> np.ndarray:
        """Configuration at t = duration [rad]."""
        return self.sample(self.duration)[0]

    def sample(self, t):
        """``(q, qd, qdd)`` at time(s) ``t`` [s]: each ``(nq,)`` for a scalar ``t``, else
        ``(K, nq)`` for ``t`` of shape ``(K,)``. Times are clamped to [0, duration]."""
        scalar = np.ndim(t) == 0
        tt = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, self.duration)
        q = np.empty((len(tt), self.nq))
        qd = np.empty_like(q)
        qdd = np.empty_like(q)
        for i, (starts, coef) in enumerate(zip(self._starts, self._coefficients)):
            idx = np.searchsorted(starts, tt, side="right") - 1
            tau = tt - starts[idx]
            c = coef[idx]
            p, v, a, j = c[:, 0], c[:, 1], c[:, 2], c[:, 3]
            q[:, i] = p + tau * (v + tau * (a / 2.0 + tau * j / 6.0))
            qd[:, i] = v + tau * (a + tau * j / 2.0)
            qdd[:, i] = a + tau * j
        if scalar:
            return q[0], qd[0], qdd[0]
        return q, qd, qdd

    def jerk(self, t) -> np.ndarray:
        """Jerk [rad/s³] at time(s) ``t`` (piecewise constant; 0 outside [0, duration))."""
        scalar = np.ndim(t) == 0
        tt = np.atleast_1d(np.asarray(t, float))
        out = np.zeros((len(tt), self.nq))
        inside = (tt >= 0) & (tt < self.duration)
        for i, (starts, coef) in enumerate(zip(self._starts, self._coefficients)):
            idx = np.searchsorted(starts, tt[inside], side="right") - 1
            out[inside, i] = coef[idx, 3]
        return out[0] if scalar else out

    def sample_uniform(self, dt: float):
        """Samples every ``dt`` [s] from 0 until the first time ≥ :attr:`duration`.

        Returns ``(t (K,), q (K, nq), qd (K, nq), qdd (K, nq))`` with ``t[k] = k·dt``; the
        last sample is the end configuration at rest.
        """
        if not dt > 0:
            raise MotionInputError("dt", f"must be positive [s], got {dt}")
        k = int(math.ceil(self.duration / dt - 1e-9))
        t = np.arange(k + 1) * dt
        return (t, *self.sample(t))

    def peak_ratios(self) -> dict[str, float]:
        """Largest |velocity|, |acceleration| and |jerk| over the pieces, as fractions of the
        limits it was timed with (exact: extrema of the cubic pieces)."""
        ratios = {"velocity": 0.0, "acceleration": 0.0, "jerk": 0.0}
        for i, (starts, coef) in enumerate(zip(self._starts, self._coefficients)):
            ends = np.append(starts[1:], self.duration)
            dur = np.maximum(ends - starts, 0.0)
            v, a, j = coef[:, 1], coef[:, 2], coef[:, 3]
            a_end = a + j * dur
            v_end = v + a * dur + j * dur**2 / 2
            vpeak = np.maximum(np.abs(v), np.abs(v_end))
            with np.errstate(divide="ignore", invalid="ignore"):
                tstar = np.where(j != 0, -a / j, -1.0)
            inner = (tstar > 0) & (tstar < dur)
            v_in = v + a * tstar + j * tstar**2 / 2
            vpeak = np.where(inner, np.maximum(vpeak, np.abs(v_in)), vpeak)
            ratios["velocity"] = max(ratios["velocity"], float(vpeak.max()) / self.velocity_limits[i])
            apeak = np.maximum(np.abs(a), np.abs(a_end))
            ratios["acceleration"] = max(ratios["acceleration"], float(apeak.max()) / self.acceleration_limits[i])
            ratios["jerk"] = max(ratios["jerk"], float(np.abs(j).max()) / self.jerk_limits[i])
        return ratios

    # ------------------------------------------------------------------ storage
    def save(self, path: str | os.PathLike) -> Path:
        """Write the trajectory to ``path`` (``.npz``): the pieces themselves, so that
        :meth:`load` reproduces every sample exactly. Returns the path written."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
        joint = np.concatenate([np.full(len(s), i) for i, s in enumerate(self._starts)])
        np.savez(path,
                 format=np.array("arm-nbv trajectory 1"),
                 piece_joint=joint.astype(np.int64),
                 piece_start=np.concatenate(self._starts),
                 piece_coefficients=np.concatenate(self._coefficients),
                 duration=np.float64(self.duration),
                 waypoints=self.waypoints,
                 waypoint_times=self.waypoint_times,
                 waypoint_velocities=self.waypoint_velocities,
                 velocity_limits=self.velocity_limits,
                 acceleration_limits=self.acceleration_limits,
                 jerk_limits=self.jerk_limits,
                 joint_names=np.array(self.joint_names, dtype=str))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Trajectory":
        """Read a trajectory written by :meth:`save`.

        Raises:
            AssetError: the file is missing, not a trajectory, or truncated or garbled, in
                whatever way the zip or npy decoder meets it.
        """
        path = Path(path)

        def damaged(why: str) -> AssetError:
            return AssetError(str(path), f"not a readable trajectory file written by Trajectory.save ({why})")

        try:
            with np.load(path, allow_pickle=False) as data:
                if "format" not in data or str(data["format"]) != "arm-nbv trajectory 1":
                    raise damaged("no format tag")
                arrays = {key: data[key] for key in _TRAJECTORY_KEYS}  # decoded now, inside the try
        except AssetError:
            raise
        except (OSError, ValueError, KeyError, EOFError, TypeError, IndexError, NotImplementedError,
                zipfile.BadZipFile, zlib.error) as exc:
            raise damaged(f"{type(exc).__name__}: {exc}") from None
        try:
            joint = arrays["piece_joint"]
            nq = len(arrays["velocity_limits"])
            starts = [arrays["piece_start"][joint == i] for i in range(nq)]
            coefs = [arrays["piece_coefficients"][joint == i] for i in range(nq)]
            return cls(starts, coefs, float(arrays["duration"]), arrays["waypoints"], arrays["waypoint_times"],
                       arrays["waypoint_velocities"], arrays["velocity_limits"], arrays["acceleration_limits"],
                       arrays["jerk_limits"], tuple(str(n) for n in arrays["joint_names"]))
        except (ValueError, TypeError, IndexError) as exc:
            raise damaged(f"inconsistent arrays: {exc}") from None

    def __repr__(self) -> str:
        return f"Trajectory({self.duration:.3f} s, {len(self.waypoints)} waypoints, nq={self.nq})"


_TRAJECTORY_KEYS = ("piece_joint", "piece_start", "piece_coefficients", "duration", "waypoints", "waypoint_times",
                    "waypoint_velocities", "velocity_limits", "acceleration_limits", "jerk_limits", "joint_names")
"""The arrays :meth:`Trajectory.save` writes beside its format tag."""


def _as_path(path, robot) -> np.ndarray:
    if isinstance(path, PlanResult):
        if not path.ok:
            raise MotionInputError("path", f"cannot time a failed plan ({path.status.value}: {path.message})")
        path = path.path
    try:
        w = np.asarray(path, float)
    except (TypeError, ValueError):
        raise MotionInputError("path", f"a path must be an (M, {robot.nq}) array of waypoints [rad]") from None
    if w.ndim != 2 or w.shape[1] != robot.nq or len(w) < 1:
        raise MotionInputError("path", f"a path must be an (M, {robot.nq}) array of waypoints [rad], got shape "
                               f"{w.shape}")
    if not np.all(np.isfinite(w)):
        raise MotionInputError("path", "a path must be finite")
    keep = [0] + [k for k in range(1, len(w)) if np.max(np.abs(w[k] - w[k - 1])) > 1e-12]
    if keep[-1] != len(w) - 1:  # the last waypoint (the goal) is kept exactly
        keep[-1] = len(w) - 1
    return w[keep]


def _assemble(w, v, segments, limits, joint_names) -> Trajectory:
    nq = w.shape[1]
    offsets = np.concatenate([[0.0], np.cumsum([s.duration for s in segments])])
    starts, coefs = [], []
    for i in range(nq):
        rows = [np.column_stack([seg.pieces[i][:, 0] + off, seg.pieces[i][:, 1:]])
                for seg, off in zip(segments, offsets)]
        rows.append(np.array([[offsets[-1], w[-1, i], 0.0, 0.0, 0.0]]))  # hold the goal exactly
        table = np.concatenate(rows)
        starts.append(table[:, 0])
        coefs.append(table[:, 1:])
    return Trajectory(starts, coefs, offsets[-1], w, offsets, v, *limits, joint_names=joint_names)


def straight_durations(q_start, q_goals, robot, settings: MotionSettings | None = None) -> np.ndarray:
    """``(M,)`` [s] of the straight, rest-to-rest joint-space move from ``q_start (nq,)`` to
    each of ``q_goals (M, nq)`` as :func:`time_parametrize` would time it: the shortest a
    move there can take (a path around an obstacle is longer)."""
    settings = settings or load_motion_settings()
    limits = _limits(robot, settings)
    q0 = np.asarray(q_start, float)
    return np.array([_estimated_duration(np.stack([q0, np.asarray(q, float)]), limits, blend=False)
                     for q in np.atleast_2d(q_goals)])


def time_parametrize(path, robot, settings: MotionSettings | None = None, obstacles=()) -> Trajectory:
    """Time ``path`` (a :class:`PlanResult` or an ``(M, nq)`` array [rad]) with Ruckig.

    Velocity, acceleration and jerk stay within the robot's limits times the speed scales
    of ``settings``; the trajectory starts and ends at rest, passes through every waypoint
    (blending through interior ones, see :mod:`arm_nbv.motion.timing` and this module's docstring), and every blended segment
    is re-checked densely against ``obstacles`` and the position limits before the
    trajectory is returned (a colliding blend falls back to stopping at its waypoints).
    """
    settings = settings or load_motion_settings()
    w = _as_path(path, robot)
    limits = _limits(robot, settings)
    vmax, amax, jmax = limits
    nq = robot.nq
    if len(w) == 1:
        w = np.stack([w[0], w[0]])
        hold = tuple(np.array([[0.0, w[0, i], 0.0, 0.0, 0.0]]) for i in range(nq))
        return _assemble(w, np.zeros_like(w), [_Segment(0.0, hold, True)], limits, robot.joint_names)

    v_full = _blend_velocities(w, vmax, amax, jmax) if settings.blend else np.zeros_like(w)
    level = np.zeros(len(w), int)
    v = v_full.copy()
    segments: list[_Segment | None] = [None] * (len(w) - 1)
    dirty = set(range(len(w) - 1))
    edge = None
    n_seg = len(w) - 1
    for _ in range(len(w) * (settings.blend_attempts + 2) + 2):
        recomputed = set()
        while dirty:
            k = min(dirty)
            dirty.discard(k)
            seg = _ruckig_segment(w[k], v[k], w[k + 1], v[k + 1], vmax, amax, jmax)
            if seg is None:
                if not np.any(v[k]) and not np.any(v[k + 1]):
                    raise MotionInputError("path", f"Ruckig found no rest-to-rest motion from waypoint {k} to "
                                           f"{k + 1} (limits {list(vmax)}, {list(amax)}, {list(jmax)})")
                for end in (k, k + 1):  # Ruckig refused the blend: stop there
                    if np.any(v[end]):
                        v[end] = 0.0
                        level[end] = settings.blend_attempts + 1
                        dirty |= {i for i in (end - 1, end) if 0 <= i < n_seg}
                continue
            segments[k] = seg
            recomputed.add(k)
        trajectory = _assemble(w, v, segments, limits, robot.joint_names)
        bent = [k for k in sorted(recomputed) if not (segments[k].straight and _is_straight(trajectory, k))]
        if not bent:
            return trajectory
        if edge is None:
            edge = _EdgeValidator(robot, obstacles, settings.collision_resolution)
        for k in bent:
            t_a, t_b = trajectory.waypoint_times[k], trajectory.waypoint_times[k + 1]
            failure = _first_invalid_sample(trajectory, edge, t_a, t_b, amax)
            if failure is None:
                continue
            log.debug("blend of segment %d: %s at t=%.3f s; slowing it", k, failure[1], failure[0])
            for end in (k, k + 1):
                if 0 < end < n_seg and np.any(v[end]):
                    level[end] += 1
                    v[end] = 0.0 if level[end] > settings.blend_attempts else v_full[end] * 0.5 ** level[end]
                    dirty |= {end - 1, end}
        if not dirty:
            return trajectory
    # Unreachable by the counting above (each round lowers a level); stop everywhere to be safe.
    zero = np.zeros_like(w)
    segments = [_ruckig_segment(w[k], zero[k], w[k + 1], zero[k + 1], vmax, amax, jmax) for k in range(n_seg)]
    return _assemble(w, zero, segments, limits, robot.joint_names)


def _is_straight(trajectory: Trajectory, k: int, samples: int = 33) -> bool:
    """Whether segment ``k`` stays on the straight line between its waypoints."""
    w0, w1 = trajectory.waypoints[k], trajectory.waypoints[k + 1]
    t = np.linspace(trajectory.waypoint_times[k], trajectory.waypoint_times[k + 1], samples)
    q = trajectory.sample(t)[0]
    d = w1 - w0
    lam = (q - w0) @ d / (d @ d)
    off = q - w0 - np.outer(lam, d)
    return bool(np.all(lam > -1e-9) and np.all(lam < 1 + 1e-9) and np.max(np.abs(off)) < 1e-9)


def _first_invalid_sample(trajectory: Trajectory, edge: _EdgeValidator, t_a: float, t_b: float,
                          amax: np.ndarray, dt: float = SIM_DT):
    """``(time, reason)`` of the first sample in [t_a, t_b] out of limits or colliding, or None."""
    times = _sweep_times(trajectory, t_a, t_b, dt, amax, edge.radii, edge.resolution)
    q = trajectory.sample(times)[0]
    out = np.any(q < edge.lower, axis=1) | np.any(q > edge.upper, axis=1)
    if np.any(out):
        first_out = int(np.argmax(out))
    else:
        first_out = len(times)
    hit = edge.first_collision_among(q[:first_out])
    if hit is not None:
        return times[hit], "collision"
    if first_out < len(times):
        return times[first_out], "position"
    return None
