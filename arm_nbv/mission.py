"""The next-best-view loop of docs/architecture.md (``arm-nbv run``), recorded step by step.

::

    init: ``initial_views`` random reachable views on the whole hemisphere, captured
    repeat until budget:
      candidates = views.sample_local(current view, K, ≤ max_angle)      (more while < K reachable)
      reachable  = reach.filter(robot, candidates, q_now, obstacles)
      ranking    = planner.select(reachable, collection)                  (the uncertainty network)
      for the best-ranked candidates in turn:                             (next one if no path)
          path = motion.plan(q_now, q_goal); trajectory = motion.time_parametrize(path)
          motion.check(trajectory) → sim.execute(trajectory) → sim.capture()
      recorder.append_step(...)                                           (on disk at once)

A step is one view. Every random choice of step ``k`` draws from generators seeded by
``(seed, k)``: the same seed gives the same views, and a resumed run (``--resume DIR``),
which reloads the finished steps' images (from their PNGs, exactly what the run itself
conditions on) and the last configuration, continues as the uninterrupted run would.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import os
import platform
import time
from collections import Counter
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Literal, NamedTuple

import numpy as np

from . import __version__, motion, reach, views
from . import config as config_io
from .arm_occlusion import ArmOcclusion, drop_occluded
from .errors import ArmNbvError, ConfigError, RunDirectoryError
from .export import transforms_json
from .geometry import angle_between_rotations
from .motion import load_motion_settings
from .planners import (Collection, PlannerConfig, RandomPlanner, Ranking, load_planner_config, make_planner, per_second,
                       planner_needs, reachable_probe_poses, strategy_needs)
from .plots import write_gif, write_summary
from .recorder import RunRecorder, quantize, read_arm_pixels, read_image
from .records import (Candidate, Choice, Execution, Motion, MotionAttempt, StepRecord, Timings, TrajectoryCheck,
                      finite_or_none, matrix, vector)
from .robot import Robot
from .scene import load_camera_config, load_scene, recorded_camera
from .scorer import UtilityRenderer
from .validation import check_checkpoint_file
from .sim import ExecutionStatus, World, import_pybullet_quietly  # import_pybullet_quietly: re-exported
from .sim.world import load_execution_settings

if TYPE_CHECKING:
    from .motion import Trajectory
    from .sim import ExecutionResult

log = logging.getLogger(__name__)

__all__ = ["MissionConfig", "MissionError", "Mission", "MissionSummary", "StepOutcome", "STAGES", "import_pybullet_quietly",
           "timer"]

STAGES = ("sample", "reach", "score", "motion", "execute", "capture", "map", "frames", "record")
"""Timed stages of a step; ``plan_step`` = sample + reach + score + motion."""
PLAN_STAGES = ("sample", "reach", "score", "motion")


class MissionError(ArmNbvError):
    """A step could not take a view (nothing reachable, no path to any ranked candidate).

    Attributes:
        step: The step that failed.
        run_dir: The run directory, which keeps every finished step.
    """

    def __init__(self, step: int, run_dir: str, message: str):
        self.step = step
        self.run_dir = run_dir
        super().__init__(f"step {step}: {message} (finished steps are kept in {run_dir}; "
                         f"'arm-nbv run --resume {run_dir}' retries from here)")


@dataclass(frozen=True)
class MissionConfig:
    """Everything that decides what a mission does (saved as ``config.yaml``'s ``mission``)."""

    robot: str = "ur5"
    """Robot preset name (``robots/``) or YAML path."""
    object: str = "car"
    """Object or scene name (``sim/objects/``), ``random:NNN``, or a mesh/URDF path."""
    object_up: Literal["z", "y", "x"] | None = None
    """The object file's up axis, as the scene's ``ObjectSpec.up``; null keeps the scene's
    (z; y for glTF)."""
    object_size: float | None = None
    """Bounding-sphere diameter [m] the object is scaled to; null keeps the scene's."""
    planner: PlannerConfig = field(default_factory=lambda: load_planner_config("uncertainty"))
    """The NBV planner preset, with any overrides applied."""
    seed: int = 0
    """Seeds every random choice of the mission."""
    motion: str = "motion"
    """Motion settings preset (``planners/motion.yaml``) or YAML path."""
    camera: str = "camera"
    """Wrist camera: ``camera`` (``sim/camera.yaml``) or a YAML path of its keys (width,
    height [px], fov_deg vertical, near, far [m], noise_std)."""
    execution: Literal["kinematic", "physics"] = "kinematic"
    """How PyBullet executes trajectories: set joint states, or position-controlled physics."""
    model: str | None = None
    """Checkpoint of the uncertainty renderer; null is the shipped model."""
    noise_std: float | None = None
    """RGB noise of the wrist camera on the 0–1 scale, e.g. 0.0078 (2/255, the paper's
    simulator); null keeps ``sim/camera.yaml``'s."""
    position_tolerance: float = 0.005
    """A chosen view counts as reached when the captured camera is within this [m] ..."""
    orientation_tolerance: float = 0.02
    """... and this [rad] of the pose the reach filter solved for."""
    third_person: bool = True
    """Save a third-person frame per step (for ``mission.gif``)."""
    motion_frames: int = 8
    """Extra ``mission.gif`` frames per step along the executed motion (wrist and third-person
    views rendered at trajectory samples after the step's capture); 0 for none."""
    gif: bool = True
    """Write ``mission.gif`` at the end."""
    summary: bool = True
    """Write ``summary.png`` at the end."""

    def __post_init__(self):
        if isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed}")
        if self.noise_std is not None and not self.noise_std >= 0:
            raise ValueError(f"noise_std must be >= 0 (0-1 scale), got {self.noise_std}")
        if not (self.position_tolerance > 0 and self.orientation_tolerance > 0):
            raise ValueError("position_tolerance and orientation_tolerance must be positive")


