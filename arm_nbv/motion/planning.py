"""Joint-space paths: the straight line first, then OMPL, then shortcutting."""

from __future__ import annotations

import enum
import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..validation import check_q, limit_violation
from .settings import PLANNERS, MotionInputError, MotionSettings, _limits, load_motion_settings
from .sweep import _EdgeValidator
from .timing import _estimated_duration

log = logging.getLogger(__name__)


class PlanStatus(enum.Enum):
    """Outcome of :func:`plan`."""

    SUCCESS = "success"
    """A collision-free path from start to goal."""
    START_INVALID = "start_invalid"
    """The start is outside the position limits or in collision."""
    GOAL_INVALID = "goal_invalid"
    """The goal is outside the position limits or in collision."""
    NO_PATH = "no_path"
    """The planner found no exact solution within the time limit."""


@dataclass(frozen=True, eq=False)
class PlanResult:
    """A joint-space path, or why there is none."""

    status: PlanStatus
    """What happened; branch on it (or on :attr:`ok`)."""
    path: np.ndarray
    """``(M, nq)`` [rad] waypoints, ``path[0] == q_start`` and ``path[-1] == q_goal`` exactly,
    consecutive waypoints joined by checked straight segments; ``(0, nq)`` on failure."""
    plan_s: float
    """Time [s] spent finding a path (the direct-line check included)."""
    simplify_s: float
    """Time [s] spent shortcutting it."""
    message: str = ""
    """One line for a person: what collided, which planner ran, how many waypoints."""
    planner: str = ""
    """``direct`` when the straight line was free, else the OMPL planner's name."""
    collision_checks: int = 0
    """States collision-checked in all."""

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.SUCCESS


class _OmplMotionValidator:
    """Factory of an OMPL ``MotionValidator`` subclass bound to an :class:`_EdgeValidator`."""

    _cls = None

    @classmethod
    def make(cls, si, edge: _EdgeValidator, nq: int):
        if cls._cls is None:
            from ompl import base as ob

            class MotionValidator(ob.MotionValidator):
                def __init__(self, si, edge, nq):
                    super().__init__(si)
                    self._edge = edge
                    self._nq = nq

                def checkMotion(self, s1, s2, *_):  # noqa: N802 (OMPL's name)
                    n = self._nq
                    return self._edge.segment_free(np.array([s1[i] for i in range(n)]),
                                                   np.array([s2[i] for i in range(n)]))

            cls._cls = MotionValidator
        return cls._cls(si, edge, nq)


def _seed_ompl(seed: int) -> None:
    """Re-seed OMPL's seed generator: every RNG created afterwards (samplers, planner,
    simplifier) is then a deterministic function of ``seed``. OMPL logs an error when this
    happens after its first RNG was made; that message is expected here and silenced."""
    from ompl import util as ou

    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed))
    finally:
        ou.setLogLevel(level)


