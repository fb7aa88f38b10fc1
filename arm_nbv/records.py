"""A run's record: one line of ``steps.jsonl`` as frozen dataclasses.

Every finished step of ``arm-nbv run`` is one :class:`StepRecord`. It is written as one
JSON object (:meth:`arm_nbv.recorder.RunRecorder.append_step`: the keys in the order of
the fields, through :func:`arm_nbv.config.to_dict`) and read back strictly through
:func:`arm_nbv.config.from_dict` (:func:`read_step`): an unknown key, a missing one or a
value of the wrong type is a :class:`StepRecordError` that names the file, the line and
the dotted key.

A few keys are on a line only sometimes; their fields say when, and :data:`OMIT
<arm_nbv.config.OMIT>` in their metadata leaves them out. A float that is not finite is
written as ``null``: the fields where that can happen are ``float | None``. Poses are
camera-to-world 4×4 with OpenCV axes [m], joint values in radians, times in seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from . import config as config_io
from .errors import ConfigError, RunDirectoryError

__all__ = ["Candidate", "Choice", "Execution", "Motion", "MotionAttempt", "StepRecord", "StepRecordError",
           "Timings", "TrajectoryCheck", "matrix", "vector", "finite_or_none", "read_step"]

Row = tuple[float, float, float, float]
Matrix4 = tuple[Row, Row, Row, Row]
"""A 4×4 pose, row by row."""
Point = tuple[float, float, float]
Vector = tuple[float, ...]


def _omit_when_none(name: str):
    return {config_io.OMIT: lambda record: getattr(record, name) is None}


def _only_reachable(record: "Candidate") -> bool:
    return not record.reachable


ONLY_REACHABLE = {config_io.OMIT: _only_reachable}


def matrix(a) -> Matrix4:
    """A 4×4 array (or nested sequence) as the rows of a record."""
    return tuple(tuple(row) for row in np.asarray(a, float).reshape(4, 4).tolist())


def vector(a) -> Vector:
    """A 1-D array (or sequence) as a record's tuple of floats."""
    return tuple(np.asarray(a, float).reshape(-1).tolist())


def finite_or_none(x) -> float | None:
    """``x`` as a float, None where it is missing or not finite (as the line holds it)."""
    return None if x is None or not math.isfinite(x) else float(x)


def _check_finite(name: str, values) -> None:
    if not all(math.isfinite(v) for v in values):
        raise ValueError(f"{name} holds a value that is not finite")


@dataclass(frozen=True)
class Candidate:
    """One sampled candidate view and the reach filter's verdict on it."""

    index: int
    """Its index among the step's samples (over every batch sampled)."""
    reason: str
    """The verdict, a :class:`arm_nbv.reach.Reason` name: ``REACHABLE``, ``NO_IK``, ..."""
    camera_to_world: Matrix4
    """The pose the filter solved for when reachable, else the target pose."""
    q: Vector | None = field(default=None, metadata=ONLY_REACHABLE)
    """Joints [rad] reaching it; on the line of a reachable candidate only."""
    roll: float | None = field(default=None, metadata=ONLY_REACHABLE)
    """Roll [rad] about the optical axis the filter chose; reachable only."""
    score: float | None = field(default=None, metadata=ONLY_REACHABLE)
    """The planner's score; reachable only, and null when it was beyond the candidates scored."""
    arm_hidden: float | None = field(default=None, metadata=_omit_when_none("arm_hidden"))
    """Of the object's pixels, the share the arm would hide (only where the arm's share was computed)."""
    arm_in_image: float | None = field(default=None, metadata=_omit_when_none("arm_in_image"))
    """Of the image, the share the arm would cover (with ``arm_hidden``)."""

    @property
    def reachable(self) -> bool:
        return self.reason == "REACHABLE"

    def __post_init__(self):
        if self.reachable and (self.q is None or self.roll is None):
            raise ValueError("a REACHABLE candidate needs its q and roll")


@dataclass(frozen=True)
class Choice:
    """The candidate the step went to."""

    candidate: int
    """Its :attr:`Candidate.index`."""
    rank: int
    """Its place in the ranking (0: the best); later ones when better ones had no path."""
    score: float | None
    """The planner's score of it."""
    utility: float | None
    """The mean uncertainty predicted there before the capture (the score, for the
    uncertainty planner); null when nothing was predicted."""
    utility_without_arm: float | None
    """The same mean over the pixels the arm does not cover in the capture."""
    camera_to_world: Matrix4
    q: Vector
    roll: float


@dataclass(frozen=True)
class TrajectoryCheck:
    """:func:`arm_nbv.motion.check` of a timed trajectory before it was executed."""

    ok: bool
    summary: str
    failures: tuple[str, ...]
    """The first ten failures, described."""


@dataclass(frozen=True)
class Execution:
    """:meth:`arm_nbv.sim.World.execute`'s :class:`~arm_nbv.sim.world.ExecutionResult`, in short."""

    ok: bool
    status: str
    """An :class:`~arm_nbv.sim.world.ExecutionStatus` name: ``SUCCESS``, ``CONTACT``, ``GOAL_MISSED``, ``LEFT_TUBE``."""
    tracking_error: float
    """[rad]."""
    tracking_error_m: float
    object_distance: float | None
    """[m] physics mode; null in kinematic mode (not measured) or beyond the probe."""
    goal_error: float
    simulated_time: float
    wall_time: float
    mode: str
    message: str
    contacts: tuple[str, ...]
    """The first ten contacts, described."""
    n_contacts: int


