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
import logging
import math
import os
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Literal

import numpy as np

from . import config as config_io
from .errors import ArmNbvError, ConfigError, RunDirectoryError
from .geometry import angle_between_rotations
from .planners import (Collection, PlannerConfig, RandomPlanner, Ranking, load_planner_config, make_planner,
                       strategy_needs)
from .recorder import RunRecorder, check_resumable, quantize, read_image
from .scorer import UtilityRenderer
from .validation import check_checkpoint_file
from .sim import import_pybullet_quietly  # re-exported

log = logging.getLogger(__name__)

__all__ = ["MissionConfig", "MissionError", "Mission", "MissionSummary", "StepOutcome", "STAGES", "import_pybullet_quietly"]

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


@dataclass(frozen=True)
class MissionSummary:
    """A finished run: where it is and how long its stages took."""

    run_dir: Path
    steps: list[dict]
    wall_s: float
    """Wall-clock time [s] of this call: the new steps and the pictures at the end."""
    new_steps: int = -1
    """Steps taken by this call (the others were on disk before a resume); -1: all of them."""

    @property
    def views(self) -> int:
        return len(self.steps)

    def stage_medians(self) -> dict[str, float]:
        out = {}
        planned = [s for s in self.steps if s["kind"] == "planned"] or self.steps
        for st in STAGES + ("plan_step",):
            vals = [s["timings"].get(f"{st}_s", 0.0) for s in planned]
            out[st] = float(np.median(vals)) if vals else float("nan")
        return out

    def stage_totals(self) -> dict[str, float]:
        return {st: float(sum(s["timings"].get(f"{st}_s", 0.0) for s in self.steps)) for st in STAGES}

    @property
    def reached_fraction(self) -> float:
        return float(np.mean([bool(s["reached"]) for s in self.steps])) if self.steps else float("nan")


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


def _execution_ok(result) -> bool:
    ok = getattr(result, "ok", None)
    if ok is not None:
        return bool(ok)
    status = getattr(result, "status", None)
    return getattr(status, "name", str(status)).upper() in ("SUCCESS", "OK", "COMPLETED", "REACHED")


def _summarise_execution(result) -> dict:
    out = {"ok": _execution_ok(result)}
    status = getattr(result, "status", None)
    if status is not None:
        out["status"] = getattr(status, "name", str(status))
    for key in ("tracking_error", "tracking_error_m", "object_distance", "goal_error", "simulated_time", "wall_time",
                "mode", "message"):
        if hasattr(result, key):
            v = getattr(result, key)
            out[key] = float(v) if isinstance(v, (float, np.floating)) else v
    contacts = getattr(result, "contacts", ())
    out["contacts"] = [str(c) for c in (contacts or ())][:10]
    out["n_contacts"] = len(contacts or ())
    return out


def _attempt_failure(attempt: dict) -> str:
    """Why one motion attempt of a step was not executed, in a few words."""
    head = f"candidate {attempt['candidate']}"
    if attempt["status"] != "SUCCESS":
        return f"{head}: planning {attempt['status']}"
    check = attempt.get("check")
    if check is not None and not check["ok"]:
        return f"{head}: trajectory check failed ({check['summary'] or ', '.join(check['failures'][:2])})"
    execution = attempt.get("execution")
    if execution is not None and not execution["ok"]:
        why = execution.get("message") or execution.get("status") or f"{execution['n_contacts']} contacts"
        return f"{head}: execution failed ({why})"
    return f"{head}: not executed"


def _summarise_check(report) -> dict:
    out = {"ok": bool(report.ok)}
    try:
        out["summary"] = report.summary()
    except Exception:  # a summary is a courtesy; never let it end a mission
        out["summary"] = ""
    fails = getattr(report, "failures", ()) or ()
    out["failures"] = [str(f) for f in fails][:10]
    return out


