"""A run directory as a field's input (:func:`load_run`), and a field fitted to its images and
scored on held-out views from the simulator (:func:`fit_run`, ``arm-nbv fit RUN_DIR``).

The held-out views are drawn and captured as ``arm-nbv eval planners`` does
(:func:`arm_nbv.evaluation.planner_comparison.capture_test_views`): reachable hemisphere
views seeded by the test seed alone, so every run of the same robot and object, whichever
planner took it, is scored on the same views; never the run's own images. The arm holds
the camera, so it can reach into a held-out view too: the simulator's segmentation marks
its pixels (any full-resolution arm pixel marks the scored pixel it falls in), and they are
left out of PSNR and SSIM, as the fit leaves the arm's pixels of the run's images out.

:func:`fit_run` writes ``RUN_DIR/field/``: ``checkpoint.pt``, ``test/NNN.png`` (render |
ground truth), ``turntable.gif``, ``metrics.json``.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..camera import Intrinsics
from ..errors import AssetError
from ..scene import CameraConfig, recorded_camera
from ..recorder import arm_pixels  # the label rule of masks/NNN.png (0 the arm), kept in one place
from .config import FieldConfig

log = logging.getLogger(__name__)

__all__ = ["RunImages", "load_run", "arm_pixels", "turntable_poses", "FitReport", "fit_run"]

@dataclass(frozen=True, eq=False)
class RunImages:
    """What a fit needs of a run directory."""

    images: np.ndarray
    """``(N, H, W, 3)`` float32 in [0, 1]."""
    camera_to_world: np.ndarray
    """``(N, 4, 4)`` OpenCV axes [m]."""
    depth: np.ndarray | None
    """``(N, H, W)`` along the optical axis [m] (0 = none), or None without ``depth/``."""
    valid: np.ndarray
    """``(N, H, W)`` bool: not the arm (all True without ``masks/``)."""
    intrinsics: Intrinsics
    robot: str
    object: str
    object_center: np.ndarray
    """``(3,)`` [m]."""
    object_radius: float
    """[m]."""
    camera: CameraConfig
    """The run's wrist camera (``config.yaml``'s ``camera``; the shipped camera's values for
    a run that records none): its image, its clipping planes."""
    masked: bool
    """Whether ``masks/`` was read."""


def load_run(run_dir: str | Path) -> RunImages:
    """Read the images, poses, depth and masks of a run directory.

    Raises:
        AssetError: not a run directory, or one without any captured image.
    """
    from ..recorder import RunRecorder, read_depth, read_image

    root = Path(run_dir)
    if not RunRecorder.holds_run(root):
        raise AssetError(root, "not a run directory (no config.yaml and steps.jsonl); make one with `arm-nbv run`")
    rec = RunRecorder(root)
    cfg = rec.read_config()
    steps = rec.read_steps()
    if not steps:
        raise AssetError(root, "the run has no captured image yet; run or resume it (`arm-nbv run --resume DIR`)")
    images, poses, depth, valid = [], [], [], []
    for s in steps:
        path = root / s.image
        if not path.is_file():
            raise AssetError(path, f"image of step {s.step} is missing; the run directory is incomplete")
        images.append(read_image(path))
        poses.append(np.asarray(s.camera_to_world, float))
        d = root / s.depth
        depth.append(read_depth(d) if d.is_file() else None)
        valid.append(_valid_pixels(root, path, images[-1].shape[:2]))
    masked = (root / "masks").is_dir()
    if not any(v.any() for v in valid):
        raise AssetError(root / "masks", "every pixel of every image is the arm's; there is nothing to fit")
    intrinsics = Intrinsics(**cfg["intrinsics"])
    camera = recorded_camera(cfg, str(root / "config.yaml")) or CameraConfig()
    return RunImages(np.stack(images), np.stack(poses),
                     None if any(d is None for d in depth) else np.stack(depth), np.stack(valid), intrinsics,
                     cfg["mission"]["robot"], cfg["mission"]["object"], np.asarray(cfg["object_center"], float),
                     float(cfg["object_radius"]), camera, masked)


def _valid_pixels(root: Path, image_path: Path, shape: tuple[int, int]) -> np.ndarray:
    import cv2

    mask_path = root / "masks" / image_path.name
    if not mask_path.is_file():
        return np.ones(shape, bool)
    mask = cv2.imread(str(mask_path), cv2.IMREAD_UNCHANGED)
    if mask is None or mask.shape[:2] != shape:
        raise AssetError(mask_path, f"not a label image of {shape[1]}×{shape[0]} px like its image")
    return ~arm_pixels(mask)


def turntable_poses(center: np.ndarray, radius: float, frames: int = 36, elevation_deg: float = 30.0) -> np.ndarray:
    """``(frames, 4, 4)`` cameras on a circle of ``radius`` [m] at ``elevation_deg`` about
    ``center``, looking at it."""
    from ..camera import look_at

    az = np.linspace(0.0, 2 * np.pi, frames, endpoint=False)
    el = np.radians(elevation_deg)
    eyes = np.asarray(center)[None] + radius * np.stack(
        [np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.full_like(az, np.sin(el))], -1)
    return np.stack([look_at(e, center) for e in eyes])


@dataclass(frozen=True)
class FitReport:
    """What :func:`fit_run` wrote and measured."""

    out: Path
    """The folder written: ``RUN_DIR/field``."""
    figures: dict
    """The means over the held-out views (``psnr``, ``ssim``) and the fit's settings and times."""
    rows: list[dict]
    """Seconds per stage: test views, fit, fit (processor time), render + score."""