@dataclass(frozen=True)
class StepOutcome:
    """What one step did (the full record is its line in ``steps.jsonl``)."""

    step: int
    kind: str
    utility: float
    """Planner score of the chosen view (utility for ``uncertainty``; NaN when not scored)."""
    n_reachable: int
    reached: bool
    timings: dict
    """Stage times [s] (:class:`~arm_nbv.records.Timings` as a mapping: ``reach_s``, ...)."""


@dataclass(frozen=True)
class MissionSummary:
    """A finished run: where it is and how long its stages took."""

    run_dir: Path
    steps: list[StepRecord]
    wall_s: float
    """Wall-clock time [s] of this call: the new steps and the pictures at the end."""
    new_steps: int = -1
    """Steps taken by this call (the others were on disk before a resume); -1: all of them."""

    @property
    def views(self) -> int:
        return len(self.steps)

    def stage_medians(self) -> dict[str, float]:
        out = {}
        planned = [s for s in self.steps if s.kind == "planned"] or self.steps
        for st in STAGES + ("plan_step",):
            vals = [s.timings.stage(st) for s in planned]
            out[st] = float(np.median(vals)) if vals else float("nan")
        return out

    def stage_totals(self) -> dict[str, float]:
        return {st: float(sum(s.timings.stage(st) for s in self.steps)) for st in STAGES}

    @property
    def reached_fraction(self) -> float:
        return float(np.mean([s.reached for s in self.steps])) if self.steps else float("nan")


def planning_obstacles(obstacles, execution: str, tracking_margin: float) -> tuple:
    """The obstacles the mission plans and checks against.

    Kinematic execution follows the checked trajectory exactly. Physics execution lets
    the arm stray up to ``tracking_margin`` [m] from it (position control; execution
    stops beyond, see ``sim.ExecutionSettings``), so the object's parts are kept
    ``clearance + tracking_margin`` away: the simulated arm then never comes closer to the
    object than its clearance."""
    obstacles = tuple(obstacles)
    if execution != "physics" or tracking_margin <= 0:
        return obstacles
    return tuple(dataclasses.replace(ob, clearance=ob.clearance + tracking_margin) if ob.name.startswith("object:")
                 else ob for ob in obstacles)


@contextmanager
def timer(times: dict[str, float], stage: str):
    """Add the wall time [s] of the ``with`` block to ``times[stage]``."""
    t = time.perf_counter()
    try:
        yield
    finally:
        times[stage] += time.perf_counter() - t