def _ompl():
    """OMPL's base and geometric modules, its console output limited to warnings (its
    progress messages go to this module's debug log instead of stdout)."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    if not log.isEnabledFor(logging.DEBUG) and int(ou.getLogLevel().value) < int(ou.LOG_WARN.value):
        ou.setLogLevel(ou.LOG_WARN)
    return ob, og


def _make_planner(og, si, settings: MotionSettings):
    name = settings.planner
    if name == "rrt_connect":
        planner = og.RRTConnect(si)
    elif name == "rrt":
        planner = og.RRT(si)
    elif name == "rrt_star":
        planner = og.RRTstar(si)
    elif name == "bit_star":
        planner = og.BITstar(si)
    elif name == "prm":
        planner = og.PRM(si)
    else:  # MotionSettings' Literal type refuses other names when loading from YAML
        raise ConfigError(settings.source or "<motion settings>", "planner",
                          f"unknown planner '{name}'; known: {', '.join(PLANNERS)}")
    if settings.range > 0 and hasattr(planner, "setRange"):
        planner.setRange(settings.range)
    return planner


def plan(robot, q_start, q_goal, obstacles=(), settings: MotionSettings | None = None,
         rng: np.random.Generator | None = None) -> PlanResult:
    """A collision-free joint-space path from ``q_start`` to ``q_goal`` [rad].

    The robot's self- and environment collision checks (``obstacles``: a tuple of
    :class:`~arm_nbv.geometry.Box` / :class:`~arm_nbv.geometry.Mesh`) decide validity; the
    position limits bound the space. Order: the start and goal are checked (typed failures
    :attr:`PlanStatus.START_INVALID` / :attr:`PlanStatus.GOAL_INVALID`), then the straight
    line (``settings.try_direct``), then the OMPL planner within ``settings.time_limit``
    (:attr:`PlanStatus.NO_PATH` if it finds no exact solution), then shortcutting.

    Args:
        rng: Seeds OMPL's random choices (one draw, only when OMPL runs);
            ``np.random.default_rng(settings.seed)`` when None. With ``rrt_connect`` and
            ``rrt``, which stop at their first solution, a seed gives the same path on any
            machine; the anytime planners (``rrt_star``, ``bit_star``, ``prm``) return what
            they reached when the time limit ran out.
    """
    settings = settings or load_motion_settings()
    q_start = check_q("q_start", q_start, robot, MotionInputError)
    q_goal = check_q("q_goal", q_goal, robot, MotionInputError)
    rng = rng if rng is not None else np.random.default_rng(settings.seed)
    empty = np.zeros((0, robot.nq))
    t0 = time.perf_counter()
    edge = _EdgeValidator(robot, obstacles, settings.collision_resolution)

    for status, name, q in ((PlanStatus.START_INVALID, "start", q_start), (PlanStatus.GOAL_INVALID, "goal", q_goal)):
        why = limit_violation(robot, q)
        if not why and not edge.state_free(q):
            hit = edge.report(q)
            pair = " and ".join(hit.pair) if hit.pair else "two bodies"
            why = f"{hit.kind} collision: {pair} touch"
        if why:
            return PlanResult(status, empty, time.perf_counter() - t0, 0.0, f"{name} is invalid: {why}",
                              "", edge.n_checks)

    if np.array_equal(q_start, q_goal):
        return PlanResult(PlanStatus.SUCCESS, np.stack([q_start, q_goal]), time.perf_counter() - t0, 0.0,
                          "start equals goal", "direct", edge.n_checks)
    if settings.try_direct:
        hit_at = edge.first_collision(q_start, q_goal)
        if hit_at is None:
            return PlanResult(PlanStatus.SUCCESS, np.stack([q_start, q_goal]), time.perf_counter() - t0, 0.0,
                              "the straight joint-space line is free", "direct", edge.n_checks)
        log.debug("straight line collides at %.0f%% of the way; planning with %s", 100 * hit_at, settings.planner)

    ob, og = _ompl()
    n = robot.nq
    _seed_ompl(int(rng.integers(1, 2**31 - 1)))
    space = ob.RealVectorStateSpace(n)
    bounds = ob.RealVectorBounds(n)
    for i in range(n):
        bounds.setLow(i, float(robot.lower[i]))
        bounds.setHigh(i, float(robot.upper[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)
    is_free = edge.state_free
    si.setStateValidityChecker(lambda s: is_free(np.array([s[i] for i in range(n)])))
    validator = _OmplMotionValidator.make(si, edge, n)
    si.setMotionValidator(validator)
    si.setup()
    start, goal = si.allocState(), si.allocState()
    for i in range(n):
        start[i] = float(q_start[i])
        goal[i] = float(q_goal[i])
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(start, goal)
    planner = _make_planner(og, si, settings)
    planner.setProblemDefinition(pdef)
    planner.setup()
    planner.solve(float(settings.time_limit))
    plan_s = time.perf_counter() - t0
    if not pdef.hasExactSolution():
        return PlanResult(PlanStatus.NO_PATH, empty, plan_s, 0.0,
                          f"{settings.planner} found no collision-free path in {settings.time_limit:g} s",
                          settings.planner, edge.n_checks)
    path = pdef.getSolutionPath()
    n_raw = path.getStateCount()

    t1 = time.perf_counter()
    waypoints = _simplify(og, si, path, edge, n, settings.shortcut_rounds, settings.shortcut_checks,
                          _limits(robot, settings), settings.blend)
    waypoints[0], waypoints[-1] = q_start, q_goal
    simplify_s = time.perf_counter() - t1
    return PlanResult(PlanStatus.SUCCESS, waypoints, plan_s, simplify_s,
                      f"{settings.planner}: {n_raw} states, {len(waypoints)} after shortcutting",
                      settings.planner, edge.n_checks)


def _path_array(path, n: int) -> np.ndarray:
    return np.array([[path.getState(k)[i] for i in range(n)] for k in range(path.getStateCount())])


def _greedy_shortcut(q: np.ndarray, edge: _EdgeValidator) -> np.ndarray:
    """From each kept waypoint, jump to the farthest later one the straight line reaches."""
    keep = [0]
    i = 0
    while i < len(q) - 1:
        j = len(q) - 1
        while j > i + 1 and not edge.segment_free(q[i], q[j]):
            j -= 1
        keep.append(j)
        i = j
    return q[keep]


def _to_ompl_path(og, si, q: np.ndarray, n: int):
    path = og.PathGeometric(si)
    for row in q:
        s = si.allocState()
        for i in range(n):
            s[i] = float(row[i])
        path.append(s)
    return path


def _simplify(og, si, path, edge: _EdgeValidator, n: int, rounds: int, checks: int, limits,
              blend: bool) -> np.ndarray:
    """Shortcut ``path`` into few waypoints.

    Greedy vertex shortcuts first (deterministic; removes most waypoints of an RRT path),
    then OMPL's rope shortcutting (deterministic: pulls the path taut through segment
    interiors) and ``rounds`` rounds of its partial shortcuts (seeded), then vertex
    shortcuts again, all within ``checks`` collision checks. The shortcut path is kept if it is faster to traverse, blending or
    stopping at the waypoints as :func:`~arm_nbv.motion.time_parametrize` will (Ruckig): the measure that
    matters here, rather than joint-space length.
    """
    q = _greedy_shortcut(_path_array(path, n), edge)
    if len(q) > 2:
        edge.budget = edge.n_checks + checks
        candidate = _to_ompl_path(og, si, q, n)
        simplifier = og.PathSimplifier(si)
        simplifier.ropeShortcutPath(candidate)
        for _ in range(rounds):
            simplifier.partialShortcutPath(candidate, 4, 4)
        shorter = _greedy_shortcut(_path_array(candidate, n), edge)
        edge.budget = math.inf
        if _estimated_duration(shorter, limits, blend) < _estimated_duration(q, limits, blend):
            q = shorter
    keep = [0] + [k for k in range(1, len(q)) if np.any(q[k] != q[k - 1])]
    return np.array(q[keep], float)