def fit_run(run_dir: str | Path, run: RunImages, config: FieldConfig, test_views: int = 20, test_seed: int = 0,
            test_resolution: tuple[int, int] = (100, 100), gif: bool = True, progress: bool = False) -> FitReport:
    """Fit a field to the images of ``run`` (read from ``run_dir`` by :func:`load_run`), score
    it on ``test_views`` held-out views of ``test_resolution`` (h, w) [px] drawn with
    ``test_seed``, and write ``run_dir/field/`` (see the module docstring); the turntable
    GIF only with ``gif``, a progress bar of the fit only with ``progress``."""
    import cv2

    from ..evaluation.planner_comparison import capture_test_views
    from ..recorder import atomic_write_bytes, atomic_write_text, image_to_uint8, side_by_side
    from ..robot import Robot
    from ..scene import load_scene
    from .fit import fit, score

    out = Path(run_dir) / "field"
    t0 = time.perf_counter()
    scene = load_scene(run.object)
    test = capture_test_views(Robot(run.robot), scene, run.camera, test_seed, test_views,
                              tuple(test_resolution))  # held out from the run's own camera
    t_test = time.perf_counter() - t0
    fitted = fit(run.images, run.camera_to_world, run.intrinsics, run.object_center,
                 config.inner_scale * run.object_radius, config, valid=run.valid, depth=run.depth, near=run.camera.near,
                 far=run.camera.far, progress=progress)
    fitted.save(out / "checkpoint.pt")
    t1 = time.perf_counter()
    p, s, rendered = score(fitted, test.camera_to_world, test.rgb, run.intrinsics, test.arm_mask)
    for k, (r, g) in enumerate(zip(rendered, test.rgb)):
        ok, png = cv2.imencode(".png", side_by_side(image_to_uint8(r), image_to_uint8(g))[..., ::-1])
        atomic_write_bytes(out / "test" / f"{k:03d}.png", png.tobytes())
    if gif:
        import imageio.v2 as imageio
        import io

        h, w = test_resolution
        poses = turntable_poses(run.object_center, scene.hemisphere.radius)
        frames, _ = fitted.render(poses, run.intrinsics.scaled(w, h))
        buf = io.BytesIO()
        imageio.mimsave(buf, list(image_to_uint8(frames)), format="GIF", duration=100, loop=0)
        atomic_write_bytes(out / "turntable.gif", buf.getvalue())
    t_render = time.perf_counter() - t1
    figures = {"psnr": float(np.nanmean(p)), "ssim": float(np.nanmean(s)), "psnr_min": float(np.nanmin(p)),
               "images": len(run.images), "arm_masked": run.masked, "depth": config.depth_weight > 0,
               "test_arm_fraction": round(float(test.arm_mask.mean()), 5),
               "test_views": len(p), "test_seed": test_seed, "test_views_sha": test.digest,
               "iterations": fitted.iterations, "fit_s": round(fitted.seconds, 1),
               "fit_cpu_s": round(fitted.cpu_seconds, 1), "grid": fitted.field.resolution}
    atomic_write_text(out / "metrics.json", json.dumps({**figures, "psnr_views": [round(float(x), 4) for x in p],
                                                        "ssim_views": [round(float(x), 5) for x in s],
                                                        "config": asdict(config)}, indent=1) + "\n")
    rows = [{"stage": "test views", "s": round(t_test, 1)}, {"stage": "fit", "s": round(fitted.seconds, 1)},
            {"stage": "fit (processor time)", "s": round(fitted.cpu_seconds, 1)},
            {"stage": "render + score", "s": round(t_render, 1)}]
    return FitReport(out, figures, rows)