class _Moved(NamedTuple):
    """Where :meth:`Mission._attempt_motion` got to."""

    attempts: list[MotionAttempt]
    """Every attempt, the last one the motion executed."""
    rank: int
    """The rank of the candidate reached ..."""
    pos: int
    """... and its position among the reachable ones."""
    trajectory: Trajectory
    execution: ExecutionResult


def _timings(times: dict[str, float]) -> Timings:
    """The record of a step's stage times (``times``: seconds by stage name)."""
    return Timings(**{f"{s}_s": times[s] for s in STAGES}, plan_step_s=sum(times[s] for s in PLAN_STAGES))


def _execution_record(result) -> Execution:
    """An :class:`arm_nbv.sim.world.ExecutionResult` as the step's line holds it."""
    return Execution(ok=result.status is ExecutionStatus.SUCCESS, status=result.status.name,
                     tracking_error=float(result.tracking_error), tracking_error_m=float(result.tracking_error_m),
                     object_distance=finite_or_none(result.object_distance), goal_error=float(result.goal_error),
                     simulated_time=float(result.simulated_time), wall_time=float(result.wall_time),
                     mode=result.mode, message=result.message, contacts=tuple(str(c) for c in result.contacts[:10]),
                     n_contacts=len(result.contacts))


def _check_record(report) -> TrajectoryCheck:
    """An :class:`arm_nbv.motion.checks.CheckReport` as the step's line holds it."""
    return TrajectoryCheck(ok=bool(report.ok), summary=report.summary(),
                           failures=tuple(str(f) for f in report.failures[:10]))


def _mean_off_arm(u_map: np.ndarray, arm_mask: np.ndarray | None) -> float | None:
    """Mean of an uncertainty map ``(h, w)`` over the pixels no arm pixel of the capture's
    ``arm_mask (H, W)`` falls in; None when the arm covers them all."""
    u = np.asarray(u_map, float)
    if arm_mask is None or not np.any(arm_mask):
        return float(u.mean())
    import cv2  # only with an arm mask

    h, w = u.shape
    covered = cv2.resize(np.asarray(arm_mask, np.float32), (w, h), interpolation=cv2.INTER_AREA) > 0
    return float(u[~covered].mean()) if (~covered).any() else None


def _file_sha1(path: str) -> str | None:
    try:
        with open(path, "rb") as f:
            return hashlib.sha1(f.read()).hexdigest()[:16]
    except OSError:
        return None


def _check_device(device: str) -> None:
    """A clear error for a torch device this machine does not have."""
    import torch  # only with a renderer

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as exc:
        raise ArmNbvError(f"--device '{device}' is not a torch device ({exc}); use cpu, cuda or cuda:N") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ArmNbvError(f"--device {device}: this machine has no CUDA device for torch; use --device cpu")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ArmNbvError(f"--device {device}: only {torch.cuda.device_count()} CUDA device(s); "
                              f"use cuda:0..cuda:{torch.cuda.device_count() - 1}")
    elif dev.type == "mps" and not torch.backends.mps.is_available():
        raise ArmNbvError(f"--device {device}: MPS is not available here; use --device cpu")


