"""What the viewer shows, read from a run directory or an ``eval planners`` output.

Everything here only reads. A run directory (``arm-nbv run``) holds ``config.yaml`` and
``steps.jsonl``; an evaluation output (``arm-nbv eval planners``) holds ``results/*.json``
and, with ``--keep-runs``, one run directory per mission under ``runs/<id>``. A step is
finished once its line is in ``steps.jsonl`` (its files are on disk before that line), so
:meth:`RunData.refresh` may be called while a mission is still writing.
"""

from __future__ import annotations

import json
import logging
import math
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import yaml

from .. import config as config_io
from ..errors import ArmNbvError
from ..recorder import image_to_uint8, read_image
from ..records import StepRecord, StepRecordError, read_step

log = logging.getLogger(__name__)

__all__ = ["NotViewableError", "StepView", "RunData", "EvalMission", "EvalData", "open_folder"]

CONFIG = "config.yaml"
STEPS = "steps.jsonl"
RESULTS = "results"


class NotViewableError(ArmNbvError):
    """A folder holds neither a run of ``arm-nbv run`` nor an ``eval planners`` output.

    Attributes:
        path: The folder.
        reason: What is missing or wrong.
    """

    def __init__(self, path: str | os.PathLike, reason: str):
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}. 'arm-nbv view' shows a run directory (config.yaml, steps.jsonl: "
                         "written by 'arm-nbv run') or an 'arm-nbv eval planners' output (results/*.json)")


@dataclass(frozen=True)
class StepView:
    """One finished step of a run as the viewer shows it, drawn from its
    :class:`~arm_nbv.records.StepRecord` (a line of ``steps.jsonl``)."""

    step: int
    kind: str
    """``"initial"`` (a random reachable view) or ``"planned"``."""
    planner: str
    score_name: str
    """What the candidates' scores are: ``"utility"`` for the uncertainty planner."""
    utility: float
    """Predicted mean uncertainty at the chosen view before it was captured; NaN when not predicted."""
    candidate_positions: np.ndarray
    """``(N, 3)`` [m] every sampled candidate's camera position in the world."""
    candidate_reasons: tuple[str, ...]
    """``(N,)`` reach verdict of each candidate (``REACHABLE``, ``NO_IK``, ...)."""
    candidate_scores: np.ndarray
    """``(N,)`` the planner's score of each candidate; NaN where not scored."""
    chosen: int
    """Index of the chosen candidate."""
    camera_to_world: np.ndarray
    """``(4, 4)`` the captured camera pose (OpenCV axes) [m]."""
    camera_path: np.ndarray
    """``(K, 3)`` [m] the camera's positions along the executed motion."""
    q_start: np.ndarray
    q_final: np.ndarray
    duration: float
    """Of the executed motion [s]."""
    reached: bool
    pose_error_m: float
    timings: dict
    """Stage times [s], ``<stage>_s``."""
    image: str
    """Paths relative to the run directory; ``uncertainty`` may be empty."""
    uncertainty: str
    trajectory: str

    @classmethod
    def of(cls, s: StepRecord) -> "StepView":
        pos = np.array([c.camera_to_world for c in s.candidates], float).reshape(-1, 4, 4)[:, :3, 3]
        return cls(
            step=s.step, kind=s.kind, planner=s.planner, score_name=s.score_name,
            utility=float("nan") if s.choice.utility is None else s.choice.utility,
            candidate_positions=pos, candidate_reasons=tuple(c.reason for c in s.candidates),
            candidate_scores=np.array([np.nan if c.score is None else c.score for c in s.candidates], float),
            chosen=s.choice.candidate, camera_to_world=np.asarray(s.camera_to_world, float),
            camera_path=np.asarray(s.camera_path, float).reshape(-1, 3),
            q_start=np.asarray(s.q_start, float), q_final=np.asarray(s.q_final, float), duration=s.motion.duration_s,
            reached=s.reached, pose_error_m=s.pose_error_m, timings=config_io.to_dict(s.timings), image=s.image,
            uncertainty=s.uncertainty or "", trajectory=s.trajectory,
        )

    @property
    def n_reachable(self) -> int:
        return sum(r == "REACHABLE" for r in self.candidate_reasons)