@dataclass(frozen=True)
class MotionAttempt:
    """One try to move to a ranked candidate: its plan, and if planned its check, and if
    checked its execution."""

    candidate: int
    rank: int
    status: str
    """The :class:`arm_nbv.motion.PlanStatus` name: ``SUCCESS``, ``NO_PATH``, ..."""
    plan_s: float
    simplify_s: float
    message: str
    waypoints: int
    duration_s: float | None = field(default=None, metadata=_omit_when_none("duration_s"))
    """Of the timed trajectory; only when a path was found."""
    check: TrajectoryCheck | None = field(default=None, metadata=_omit_when_none("check"))
    """Only when a path was found."""
    execution: Execution | None = field(default=None, metadata=_omit_when_none("execution"))
    """Only when the trajectory passed its check."""

    @property
    def failure(self) -> str:
        """Why the attempt did not end at its candidate, in a few words ('' when it did)."""
        head = f"candidate {self.candidate}"
        if self.status != "SUCCESS":
            return f"{head}: planning {self.status}"
        if self.check is not None and not self.check.ok:
            return f"{head}: trajectory check failed ({self.check.summary or ', '.join(self.check.failures[:2])})"
        if self.execution is not None and not self.execution.ok:
            ex = self.execution
            return f"{head}: execution failed ({ex.message or ex.status or f'{ex.n_contacts} contacts'})"
        return "" if self.execution is not None else f"{head}: not executed"


@dataclass(frozen=True)
class Motion:
    attempts: tuple[MotionAttempt, ...]
    """In the order tried; the last one is the motion executed."""
    duration_s: float
    """Of the executed trajectory."""


@dataclass(frozen=True)
class Timings:
    """Time [s] of each stage of the step (:data:`arm_nbv.mission.STAGES`)."""

    sample_s: float
    reach_s: float
    score_s: float
    motion_s: float
    execute_s: float
    capture_s: float
    map_s: float
    frames_s: float
    record_s: float
    plan_step_s: float
    """sample + reach + score + motion."""

    def stage(self, name: str) -> float:
        """The time of stage ``name`` (``reach``, ``plan_step``, ...)."""
        return getattr(self, f"{name}_s")


@dataclass(frozen=True, kw_only=True)
class StepRecord:
    """One finished step: a line of ``steps.jsonl``, its keys in this order."""

    step: int
    kind: Literal["initial", "planned"]
    """A random reachable view of the first ``initial_views``, or a planned one."""
    planner: str
    """The strategy that ranked the candidates (``random`` for the initial views)."""
    n_sampled: int
    n_reachable: int
    reasons: dict[str, int]
    """How many candidates got each verdict."""
    candidates: tuple[Candidate, ...]
    score_name: str
    """What the scores are (``utility`` for the uncertainty planner)."""
    ranking: tuple[int, ...]
    """Candidate indices, best first."""
    choice: Choice
    motion: Motion
    q_start: Vector
    q_final: Vector
    camera_to_world: Matrix4
    """The captured camera pose."""
    pose_error_m: float
    """Of the captured camera from the chosen view [m] ..."""
    pose_error_rad: float
    """... and [rad]."""
    reached: bool
    """Within the mission's tolerances of the chosen view."""
    arm_fraction: float
    """Of the captured image, the share the arm covers."""
    camera_path: tuple[Point, ...]
    """The camera's positions along the executed motion."""
    image: str
    """Files of the step, relative to the run directory."""
    depth: str
    mask: str
    trajectory: str
    uncertainty: str | None = field(default=None, metadata=_omit_when_none("uncertainty"))
    """The uncertainty predicted at the view before its capture, when it was saved."""
    third_person: str | None = field(default=None, metadata=_omit_when_none("third_person"))
    motion_frames: tuple[str, ...] | None = field(default=None, metadata=_omit_when_none("motion_frames"))
    """Frames along the motion, when there are any."""
    timings: Timings

    def __post_init__(self):
        if self.step < 0:
            raise ValueError(f"step must be >= 0, got {self.step}")
        for name in ("camera_to_world", "q_final"):
            v = getattr(self, name)
            _check_finite(name, [x for row in v for x in row] if name == "camera_to_world" else v)


class StepRecordError(RunDirectoryError):
    """A line of ``steps.jsonl`` is not a step record of ``arm-nbv run``.

    Attributes:
        line: Its number (from 1).
        key: The dotted key at fault, or None for the whole line.
    """

    def __init__(self, path, line: int, key: str | None, message: str):
        self.line = line
        self.key = key
        where = f"line {line}" + (f", key '{key}'" if key else "")
        super().__init__(path, f"{where}: {message} (not a step record of arm-nbv run: damaged, or written by "
                         "something else)")


def read_step(obj: Any, path: str | Path, line: int) -> StepRecord:
    """The :class:`StepRecord` of line ``line`` (from 1) of ``path``, parsed as JSON into ``obj``.

    Raises:
        StepRecordError: ``obj`` is not a mapping, or has an unknown key, misses a key, or
            holds a value of the wrong type.
    """
    if not isinstance(obj, dict):
        raise StepRecordError(path, line, None, f"a JSON {type(obj).__name__}, not an object")
    try:
        return config_io.from_dict(StepRecord, obj, source=str(path))
    except ConfigError as exc:
        raise StepRecordError(path, line, exc.key, exc.message) from None