class Mission:
    """One NBV mission: builds the stages from a :class:`MissionConfig`, runs the loop,
    writes the run directory.

    Args:
        config: What to do.
        run_dir: Where to write (created; must not hold another run unless resuming).
        gui: Show PyBullet's window.
        device: torch device of the network.
        resume: Continue the run already in ``run_dir`` (its ``config.yaml`` wins).
    """

    def __init__(self, config: MissionConfig, run_dir: str | os.PathLike, gui: bool = False, device: str = "cpu",
                 resume: bool = False, backend: str | None = None):
        self.config = config
        self.gui = gui
        self.device = device
        # Everything that can reject user input first, before a directory is written.
        self.robot = Robot(config.robot)
        self.scene = load_scene(config.object, up=config.object_up, size=config.object_size)
        self.execution_settings = load_execution_settings()
        self.obstacles = planning_obstacles(self.scene.obstacles, config.execution,
                                            self.execution_settings.tracking_margin)
        self.hemisphere = self.scene.hemisphere
        camera = None
        if resume:  # a resumed run keeps the camera it was taken with
            run = RunRecorder(run_dir, create=False)
            camera = recorded_camera(run.read_config(), str(run.root / "config.yaml"))
        if camera is None:
            camera = load_camera_config(config.camera)
            if config.noise_std is not None:
                camera = dataclasses.replace(camera, noise_std=float(config.noise_std))
        self.camera = camera
        self.intrinsics = camera.intrinsics
        self.motion_settings = load_motion_settings(config.motion)
        self.planner_config = config.planner
        self.renderer: UtilityRenderer | None = None
        if "renderer" in strategy_needs(config.planner.strategy) or config.planner.save_uncertainty:
            from .nn import Renderer, load_model  # torch: only for the strategies that render

            if config.model is not None:
                check_checkpoint_file(config.model, "--model" if not resume else "model (config.yaml)")

            _check_device(device)

            self.renderer = Renderer(load_model(config.model, device=device), device=device, backend=backend)
            if config.planner.references_without_arm:
                self.renderer.backend.check_masks()  # before anything is written
        self._occlusion = None  # ArmOcclusion: the arm's share of a candidate view, built when a key asks for it
        p = config.planner
        if (p.strategy == "uncertainty" and p.utility_without_arm) or p.max_arm_fraction is not None \
                or p.max_arm_image_fraction is not None:
            self._occlusion = ArmOcclusion(self.robot, self.scene, self.intrinsics, self.camera.near)
        probes = None
        if "reachable_probes" in planner_needs(p):
            probes = reachable_probe_poses(self.robot, self.hemisphere, p.fusion.probes, config.seed, self.obstacles)
        self.planner = make_planner(config.planner, self.hemisphere, self.renderer, self._occlusion, probes)
        if not resume and RunRecorder.holds_run(run_dir):
            raise ArmNbvError(f"{run_dir} already holds a run: resume it (arm-nbv run --resume {run_dir}) "
                              "or write elsewhere")
        self.world = None
        self.q_now = self.robot.home.copy()
        if gui:
            self._world()  # a missing display fails here, before anything is written
        self.recorder = RunRecorder(run_dir, create=not resume)
        self.run_dir = self.recorder.root
        self.collection = Collection(self.intrinsics, use_hidden=config.planner.references_without_arm)
        self.steps: list[StepRecord] = []
        if resume:
            self.recorder.discard_partial_files()
            self._load_finished_steps()
            if self.world is not None:
                self.world.set_configuration(self.q_now)
            saved = self.recorder.read_config()
            if saved.get("mission") != config_io.to_dict(config):  # e.g. a budget extended with --budget
                self.recorder.write_config({**self.resolved_config(), "created": saved.get("created")})
            if self.steps:  # a run stopped between a step's line and its transforms.json
                self._write_transforms()
        else:
            self.recorder.write_config(self.resolved_config())

    # ------------------------------------------------------------------ config
    def resolved_config(self) -> dict:
        """The configuration as run: the mission, and every preset it resolved."""
        import torch  # its version, once per run

        model_path = self.config.model
        if model_path is None:
            from .nn import DEFAULT_CHECKPOINT  # torch

            model_path = str(DEFAULT_CHECKPOINT)
        h = self.hemisphere
        return {
            "mission": config_io.to_dict(self.config),
            "robot": config_io.to_dict(self.robot.config),
            "scene": config_io.to_dict(self.scene.config),
            "hemisphere": {"center": list(h.center), "radius": h.radius, "min_elevation_deg": h.min_elevation_deg,
                           "max_elevation_deg": h.max_elevation_deg},
            "object_center": np.asarray(self.scene.object_center, float).tolist(),
            "object_radius": float(self.scene.object_radius),
            "camera": config_io.to_dict(self.camera),
            "intrinsics": self.intrinsics.to_dict(),
            "motion": config_io.to_dict(self.motion_settings),
            "model": {"path": model_path, "sha1": _file_sha1(model_path),
                      "config": config_io.to_dict(self.renderer.config) if self.renderer is not None else None},
            "versions": {"arm_nbv": __version__, "python": platform.python_version(), "torch": torch.__version__},
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        }

    @staticmethod
    def config_of_run(run_dir: str | os.PathLike) -> MissionConfig:
        """The :class:`MissionConfig` saved in a run directory."""
        rec = RunRecorder(run_dir, create=False)
        data = rec.read_config().get("mission")
        if not isinstance(data, dict):
            raise ConfigError(str(rec.root / "config.yaml"), "mission", "missing: this is not a run directory of arm-nbv run")
        return config_io.from_dict(MissionConfig, data, source=str(rec.root / "config.yaml"), prefix="mission.")

    def _load_finished_steps(self) -> None:
        steps = self.recorder.read_steps(repair=True)
        for s in steps:
            image = read_image(self.run_dir / s.image)
            if image.shape != (self.intrinsics.height, self.intrinsics.width, 3):
                raise RunDirectoryError(self.run_dir / s.image, f"{image.shape[1]}×{image.shape[0]} px, but the "
                                        f"run's camera is {self.intrinsics.width}×{self.intrinsics.height} px")
            if len(s.q_final) != self.robot.nq:
                raise RunDirectoryError(self.run_dir / "steps.jsonl", f"step {s.step}: q_final has "
                                        f"{len(s.q_final)} joints, {self.robot.config.name} has {self.robot.nq}")
            hidden = None
            if self.collection.use_hidden and s.mask:
                hidden = read_arm_pixels(self.run_dir / s.mask)
            self.collection.add(image, np.asarray(s.camera_to_world, float), hidden)
        if steps:
            self.q_now = np.asarray(steps[-1].q_final, float)
        self.steps = steps
        log.info("resuming %s after %d finished steps", self.run_dir, len(steps))

    # ------------------------------------------------------------------- loop
    def _world(self):
        if self.world is None:
            import_pybullet_quietly()
            self.world = World(self.robot, self.scene, camera=self.camera, gui=self.gui,
                               noise_std=self.camera.noise_std, seed=self.config.seed,
                               settings=self.execution_settings)
            self.world.set_configuration(self.q_now)
        return self.world

    def close(self) -> None:
        if self.world is not None:
            self.world.close()
            self.world = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    @property
    def budget(self) -> int:
        return self.planner_config.budget

    def _rngs(self, step: int) -> dict[str, np.random.Generator]:
        seqs = np.random.SeedSequence([int(self.config.seed), int(step)]).spawn(5)
        return dict(zip(("sample", "reach", "planner", "motion", "noise"), (np.random.default_rng(s) for s in seqs)))

    def run(self, on_step: Callable[[StepOutcome], None] | None = None, max_steps: int | None = None) -> MissionSummary:
        """Take views until the budget is spent (or ``max_steps`` more were taken).

        ``on_step`` is called after each finished step (the CLI's progress bar).
        """
        t0 = time.perf_counter()
        done = 0
        while len(self.steps) < self.budget and (max_steps is None or done < max_steps):
            outcome = self.step()
            done += 1
            if on_step is not None:
                on_step(outcome)
        if len(self.steps) >= self.budget:
            self.finish()
        return MissionSummary(self.run_dir, list(self.steps), time.perf_counter() - t0, done)

    def finish(self) -> None:
        """The pictures and the NeRF export of the finished run."""
        self._write_transforms()
        h = self.hemisphere
        if self.config.summary:
            write_summary(self.run_dir, h.center, h.radius, math.radians(h.min_elevation_deg))
        if self.config.gif:
            write_gif(self.run_dir)

    def _sample(self, step: int, rngs, times: dict[str, float]) -> list:
        """Candidates of a step: their reach verdicts, one per sample.

        Batches are sampled (on the whole hemisphere for the initial views, else within
        ``max_angle_deg`` of the current view) until ``candidates`` are reachable or
        ``max_samples`` were drawn; verdict indices count over all batches.
        """
        cfg = self.planner_config
        initial = step < cfg.initial_views
        current = self.robot.camera_pose(self.q_now)
        poses_all, verdicts_all, n_ok = [], [], 0
        while n_ok < cfg.candidates and sum(len(p) for p in poses_all) < cfg.max_samples:
            n = min(cfg.candidates if not poses_all else max(cfg.candidates - n_ok, 8),
                    cfg.max_samples - sum(len(p) for p in poses_all))
            with timer(times, "sample"):
                if initial:
                    poses = views.sample_global(self.hemisphere, n, rngs["sample"])
                else:
                    poses = views.sample_local(self.hemisphere, current, n, rngs["sample"], cfg.min_angle_deg,
                                               cfg.max_angle_deg)
            with timer(times, "reach"):
                verdicts = reach.filter(self.robot, poses, self.q_now, self.obstacles, None, rngs["reach"])
            poses_all.append(poses)
            verdicts_all.extend(verdicts)
            n_ok += sum(v.reachable for v in verdicts)
        # indices relative to the concatenated samples
        verdicts = [dataclasses.replace(v, index=i) for i, v in enumerate(verdicts_all)]
        if len(verdicts) > cfg.candidates:
            log.info("step %d: %d of %d sampled candidates reachable (%d wanted, cap %d)", step, n_ok, len(verdicts),
                     cfg.candidates, cfg.max_samples)
        if n_ok < cfg.candidates:
            log.warning("step %d: only %d reachable candidates after sampling %d (cap max_samples=%d)", step, n_ok,
                        len(verdicts), cfg.max_samples)
        return verdicts

    def _reachable(self, step: int, verdicts: list, times: dict[str, float]) -> tuple[list, dict]:
        """The first ``candidates`` reachable verdicts, less those the arm would hide the
        object in (``max_arm_fraction``, ``max_arm_image_fraction``), and the arm's share
        of each view looked at (by candidate index)."""
        cfg = self.planner_config
        reachable = [v for v in verdicts if v.reachable][: cfg.candidates]
        if not reachable:
            counts = Counter(v.reason.name for v in verdicts)
            raise MissionError(step, str(self.run_dir), f"none of {len(verdicts)} sampled candidates is reachable "
                               f"({dict(counts)}); widen the hemisphere's elevation band or max_angle_deg")
        arm_seen: dict = {}
        if cfg.max_arm_fraction is not None or cfg.max_arm_image_fraction is not None:
            with timer(times, "reach"):
                reachable, arm_seen = drop_occluded(reachable, self._occlusion, cfg.max_arm_fraction,
                                                    cfg.max_arm_image_fraction)
        return reachable, arm_seen

    def _attempt_motion(self, step: int, reachable: list, ranking: Ranking, rng: np.random.Generator,
                        times: dict[str, float]) -> _Moved:
        """Move to the best-ranked candidates in turn (at most ``motion_attempts``) until one
        is reached: plan, time and check a trajectory, execute it.

        Raises:
            MissionError: none of them was reached.
        """
        world = self._world()
        attempts: list[MotionAttempt] = []
        for rank, pos in enumerate(ranking.order[: self.planner_config.motion_attempts]):
            cand = reachable[pos]
            trajectory = report = result = None
            with timer(times, "motion"):
                plan = motion.plan(self.robot, self.q_now, cand.q, self.obstacles, self.motion_settings, rng)
                if plan.ok:
                    trajectory = motion.time_parametrize(plan.path, self.robot, self.motion_settings, self.obstacles)
                    report = motion.check(trajectory, self.robot, self.obstacles, world.settings.time_step,
                                          self.motion_settings)
            if report is not None and report.ok:
                with timer(times, "execute"):
                    result = world.execute(trajectory, mode=self.config.execution, verify=False)  # checked just above
            attempt = MotionAttempt(
                candidate=cand.index, rank=rank, status=plan.status.name, plan_s=plan.plan_s,
                simplify_s=plan.simplify_s, message=plan.message, waypoints=int(len(plan.path)),
                duration_s=float(trajectory.duration) if trajectory is not None else None,
                check=_check_record(report) if report is not None else None,
                execution=_execution_record(result) if result is not None else None)
            attempts.append(attempt)
            if not plan.ok:
                log.info("step %d: no path to candidate %d (rank %d): %s", step, cand.index, rank, plan.message)
            elif not report.ok:
                log.warning("step %d: trajectory to candidate %d failed its check: %s", step, cand.index,
                            attempt.check.summary)
            elif not attempt.execution.ok:
                # The arm may have moved: plan the next attempt from where it is.
                log.warning("step %d: execution to candidate %d failed: %s", step, cand.index, attempt.execution)
                self.q_now = np.asarray(result.q_final, float)
            else:
                return _Moved(attempts, rank, pos, trajectory, result)
        raise MissionError(step, str(self.run_dir), f"no executable path to any of the {len(attempts)} best-ranked "
                           f"candidates: {'; '.join(a.failure for a in attempts)}")

    def _predicted_uncertainty(self, cand, times: dict[str, float]) -> np.ndarray | None:
        """The uncertainty ``(h, w)`` predicted at the chosen view before its image joins
        the collection (None when not saved, or nothing collected yet)."""
        cfg = self.planner_config
        with timer(times, "map"):
            if self.renderer is None or not cfg.save_uncertainty or not len(self.collection):
                return None
            # the features the ranking used: no image is encoded twice
            encoded = self.collection.encoded(self.renderer, self.hemisphere.center, self.hemisphere.radius)
            return self.renderer.render(encoded, cand.camera_to_world[None], tuple(cfg.map_resolution),
                                        max_references=cfg.max_references, steps=cfg.steps).uncertainty[0]

    def _capture(self, step: int, trajectory, q_final: np.ndarray, rng: np.random.Generator,
                 times: dict[str, float]):
        """The wrist camera's capture at the end of the motion, the third-person image
        (None unless asked for) and the ``mission.gif`` frames along the motion (their
        paths): ``(capture, third_person, frames)``."""
        world = self._world()
        with timer(times, "capture"):
            cap = world.capture(rng)  # the camera noise of the step, whether the run was resumed or not
            third = world.third_person_image(320, 240) if self.config.third_person else None
        frames = []
        with timer(times, "frames"):
            if third is not None and self.config.motion_frames > 0:
                for j, t_j in enumerate(np.linspace(0.0, trajectory.duration, self.config.motion_frames + 2)[1:-1]):
                    world.set_configuration(trajectory.sample(float(t_j))[0])
                    frames.append(self.recorder.write_frame(step, j, world.capture(rng).rgb,
                                                            world.third_person_image(320, 240)))
                world.set_configuration(q_final)
        return cap, third, frames

    def step(self) -> StepOutcome:
        """Take the next view; the step is on disk when this returns."""
        k = len(self.steps)
        cfg = self.planner_config
        kind = "initial" if k < cfg.initial_views else "planned"
        rngs = self._rngs(k)
        self._world()
        times = dict.fromkeys(STAGES, 0.0)

        verdicts = self._sample(k, rngs, times)
        reachable, arm_seen = self._reachable(k, verdicts, times)
        planner = RandomPlanner() if kind == "initial" else self.planner
        with timer(times, "score"):
            ranking = planner.select(reachable, self.collection, rngs["planner"])
        if ranking.score_s > 0:  # the planner's own measure, without its set-up
            times["score"] = ranking.score_s
        if kind == "planned" and cfg.motion_cost_s is not None:
            with timer(times, "score"):
                durations = motion.straight_durations(self.q_now, np.stack([c.q for c in reachable]), self.robot,
                                                      self.motion_settings)
                ranking = per_second(ranking, durations, cfg.motion_cost_s)
        moved = self._attempt_motion(k, reachable, ranking, rngs["motion"], times)
        u_map = self._predicted_uncertainty(reachable[moved.pos], times)
        q_final = np.asarray(moved.execution.q_final, float)
        cap, third, frames = self._capture(k, moved.trajectory, q_final, rngs["noise"], times)

        with timer(times, "record"):
            files = self._write_files(k, cap, moved.trajectory, u_map, third)
            record = self._record(k, kind, verdicts, reachable, arm_seen, ranking, moved, u_map, cap, q_final,
                                  {**files, "motion_frames": tuple(frames) or None}, times)
        record = dataclasses.replace(record, timings=_timings(times))  # record_s known now
        self.recorder.append_step(record)  # the commit point of the step
        self._write_transforms(extra=record)
        self.steps.append(record)
        self.collection.add(quantize(cap.rgb), cap.camera_to_world, cap.arm_mask)
        self.q_now = q_final
        utility = record.choice.utility
        return StepOutcome(k, kind, utility if utility is not None else float("nan"), len(reachable), record.reached,
                           config_io.to_dict(record.timings))

    def _write_files(self, step: int, cap, trajectory, u_map, third) -> dict[str, str | None]:
        """The step's image, depth, mask, trajectory, and uncertainty map and third-person
        image where there are any: their paths in the run directory."""
        rec = self.recorder
        return {"image": rec.write_image(step, cap.rgb), "depth": rec.write_depth(step, cap.depth),
                "mask": rec.write_mask(step, cap.mask, cap.arm_mask), "trajectory": rec.write_trajectory(step, trajectory),
                "uncertainty": rec.write_uncertainty(step, u_map) if u_map is not None else None,
                "third_person": rec.write_third_person(step, third) if third is not None else None}

    def _record(self, step: int, kind: str, verdicts: list, reachable: list, arm_seen: dict, ranking: Ranking,
                moved: _Moved, u_map: np.ndarray | None, cap, q_final: np.ndarray, files: dict,
                times: dict[str, float]) -> StepRecord:
        """The step's line of ``steps.jsonl`` (``files``: its files' paths by key)."""
        cand = reachable[moved.pos]
        pos_err = float(np.linalg.norm(cap.camera_to_world[:3, 3] - cand.camera_to_world[:3, 3]))
        ang_err = float(angle_between_rotations(cap.camera_to_world[:3, :3], cand.camera_to_world[:3, :3]))
        reached = pos_err <= self.config.position_tolerance and ang_err <= self.config.orientation_tolerance
        if not reached:
            log.warning("step %d: camera %.4f m / %.4f rad from the chosen view", step, pos_err, ang_err)
        score = finite_or_none(ranking.scores[moved.pos])
        utility = score if ranking.score_name == "utility" else (float(u_map.mean()) if u_map is not None else None)
        scored = {v.index: i for i, v in enumerate(reachable)}
        return StepRecord(
            step=step, kind=kind, planner=self.planner_config.strategy if kind == "planned" else "random",
            n_sampled=len(verdicts), n_reachable=sum(v.reachable for v in verdicts),
            reasons=dict(Counter(v.reason.name for v in verdicts)),
            candidates=tuple(self._candidate_record(v, ranking, scored, arm_seen) for v in verdicts),
            score_name=ranking.score_name, ranking=tuple(int(reachable[i].index) for i in ranking.order),
            choice=Choice(candidate=cand.index, rank=moved.rank, score=score, utility=utility,
                          utility_without_arm=_mean_off_arm(u_map, cap.arm_mask) if u_map is not None else None,
                          camera_to_world=matrix(cand.camera_to_world), q=vector(cand.q), roll=float(cand.roll)),
            motion=Motion(attempts=tuple(moved.attempts), duration_s=float(moved.trajectory.duration)),
            q_start=vector(self.q_now), q_final=vector(q_final), camera_to_world=matrix(cap.camera_to_world),
            pose_error_m=pos_err, pose_error_rad=ang_err, reached=bool(reached), arm_fraction=float(cap.arm_fraction),
            camera_path=self._camera_path(moved.trajectory), **files, timings=_timings(times))

    @staticmethod
    def _candidate_record(v, ranking: Ranking, scored: dict[int, int], arm_seen: dict) -> Candidate:
        """A candidate's verdict; ``scored``: the position in the ranked candidates by index."""
        seen = arm_seen.get(v.index)
        arm = {} if seen is None else {"arm_hidden": finite_or_none(seen.hidden_fraction),
                                       "arm_in_image": finite_or_none(seen.arm_fraction)}
        if not v.reachable:
            return Candidate(index=v.index, reason=v.reason.name, camera_to_world=matrix(v.target), **arm)
        pos = scored.get(v.index)  # None: reachable but beyond the K candidates scored
        return Candidate(index=v.index, reason=v.reason.name, camera_to_world=matrix(v.camera_to_world),
                         q=vector(v.q), roll=float(v.roll),
                         score=finite_or_none(ranking.scores[pos]) if pos is not None else None, **arm)

    def _camera_path(self, trajectory, n: int = 40) -> tuple:
        ts = np.linspace(0.0, float(trajectory.duration), n)
        return tuple(tuple(self.robot.camera_pose(trajectory.sample(t)[0])[:3, 3].tolist()) for t in ts)

    def _write_transforms(self, extra: StepRecord | None = None) -> None:
        steps = self.steps + ([extra] if extra is not None else [])
        frames = [{"file_path": s.image, "depth_file_path": s.depth, "mask_path": s.mask,
                   "camera_to_world": s.camera_to_world} for s in steps]
        self.recorder.write_json("transforms.json", transforms_json(
            self.intrinsics, frames, self.scene.object_center, self.scene.object_radius))