def _finished_lines(path: Path) -> list[bytes]:
    """The finished lines of ``steps.jsonl``; a torn last line (being written) is left out."""
    if not path.is_file():
        return []
    lines = []
    for line in path.read_bytes().splitlines(keepends=True):
        if not line.endswith(b"\n"):
            break
        lines.append(line)
    return lines


def _json(line: bytes, path: Path, number: int):
    try:
        return json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise StepRecordError(path, number, None, "not JSON") from None


class RunData:
    """A run directory, read-only.

    Args:
        root: The run directory.

    Raises:
        NotViewableError: ``root`` is not a run directory.
    """

    def __init__(self, root: str | os.PathLike):
        root = Path(root)
        if not root.is_dir():
            raise NotViewableError(root, "no such folder")
        if not (root / CONFIG).is_file():
            raise NotViewableError(root, f"no {CONFIG}")
        try:
            config = yaml.safe_load((root / CONFIG).read_text()) or {}
        except yaml.YAMLError as exc:
            raise NotViewableError(root, f"{CONFIG} is not YAML ({exc})") from None
        missing = [k for k in ("mission", "robot", "scene", "hemisphere", "intrinsics") if k not in config]
        if missing:
            raise NotViewableError(root, f"{CONFIG} has no {', '.join(missing)}: not written by 'arm-nbv run'")
        self.root = root
        self.config: dict = config
        self.steps: list[StepView] = []
        self.refresh()

    def refresh(self) -> list[StepView]:
        """Read the steps finished since the last call; returns the new ones.

        Raises:
            arm_nbv.records.StepRecordError: a finished line is not a step record.
        """
        path = self.root / STEPS
        lines = _finished_lines(path)
        new = [StepView.of(read_step(_json(line, path, i + 1), path, i + 1))
               for i, line in enumerate(lines[len(self.steps):], start=len(self.steps))]
        self.steps.extend(new)
        return new

    # ------------------------------------------------------------------ config
    @property
    def budget(self) -> int:
        return int(self.config["mission"]["planner"]["budget"])

    @property
    def name(self) -> str:
        m = self.config["mission"]
        return f"{Path(str(m['robot'])).stem} {m['object']} {m['planner'].get('name') or m['planner']['strategy']} s{m['seed']}"

    @cached_property
    def robot_config(self):
        """The :class:`arm_nbv.robot.RobotConfig` the run used."""
        from ..robot import RobotConfig  # pinocchio: the reader needs no robot model

        return config_io.from_dict(RobotConfig, self.config["robot"], source=str(self.root / CONFIG), prefix="robot.")

    @cached_property
    def scene_config(self):
        """The :class:`arm_nbv.scene.SceneConfig` the run used."""
        from ..scene import SceneConfig  # scipy: only when the scene is shown

        return config_io.from_dict(SceneConfig, self.config["scene"], source=str(self.root / CONFIG), prefix="scene.")

    @property
    def hemisphere(self) -> tuple[np.ndarray, float, float]:
        """``(centre (3,) [m], radius [m], lowest elevation [rad])``."""
        h = self.config["hemisphere"]
        return np.asarray(h["center"], float), float(h["radius"]), math.radians(float(h["min_elevation_deg"]))

    @property
    def image_size(self) -> tuple[int, int]:
        """``(width, height)`` [px] of the wrist camera."""
        k = self.config["intrinsics"]
        return int(k["width"]), int(k["height"])

    @property
    def fov_y(self) -> float:
        """Vertical field of view [rad] of the wrist camera."""
        k = self.config["intrinsics"]
        return 2.0 * math.atan2(0.5 * float(k["height"]), float(k["fy"]))

    # ------------------------------------------------------------------- files
    def image(self, k: int) -> np.ndarray:
        """``(H, W, 3)`` uint8 wrist image of step ``k``."""
        return image_to_uint8(read_image(self.root / self.steps[k].image))

    def uncertainty(self, k: int) -> np.ndarray | None:
        """``(h, w)`` uncertainty predicted at step ``k``'s view before its capture, or None."""
        rel = self.steps[k].uncertainty
        if not rel or not (self.root / rel).is_file():
            return None
        return np.load(self.root / rel, allow_pickle=False)

    def trajectory(self, k: int):
        """Step ``k``'s executed :class:`arm_nbv.motion.Trajectory`, or None when it was not saved."""
        rel = self.steps[k].trajectory
        if not rel or not (self.root / rel).is_file():
            return None
        from ..motion import Trajectory  # pinocchio and ruckig, as robot_config

        return Trajectory.load(self.root / rel)


