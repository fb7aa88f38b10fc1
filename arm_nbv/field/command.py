"""``arm-nbv fit RUN_DIR``: fit a voxel field to a run's images and score it on held-out
views from the simulator.

The held-out views are drawn and captured as ``arm-nbv eval planners`` does
(:func:`arm_nbv.evaluation.planner_comparison.capture_test_views`): reachable hemisphere
views seeded by ``--test-seed`` alone, so every run of the same robot and object, whichever
planner took it, is scored on the same views; never the run's own images.

Writes ``RUN_DIR/field/``: ``checkpoint.pt``, ``test/NNN.png`` (render | ground truth),
``turntable.gif``, ``metrics.json``; the last line printed is JSON with ``psnr`` and
``ssim`` (means over the held-out views).
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from ..camera import Intrinsics
from ..errors import AssetError, ConfigError
from .config import FieldConfig

log = logging.getLogger(__name__)

__all__ = ["RunImages", "load_run", "arm_pixels", "turntable_poses", "add_arguments", "main"]

ARM_LABEL = 0
"""Value of the arm's pixels in ``masks/NNN.png`` (8-bit grey: 0 the arm, 128 the rest of
the scene, 255 the object; nerfstudio's ``mask_path`` convention, where 0 is left out)."""
DEPTH_WEIGHT = 0.1
"""``depth_weight`` that ``--depth`` sets."""


def arm_pixels(mask: np.ndarray) -> np.ndarray:
    """``(H, W)`` bool: the arm's pixels of a label image ``masks/NNN.png`` as read by
    OpenCV (``(H, W)`` or ``(H, W, C)``; labels in the first channel)."""
    mask = np.asarray(mask)
    return (mask[..., 0] if mask.ndim == 3 else mask) == ARM_LABEL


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
    near: float
    far: float
    """The camera's clipping planes [m]."""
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
    cam = cfg.get("camera", {})
    return RunImages(np.stack(images), np.stack(poses),
                     None if any(d is None for d in depth) else np.stack(depth), np.stack(valid), intrinsics,
                     cfg["mission"]["robot"], cfg["mission"]["object"], np.asarray(cfg["object_center"], float),
                     float(cfg["object_radius"]), float(cam.get("near", 0.02)), float(cam.get("far", 3.0)), masked)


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


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.ArgumentDefaultsHelpFormatter
    parser.description = ("Fit a voxel-grid radiance field to a run's images on the CPU (leaving out the arm's "
                          "pixels where masks/ exists) and score it by PSNR/SSIM on held-out views captured from the "
                          "simulator; writes RUN_DIR/field/ (checkpoint, renders, turntable GIF); the last line is "
                          "JSON.")
    d = FieldConfig()
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a run directory written by `arm-nbv run`")
    parser.add_argument("--iterations", type=int, default=d.iterations, help="optimisation steps")
    parser.add_argument("--minutes", type=float, default=None, help="wall-clock budget [min] (whichever comes first)")
    parser.add_argument("--seed", type=int, default=d.seed, help="seeds the ray batches and the sample jitter")
    parser.add_argument("--depth", action="store_true", help="add the simulator's depth as supervision")
    parser.add_argument("--test-views", type=int, default=20, help="held-out views from the simulator")
    parser.add_argument("--test-seed", type=int, default=0, help="seeds the held-out views (keep it to compare runs)")
    parser.add_argument("--test-resolution", type=int, nargs=2, default=(100, 100), metavar=("H", "W"),
                        help="resolution [px] at which held-out views are rendered and scored")
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    parser.add_argument("--no-gif", action="store_true", help="do not write turntable.gif")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args: argparse.Namespace) -> int:
    import cv2
    import torch

    from ..bench._report import emit
    from ..evaluation.planner_comparison import capture_test_views
    from ..recorder import atomic_write_bytes, atomic_write_text, image_to_uint8, side_by_side
    from ..robot import Robot
    from ..scene import load_camera_config, load_scene
    from .fit import fit, score

    for name in ("iterations", "test_views", "threads"):
        if getattr(args, name) < 1:
            raise ConfigError("command line", f"--{name.replace('_', '-')}", f"must be at least 1, got {getattr(args, name)}")
    if args.minutes is not None and not args.minutes > 0:
        raise ConfigError("command line", "--minutes", f"must be positive, got {args.minutes}")
    torch.set_num_threads(args.threads)
    config = replace(FieldConfig(), iterations=args.iterations, minutes=args.minutes, seed=args.seed,
                     depth_weight=DEPTH_WEIGHT if args.depth else 0.0)
    run = load_run(args.run_dir)
    if args.depth and run.depth is None:
        raise AssetError(args.run_dir, "--depth needs depth/NNN.png for every image; this run has none")
    out = Path(args.run_dir) / "field"
    t0 = time.perf_counter()
    scene = load_scene(run.object)
    test = capture_test_views(Robot(run.robot), scene, load_camera_config(), args.test_seed, args.test_views,
                              tuple(args.test_resolution))
    t_test = time.perf_counter() - t0
    fitted = fit(run.images, run.camera_to_world, run.intrinsics, run.object_center,
                 config.inner_scale * run.object_radius, config, valid=run.valid, depth=run.depth, near=run.near,
                 far=run.far, progress=not args.no_progress)
    fitted.save(out / "checkpoint.pt")
    t1 = time.perf_counter()
    p, s, rendered = score(fitted, test.camera_to_world, test.rgb, run.intrinsics)
    for k, (r, g) in enumerate(zip(rendered, test.rgb)):
        ok, png = cv2.imencode(".png", side_by_side(image_to_uint8(r), image_to_uint8(g))[..., ::-1])
        atomic_write_bytes(out / "test" / f"{k:03d}.png", png.tobytes())
    if not args.no_gif:
        import imageio.v2 as imageio
        import io

        h, w = args.test_resolution
        poses = turntable_poses(run.object_center, scene.hemisphere.radius)
        frames, _ = fitted.render(poses, run.intrinsics.scaled(w, h))
        buf = io.BytesIO()
        imageio.mimsave(buf, list(image_to_uint8(frames)), format="GIF", duration=100, loop=0)
        atomic_write_bytes(out / "turntable.gif", buf.getvalue())
    t_render = time.perf_counter() - t1
    figures = {"psnr": float(np.mean(p)), "ssim": float(np.mean(s)), "psnr_min": float(np.min(p)),
               "images": len(run.images), "arm_masked": run.masked, "depth": bool(args.depth),
               "test_views": len(p), "test_seed": args.test_seed, "test_views_sha": test.digest,
               "iterations": fitted.iterations, "fit_s": round(fitted.seconds, 1),
               "fit_cpu_s": round(fitted.cpu_seconds, 1), "grid": fitted.field.resolution}
    atomic_write_text(out / "metrics.json", json.dumps({**figures, "psnr_views": [round(float(x), 4) for x in p],
                                                        "ssim_views": [round(float(x), 5) for x in s],
                                                        "config": asdict(config)}, indent=1) + "\n")
    rows = [{"stage": "test views", "s": round(t_test, 1)}, {"stage": "fit", "s": round(fitted.seconds, 1)},
            {"stage": "fit (processor time)", "s": round(fitted.cpu_seconds, 1)},
            {"stage": "render + score", "s": round(t_render, 1)}]
    print(f"wrote {out}/: checkpoint.pt, test/, {'' if args.no_gif else 'turntable.gif, '}metrics.json")
    emit(rows, figures, title=f"field fitted to {len(run.images)} images of {args.run_dir}")
    return 0