def _mean_off_arm(u_map: np.ndarray, arm_mask: np.ndarray | None) -> float | None:
    """Mean of an uncertainty map ``(h, w)`` over the pixels no arm pixel of the capture's
    ``arm_mask (H, W)`` falls in; None when the arm covers them all."""
    u = np.asarray(u_map, float)
    if arm_mask is None or not np.any(arm_mask):
        return float(u.mean())
    import cv2

    h, w = u.shape
    covered = cv2.resize(np.asarray(arm_mask, np.float32), (w, h), interpolation=cv2.INTER_AREA) > 0
    return float(u[~covered].mean()) if (~covered).any() else None


def _file_sha1(path: str) -> str | None:
    import hashlib

    try:
        with open(path, "rb") as f:
            return hashlib.sha1(f.read()).hexdigest()[:16]
    except OSError:
        return None


def _check_device(device: str) -> None:
    """A clear error for a torch device this machine does not have."""
    import torch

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
        from .motion import load_motion_settings
        from .robot import Robot
        from .scene import load_camera_config, load_scene

        self.config = config
        self.gui = gui
        self.device = device
        # Everything that can reject user input first, before a directory is written.
        self.robot = Robot(config.robot)
        self.scene = load_scene(config.object, up=config.object_up, size=config.object_size)
        from .sim.world import load_execution_settings

        self.execution_settings = load_execution_settings()
        self.obstacles = planning_obstacles(self.scene.obstacles, config.execution,
                                            self.execution_settings.tracking_margin)
        self.hemisphere = self.scene.hemisphere
        camera = load_camera_config()
        if config.noise_std is not None:
            camera = dataclasses.replace(camera, noise_std=float(config.noise_std))
        self.camera = camera
        self.intrinsics = camera.intrinsics
        self.motion_settings = load_motion_settings(config.motion)
        self.planner_config = config.planner
        self.renderer: UtilityRenderer | None = None
        if "renderer" in strategy_needs(config.planner.strategy) or config.planner.save_uncertainty:
            from .nn import Renderer, load_model

            if config.model is not None:
                check_checkpoint_file(config.model, "--model" if not resume else "model (config.yaml)")

            _check_device(device)

            self.renderer = Renderer(load_model(config.model, device=device), device=device, backend=backend)
        self._occlusion = None  # ArmOcclusion: the arm's share of a candidate view, built when a key asks for it
        p = config.planner
        if (p.strategy == "uncertainty" and p.utility_without_arm) or p.max_arm_fraction is not None \
                or p.max_arm_image_fraction is not None:
            from .arm_occlusion import ArmOcclusion

            self._occlusion = ArmOcclusion(self.robot, self.scene, self.intrinsics, self.camera.near)
        self.planner = make_planner(config.planner, self.hemisphere, self.renderer, self._occlusion)
        if not resume and RunRecorder.holds_run(run_dir):
            raise ArmNbvError(f"{run_dir} already holds a run: resume it (arm-nbv run --resume {run_dir}) "
                              "or write elsewhere")
        self.world = None
        self.q_now = self.robot.home.copy()
        if gui:
            self._world()  # a missing display fails here, before anything is written
        self.recorder = RunRecorder(run_dir, create=not resume)
        self.run_dir = self.recorder.root
        self.collection = Collection(self.intrinsics)
        self.steps: list[dict] = []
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
        import platform

        import torch

        from . import __version__

        model_path = self.config.model
        if model_path is None:
            from .nn import DEFAULT_CHECKPOINT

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
            check_resumable(self.run_dir / "steps.jsonl", s)
            image = read_image(self.run_dir / s["image"])
            if image.shape != (self.intrinsics.height, self.intrinsics.width, 3):
                raise RunDirectoryError(self.run_dir / s["image"], f"{image.shape[1]}×{image.shape[0]} px, but the "
                                        f"run's camera is {self.intrinsics.width}×{self.intrinsics.height} px")
            if len(s["q_final"]) != self.robot.nq:
                raise RunDirectoryError(self.run_dir / "steps.jsonl", f"step {s['step']}: q_final has "
                                        f"{len(s['q_final'])} joints, {self.robot.config.name} has {self.robot.nq}")
            self.collection.add(image, np.asarray(s["camera_to_world"], float))
        if steps:
            self.q_now = np.asarray(steps[-1]["q_final"], float)
        self.steps = steps
        log.info("resuming %s after %d finished steps", self.run_dir, len(steps))

    # ------------------------------------------------------------------- loop
    def _world(self):
        if self.world is None:
            import_pybullet_quietly()
            from .sim import World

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
        from .plots import write_gif, write_summary

        self._write_transforms()
        h = self.hemisphere
        if self.config.summary:
            write_summary(self.run_dir, h.center, h.radius, math.radians(h.min_elevation_deg))
        if self.config.gif:
            write_gif(self.run_dir)

    def _sample(self, step: int, rngs) -> tuple[np.ndarray, list, dict]:
        """Candidates of a step and their reach verdicts: ``(poses (S, 4, 4), verdicts, timings)``.

        Batches are sampled (on the whole hemisphere for the initial views, else within
        ``max_angle_deg`` of the current view) until ``candidates`` are reachable or
        ``max_samples`` were drawn; verdict indices count over all batches.
        """
        from . import reach, views

        cfg = self.planner_config
        initial = step < cfg.initial_views
        current = self.robot.camera_pose(self.q_now)
        poses_all, verdicts_all, n_ok = [], [], 0
        timings = {"sample_s": 0.0, "reach_s": 0.0}
        while n_ok < cfg.candidates and sum(len(p) for p in poses_all) < cfg.max_samples:
            n = min(cfg.candidates if not poses_all else max(cfg.candidates - n_ok, 8),
                    cfg.max_samples - sum(len(p) for p in poses_all))
            t = time.perf_counter()
            if initial:
                poses = views.sample_global(self.hemisphere, n, rngs["sample"])
            else:
                poses = views.sample_local(self.hemisphere, current, n, rngs["sample"], cfg.min_angle_deg,
                                           cfg.max_angle_deg)
            timings["sample_s"] += time.perf_counter() - t
            t = time.perf_counter()
            verdicts = reach.filter(self.robot, poses, self.q_now, self.obstacles, None, rngs["reach"])
            timings["reach_s"] += time.perf_counter() - t
            poses_all.append(poses)
            verdicts_all.extend(verdicts)
            n_ok += sum(v.reachable for v in verdicts)
        poses = np.concatenate(poses_all)
        # indices relative to the concatenated samples
        verdicts = [dataclasses.replace(v, index=i) for i, v in enumerate(verdicts_all)]
        if len(poses) > cfg.candidates:
            log.info("step %d: %d of %d sampled candidates reachable (%d wanted, cap %d)", step, n_ok, len(poses),
                     cfg.candidates, cfg.max_samples)
        if n_ok < cfg.candidates:
            log.warning("step %d: only %d reachable candidates after sampling %d (cap max_samples=%d)", step, n_ok,
                        len(poses), cfg.max_samples)
        return poses, verdicts, timings

    def step(self) -> StepOutcome:
        """Take the next view; the step is on disk when this returns."""
        from . import motion

        k = len(self.steps)
        cfg = self.planner_config
        kind = "initial" if k < cfg.initial_views else "planned"
        rngs = self._rngs(k)
        world = self._world()
        timings = {f"{s}_s": 0.0 for s in STAGES}

        poses, verdicts, t = self._sample(k, rngs)
        timings.update(t)
        reachable = [v for v in verdicts if v.reachable][: cfg.candidates]
        if not reachable:
            counts = Counter(v.reason.name for v in verdicts)
            raise MissionError(k, str(self.run_dir), f"none of {len(verdicts)} sampled candidates is reachable "
                               f"({dict(counts)}); widen the hemisphere's elevation band or max_angle_deg")
        arm_seen: dict = {}
        if cfg.max_arm_fraction is not None or cfg.max_arm_image_fraction is not None:
            from .arm_occlusion import drop_occluded

            t = time.perf_counter()
            reachable, arm_seen = drop_occluded(reachable, self._occlusion, cfg.max_arm_fraction,
                                                cfg.max_arm_image_fraction)
            timings["reach_s"] += time.perf_counter() - t

        t = time.perf_counter()
        if kind == "initial":
            ranking = RandomPlanner().select(reachable, self.collection, rngs["planner"])
        else:
            ranking = self.planner.select(reachable, self.collection, rngs["planner"])
        timings["score_s"] = ranking.score_s if ranking.score_s > 0 else time.perf_counter() - t

        attempts, chosen, trajectory, execution = [], None, None, None
        for rank, pos in enumerate(ranking.order[: cfg.motion_attempts]):
            cand = reachable[pos]
            t = time.perf_counter()
            res = motion.plan(self.robot, self.q_now, cand.q, self.obstacles, self.motion_settings, rngs["motion"])
            attempt = {"candidate": cand.index, "rank": rank, "status": res.status.name, "plan_s": res.plan_s,
                       "simplify_s": res.simplify_s, "message": res.message, "waypoints": int(len(res.path))}
            attempts.append(attempt)
            if not res.ok:
                timings["motion_s"] += time.perf_counter() - t
                log.info("step %d: no path to candidate %d (rank %d): %s", k, cand.index, rank, res.message)
                continue
            traj = motion.time_parametrize(res.path, self.robot, self.motion_settings, self.obstacles)
            report = motion.check(traj, self.robot, self.obstacles, world.settings.time_step, self.motion_settings)
            timings["motion_s"] += time.perf_counter() - t
            attempt["duration_s"] = float(traj.duration)
            attempt["check"] = _summarise_check(report)
            if not report.ok:
                log.warning("step %d: trajectory to candidate %d failed its check: %s", k, cand.index,
                            attempt["check"]["summary"])
                continue
            t = time.perf_counter()
            execution = world.execute(traj, mode=self.config.execution, verify=False)  # checked just above
            timings["execute_s"] += time.perf_counter() - t
            attempt["execution"] = _summarise_execution(execution)
            if not _execution_ok(execution):
                # The arm may have moved: plan the next attempt from where it is.
                log.warning("step %d: execution to candidate %d failed: %s", k, cand.index, attempt["execution"])
                self.q_now = np.asarray(getattr(execution, "q_final", self.q_now), float)
                continue
            chosen, trajectory = (rank, pos, cand), traj
            break
        if chosen is None:
            raise MissionError(k, str(self.run_dir), f"no executable path to any of the {len(attempts)} best-ranked "
                               f"candidates: {'; '.join(_attempt_failure(a) for a in attempts)}")
        rank, pos, cand = chosen

        # The chosen view's predicted uncertainty, before its image joins the collection.
        t = time.perf_counter()
        u_map = None
        if self.renderer is not None and cfg.save_uncertainty and len(self.collection):
            # the features the ranking used: no image is encoded twice
            encoded = self.collection.encoded(self.renderer, self.hemisphere.center, self.hemisphere.radius)
            u_map = self.renderer.render(encoded, cand.camera_to_world[None], tuple(cfg.map_resolution),
                                         max_references=cfg.max_references, steps=cfg.steps).uncertainty[0]
        timings["map_s"] = time.perf_counter() - t

        t = time.perf_counter()
        noise = rngs["noise"]  # the camera noise of step k, whether the run was resumed or not
        cap = world.capture(noise)
        q_final = np.asarray(getattr(execution, "q_final", cap.q), float)
        third = world.third_person_image(320, 240) if self.config.third_person else None
        timings["capture_s"] = time.perf_counter() - t

        t = time.perf_counter()
        frames = []
        if third is not None and self.config.motion_frames > 0:
            for j, t_j in enumerate(np.linspace(0.0, trajectory.duration, self.config.motion_frames + 2)[1:-1]):
                world.set_configuration(trajectory.sample(float(t_j))[0])
                frames.append(self.recorder.write_frame(k, j, world.capture(noise).rgb, world.third_person_image(320, 240)))
            world.set_configuration(q_final)
        timings["frames_s"] = time.perf_counter() - t

        t = time.perf_counter()
        pos_err = float(np.linalg.norm(cap.camera_to_world[:3, 3] - cand.camera_to_world[:3, 3]))
        ang_err = float(angle_between_rotations(cap.camera_to_world[:3, :3], cand.camera_to_world[:3, :3]))
        reached = pos_err <= self.config.position_tolerance and ang_err <= self.config.orientation_tolerance
        if not reached:
            log.warning("step %d: camera %.4f m / %.4f rad from the chosen view", k, pos_err, ang_err)
        rec = self.recorder
        files = {"image": rec.write_image(k, cap.rgb), "depth": rec.write_depth(k, cap.depth),
                 "mask": rec.write_mask(k, cap.mask, cap.arm_mask), "trajectory": rec.write_trajectory(k, trajectory)}
        if u_map is not None:
            files["uncertainty"] = rec.write_uncertainty(k, u_map)
        if third is not None:
            files["third_person"] = rec.write_third_person(k, third)
        if frames:
            files["motion_frames"] = frames
        score = float(ranking.scores[pos])
        utility = score if ranking.score_name == "utility" else (float(u_map.mean()) if u_map is not None else None)
        utility_without_arm = _mean_off_arm(u_map, cap.arm_mask) if u_map is not None else None
        record = {
            "step": k, "kind": kind, "planner": cfg.strategy if kind == "planned" else "random",
            "n_sampled": len(poses), "n_reachable": sum(v.reachable for v in verdicts),
            "reasons": dict(Counter(v.reason.name for v in verdicts)),
            "candidates": [{**self._candidate_record(v, ranking, reachable),
                            **({"arm_hidden": arm_seen[v.index].hidden_fraction,
                                "arm_in_image": arm_seen[v.index].arm_fraction} if v.index in arm_seen else {})}
                           for v in verdicts],
            "score_name": ranking.score_name,
            "ranking": [reachable[i].index for i in ranking.order],
            "choice": {"candidate": cand.index, "rank": rank, "score": score, "utility": utility,
                       "utility_without_arm": utility_without_arm,
                       "camera_to_world": cand.camera_to_world, "q": cand.q, "roll": cand.roll},
            "motion": {"attempts": attempts, "duration_s": float(trajectory.duration)},
            "q_start": self.q_now, "q_final": q_final,
            "camera_to_world": cap.camera_to_world,
            "pose_error_m": pos_err, "pose_error_rad": ang_err, "reached": bool(reached),
            "arm_fraction": cap.arm_fraction,
            "camera_path": self._camera_path(trajectory),
            **files,
        }
        timings["plan_step_s"] = sum(timings[f"{s}_s"] for s in PLAN_STAGES)
        timings["record_s"] = time.perf_counter() - t
        record["timings"] = timings
        rec.append_step(record)  # the commit point of the step
        self._write_transforms(extra=record)
        self.steps.append(record)
        self.collection.add(quantize(cap.rgb), cap.camera_to_world)
        self.q_now = q_final
        return StepOutcome(k, kind, utility if utility is not None else float("nan"), len(reachable), bool(reached),
                           timings)

    def _candidate_record(self, v, ranking: Ranking, reachable: list) -> dict:
        out = {"index": v.index, "reason": v.reason.name, "camera_to_world": v.camera_to_world if v.reachable
               else v.target}
        if v.reachable:
            out["q"] = v.q
            out["roll"] = v.roll
            try:
                pos = next(i for i, r in enumerate(reachable) if r.index == v.index)
                out["score"] = float(ranking.scores[pos])
            except StopIteration:  # reachable but beyond the K candidates scored
                out["score"] = None
        return out

    def _camera_path(self, trajectory, n: int = 40) -> list:
        ts = np.linspace(0.0, float(trajectory.duration), n)
        return [self.robot.camera_pose(trajectory.sample(t)[0])[:3, 3].tolist() for t in ts]

    def _write_transforms(self, extra: dict | None = None) -> None:
        from .export import transforms_json

        steps = self.steps + ([extra] if extra is not None else [])
        frames = [{"file_path": s["image"], "depth_file_path": s.get("depth"), "mask_path": s.get("mask"),
                   "camera_to_world": s["camera_to_world"]} for s in steps]
        self.recorder.write_json("transforms.json", transforms_json(
            self.intrinsics, frames, self.scene.object_center, self.scene.object_radius))