# ------------------------------------------------------------------------ evaluations
@dataclass(frozen=True)
class EvalMission:
    """One finished mission of an ``eval planners`` output."""

    id: str
    object: str
    robot: str
    planner: str
    seed: int
    n_views: tuple[int, ...]
    """Numbers of collected images at which the test views were rendered."""
    psnr: np.ndarray
    """``(len(n_views), T)`` PSNR [dB] of each test view."""
    run_dir: Path | None
    """``OUT/runs/<id>`` when it was kept (``--keep-runs``), else None."""
    camera_to_world: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    """``(N, 4, 4)`` the collected views."""

    @property
    def psnr_mean(self) -> np.ndarray:
        return np.nanmean(np.where(np.isfinite(self.psnr), self.psnr, np.nan), axis=1)

    @property
    def psnr_std(self) -> np.ndarray:
        return np.nanstd(np.where(np.isfinite(self.psnr), self.psnr, np.nan), axis=1)


class EvalData:
    """An ``arm-nbv eval planners`` output folder, read-only.

    Raises:
        NotViewableError: ``root`` holds no finished mission result.
    """

    def __init__(self, root: str | os.PathLike):
        root = Path(root)
        results = root / RESULTS
        if not results.is_dir():
            raise NotViewableError(root, f"no {CONFIG} (a run) and no {RESULTS}/ (an evaluation)")
        self.root = root
        self.missions: list[EvalMission] = []
        for path in sorted(results.glob("*.json")):
            try:
                rec = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                log.warning("%s: not a readable result file; skipped", path)
                continue
            if rec.get("status") != "ok" or "spec" not in rec:
                continue
            spec, res = rec["spec"], rec["result"]
            run_dir = root / "runs" / rec["id"]
            self.missions.append(EvalMission(
                id=rec["id"], object=str(spec["object"]), robot=str(spec["robot"]), planner=str(spec["planner"]),
                seed=int(spec["seed"]), n_views=tuple(int(n) for n in res["n_views"]),
                psnr=np.array([[np.nan if p is None else float(p) for p in row] for row in res["psnr"]], float),
                run_dir=run_dir if (run_dir / STEPS).is_file() else None,
                camera_to_world=np.asarray(res.get("collected_camera_to_world") or np.zeros((0, 4, 4)), float)))
        if not self.missions:
            raise NotViewableError(root, f"{RESULTS}/ holds no finished mission")

    @property
    def objects(self) -> list[str]:
        return list(dict.fromkeys(m.object for m in self.missions))

    @property
    def seeds(self) -> list[int]:
        return sorted({m.seed for m in self.missions})

    @property
    def planners(self) -> list[str]:
        return list(dict.fromkeys(m.planner for m in self.missions))

    def select(self, object: str | None = None, seed: int | None = None, robot: str | None = None) -> list[EvalMission]:
        """The missions of one object, robot and seed, one per planner (the first object,
        robot and seed when not given).

        Raises:
            NotViewableError: there is no such mission.
        """
        object = self.objects[0] if object is None else object
        pool = [m for m in self.missions if m.object == object]
        if not pool:
            raise NotViewableError(self.root, f"no finished mission of object '{object}'; objects: "
                                   f"{', '.join(self.objects)}")
        robot = pool[0].robot if robot is None else robot
        seed = min(m.seed for m in pool) if seed is None else int(seed)
        chosen = [m for m in pool if m.robot == robot and m.seed == seed]
        if not chosen:
            raise NotViewableError(self.root, f"no finished mission of '{object}' with robot {robot} and seed {seed}; "
                                   f"seeds: {', '.join(str(s) for s in sorted({m.seed for m in pool}))}")
        by_planner = {m.planner: m for m in chosen}
        return [by_planner[p] for p in self.planners if p in by_planner]


def open_folder(path: str | os.PathLike) -> RunData | EvalData:
    """A run directory as :class:`RunData`, an evaluation output as :class:`EvalData`.

    Raises:
        NotViewableError: it is neither.
    """
    p = Path(path)
    if not p.is_dir():
        raise NotViewableError(p, "no such folder")
    if (p / CONFIG).is_file():
        return RunData(p)
    return EvalData(p)
