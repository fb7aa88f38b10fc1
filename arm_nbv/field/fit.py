"""Fitting a :class:`~arm_nbv.field.voxel_field.VoxelField` to posed images, rendering it,
and scoring it on held-out views.

The fit minimises, over the grid and the background colour, the mean squared error
between rendered and observed colour of random batches of rays (pixels the caller marks
invalid, such as the arm's, are never drawn), plus ``opacity_weight`` times the rays' mean
optical depth ``Σ σ_i δ_i`` (an L1 prior: of the densities that explain the images, the
least; without it a dozen views leave a fog whose colours fit each view alone), plus
``tv_weight`` times the total variation of the raw density at random voxels (squared
differences with the +x, +y, +z neighbours), plus optionally an L1 term on the expected
distance where the simulator's depth is known. Vertices fewer than ``min_views`` cameras
see start empty. Adam's step size decays exponentially from ``learning_rate`` to
``final_learning_rate``; the grid grows coarse to fine at the ``grow_at`` fractions of the
fit, and after ``skip_after`` the samples in empty voxels are skipped.
"""

from __future__ import annotations

import io
import logging
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ..camera import Intrinsics, project
from ..errors import CheckpointError
from ..evaluation.metrics import psnr_ssim_batch
from ..recorder import atomic_write_bytes
from .config import FieldConfig
from .rendering import camera_rays, render_rays
from .voxel_field import VoxelField, uncontract

log = logging.getLogger(__name__)

__all__ = ["FittedField", "fit", "score", "fit_and_score", "CHECKPOINT_FORMAT"]

CHECKPOINT_FORMAT = "arm-nbv voxel field"
CHECKPOINT_VERSION = 1
OCCUPANCY_EVERY = 50  # [steps]
TV_VOXELS = 20_000  # random voxels per step for the total variation term
RENDER_CHUNK = 8192  # [rays]


@dataclass
class FittedField:
    """A fitted field with the frame it lives in."""

    field: VoxelField
    center: np.ndarray
    """``(3,)`` centre of the unit cube [m] (world frame)."""
    half_size: float
    """Half-size of the unit cube [m]."""
    near: float
    """Near plane [m]."""
    far: float
    """Far plane [m]."""
    config: FieldConfig
    iterations: int = 0
    """Steps the fit took."""
    seconds: float = 0.0
    """Its wall-clock time [s]."""
    cpu_seconds: float = 0.0
    """The processor time it took [s] (below ``seconds`` on a machine shared with others)."""

    @torch.no_grad()
    def render(self, camera_to_world: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
        """Colour ``(N, H, W, 3)`` in [0, 1] and depth along the optical axis ``(N, H, W)`` [m]
        seen from ``(N, 4, 4)`` OpenCV-axes poses."""
        camera_to_world = np.asarray(camera_to_world, float).reshape(-1, 4, 4)
        o, d, stretch = camera_rays(camera_to_world, intrinsics, self.center, self.half_size)
        shape = o.shape[:3]
        o, d = torch.from_numpy(o.reshape(-1, 3)), torch.from_numpy(d.reshape(-1, 3))
        colour, depth = [], []
        for k in range(0, len(o), RENDER_CHUNK):
            out = render_rays(self.field, o[k:k + RENDER_CHUNK], d[k:k + RENDER_CHUNK], self.near / self.half_size,
                              self.far / self.half_size, self.config.inner_samples, self.config.outer_samples)
            colour.append(out["colour"])
            depth.append(out["depth"])
        rgb = torch.cat(colour).clamp(0, 1).numpy().reshape(*shape, 3)
        depth = torch.cat(depth).numpy().reshape(shape) * self.half_size / stretch
        return rgb, depth

    def save(self, path: str | Path) -> Path:
        """Write the checkpoint (a torch file) atomically."""
        buf = io.BytesIO()
        torch.save({"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION, "field": self.field.state(),
                    "center": [float(c) for c in self.center], "half_size": float(self.half_size),
                    "near": float(self.near), "far": float(self.far), "config": asdict(self.config),
                    "iterations": int(self.iterations), "seconds": float(self.seconds),
                    "cpu_seconds": float(self.cpu_seconds)}, buf)
        return atomic_write_bytes(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> "FittedField":
        """Read a checkpoint written by :meth:`save`.

        Raises:
            CheckpointError: the file is missing, not a torch file, or not a field checkpoint.
        """
        path = Path(path)
        if not path.is_file():
            raise CheckpointError(f"{path}: no such field checkpoint; write one with `arm-nbv fit RUN_DIR`")
        try:
            data = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # noqa: BLE001 - torch raises many kinds on a damaged file
            raise CheckpointError(f"{path}: not a readable torch checkpoint ({type(exc).__name__}); "
                                  "write it again with `arm-nbv fit RUN_DIR`") from None
        if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
            raise CheckpointError(f"{path}: not a voxel-field checkpoint (expected format '{CHECKPOINT_FORMAT}'); "
                                  "the network's checkpoints are read by --model, fields by `arm-nbv fit`")
        if data.get("version") != CHECKPOINT_VERSION:
            raise CheckpointError(f"{path}: field checkpoint version {data.get('version')}, this arm-nbv reads "
                                  f"version {CHECKPOINT_VERSION}; fit it again")
        try:
            state = data["field"]
            r = int(state["resolution"])
            if tuple(state["grid"].shape) != (r**3, 4) or tuple(state["occupied"].shape) != (r**3,):
                raise ValueError("grid shape")
            config = FieldConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in data["config"].items()})
            return cls(VoxelField.from_state(state), np.asarray(data["center"], float), float(data["half_size"]),
                       float(data["near"]), float(data["far"]), config, int(data["iterations"]),
                       float(data["seconds"]), float(data["cpu_seconds"]))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise CheckpointError(f"{path}: a damaged field checkpoint ({type(exc).__name__}: {exc}); "
                                  "fit it again") from None


def fit(images: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics, center: np.ndarray,
        half_size: float, config: FieldConfig = FieldConfig(), valid: np.ndarray | None = None,
        depth: np.ndarray | None = None, near: float = 0.02, far: float = 3.0,
        progress: bool = False) -> FittedField:
    """Fit a field to ``images`` ``(N, H, W, 3)`` in [0, 1] seen from ``camera_to_world``
    ``(N, 4, 4)`` (OpenCV axes, [m]).

    Args:
        center, half_size: the unit cube [m] the field resolves finest (the object).
        valid: ``(N, H, W)`` bool, the pixels to fit (default all); the arm's are left out.
        depth: ``(N, H, W)`` depth along the optical axis [m] (0 = none), used when
            ``config.depth_weight > 0``.
        near, far: the camera's clipping planes [m].
    """
    images = np.asarray(images, np.float32)
    n, h, w = images.shape[:3]
    if intrinsics.width != w or intrinsics.height != h:
        intrinsics = intrinsics.scaled(w, h)
    o, d, stretch = camera_rays(np.asarray(camera_to_world, float), intrinsics, np.asarray(center, float), half_size)
    keep = np.ones((n, h, w), bool) if valid is None else np.asarray(valid, bool)
    if not keep.any():
        raise ValueError("no valid pixel to fit")
    idx = np.flatnonzero(keep)
    origins = torch.from_numpy(o.reshape(-1, 3)[idx])
    dirs = torch.from_numpy(d.reshape(-1, 3)[idx])
    target = torch.from_numpy(images.reshape(-1, 3)[idx])
    use_depth = config.depth_weight > 0 and depth is not None
    if use_depth:
        target_t = torch.from_numpy((np.asarray(depth, np.float32) * stretch).reshape(-1)[idx] / half_size)
    near_u, far_u = near / half_size, far / half_size

    gen = torch.Generator().manual_seed(int(config.seed))
    field = VoxelField(config.resolutions[0], config.alpha_init * (config.resolutions[-1] - 1)
                       / (config.resolutions[0] - 1))
    if config.mean_colour_init:
        field.fill_colour(target.mean(0))
    field.empty_out(_unseen_vertices(field, camera_to_world, intrinsics, center, half_size, near, config.min_views))
    stage = 0

    def optimizer(f: VoxelField) -> torch.optim.Adam:
        return torch.optim.Adam(f.parameters(), lr=config.learning_rate, betas=(0.9, 0.99), fused=True)

    opt = optimizer(field)
    budget_s = None if config.minutes is None else 60.0 * config.minutes
    t0, c0 = time.perf_counter(), time.process_time()
    bar = None
    if progress:
        bar = tqdm(total=config.iterations, desc="field", unit="it", leave=False)
    step = 0
    skipping = False
    while step < config.iterations:
        elapsed = time.perf_counter() - t0
        if budget_s is not None and elapsed >= budget_s:
            break
        done = max(step / config.iterations, 0.0 if budget_s is None else elapsed / budget_s)
        while stage + 1 < len(config.resolutions) and done >= config.grow_at[stage]:
            stage += 1
            field = field.grown(config.resolutions[stage])
            opt = optimizer(field)
            skipping = False
        if done >= config.skip_after and (not skipping or step % OCCUPANCY_EVERY == 0):
            field.update_occupancy(config.skip_threshold)
            skipping = True
        lr = config.learning_rate * (config.final_learning_rate / config.learning_rate) ** done
        for group in opt.param_groups:
            group["lr"] = lr

        batch = torch.randint(len(origins), (config.rays_per_batch,), generator=gen)
        out = render_rays(field, origins[batch], dirs[batch], near_u, far_u, config.inner_samples,
                          config.outer_samples, generator=gen, skip_empty=skipping)
        loss = torch.mean((out["colour"] - target[batch]) ** 2)
        mse = float(loss.detach())
        if use_depth:
            t_gt = target_t[batch]
            has = t_gt > 0
            if bool(has.any()):
                loss = loss + config.depth_weight * torch.mean((out["depth"][has] - t_gt[has]).abs())
        if config.opacity_weight > 0:
            loss = loss + config.opacity_weight * out["optical_depth"].mean()
        if config.tv_weight > 0:
            loss = loss + config.tv_weight * _density_tv(field, gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        step += 1
        if bar is not None:
            bar.update(1)
            if step % 25 == 0:
                bar.set_postfix(psnr=f"{-10 * np.log10(max(mse, 1e-10)):.1f}", grid=field.resolution,
                                occupied=f"{float(field.occupied.float().mean()):.2f}")
    if bar is not None:
        bar.close()
    seconds, cpu_seconds = time.perf_counter() - t0, time.process_time() - c0
    field.update_occupancy(config.skip_threshold)
    log.info("field fitted: %d steps in %.1f s, grid %d³, %.1f%% occupied", step, seconds, field.resolution,
             100 * float(field.occupied.float().mean()))
    return FittedField(field, np.asarray(center, float), float(half_size), float(near), float(far), config, step,
                       seconds, cpu_seconds)


def _unseen_vertices(field: VoxelField, camera_to_world: np.ndarray, intrinsics: Intrinsics, center: np.ndarray,
                     half_size: float, near: float, min_views: int = 1) -> torch.Tensor:
    """Indices of the vertices fewer than ``min_views`` training cameras see (inside the
    image, beyond the near plane): too little constrains them, so they start, and stay,
    empty."""
    x = uncontract(field.vertices()).double().numpy() * half_size + np.asarray(center, float)
    seen = np.zeros(len(x), np.int32)
    for T in np.asarray(camera_to_world, float):
        uv, z = project(x, T, intrinsics)
        with np.errstate(invalid="ignore"):
            seen += (z > near) & (uv[:, 0] >= 0) & (uv[:, 0] <= intrinsics.width) & (uv[:, 1] >= 0) & \
                (uv[:, 1] <= intrinsics.height)
    return torch.from_numpy(np.flatnonzero(seen < min_views))


def _density_tv(field: VoxelField, gen: torch.Generator) -> torch.Tensor:
    """Mean squared difference of the raw density between random voxels and their +x, +y
    and +z neighbours."""
    r = field.resolution
    ijk = torch.randint(r - 1, (TV_VOXELS, 3), generator=gen)
    i = (ijk[:, 0] * r + ijk[:, 1]) * r + ijk[:, 2]
    s = field.grid[:, 0]
    centre = s[i]
    return ((s[i + r * r] - centre) ** 2 + (s[i + r] - centre) ** 2 + (s[i + 1] - centre) ** 2).mean()


def score(fitted: FittedField, camera_to_world: np.ndarray, rgb: np.ndarray, intrinsics: Intrinsics,
          arm_mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PSNR [dB] ``(T,)``, SSIM ``(T,)`` and the renders ``(T, h, w, 3)`` of views
    ``camera_to_world`` ``(T, 4, 4)`` against their images ``rgb`` ``(T, h, w, 3)``;
    ``intrinsics`` is the camera at any resolution (it is scaled to ``w × h``).

    ``arm_mask`` ``(T, h, w)`` bool marks the pixels of the arm in the images, which are
    left out of both metrics (the field holds the scene without the arm: the fit never
    sees the arm's pixels); SSIM then counts the pixels whose window misses the arm
    (:func:`arm_nbv.evaluation.metrics.ssim`). A view the arm covers wholly scores NaN.
    """
    h, w = rgb.shape[1:3]
    rendered, _ = fitted.render(camera_to_world, intrinsics.scaled(w, h))
    keep = None if arm_mask is None else ~np.asarray(arm_mask, bool)
    p, s = psnr_ssim_batch(rendered, np.asarray(rgb, np.float32), keep)
    return p, s, rendered


def fit_and_score(images: np.ndarray, camera_to_world: np.ndarray, intrinsics: Intrinsics,
                  test_camera_to_world: np.ndarray, test_rgb: np.ndarray, center: np.ndarray, half_size: float,
                  config: FieldConfig = FieldConfig(), seeds: tuple[int, ...] = (0,),
                  test_arm_mask: np.ndarray | None = None, **fit_options) -> dict:
    """Fit one field per seed in ``seeds`` and score each on the test views (their
    ``test_arm_mask`` pixels left out, see :func:`score`).

    Returns ``{"seeds": [...], "psnr": [[T values] per seed], "ssim": [...],
    "psnr_mean", "ssim_mean" (over seeds and views), "iterations", "seconds", "cpu_seconds": [...]}``.
    """
    out: dict = {"seeds": [], "psnr": [], "ssim": [], "iterations": [], "seconds": [], "cpu_seconds": []}
    for seed in seeds:
        fitted = fit(images, camera_to_world, intrinsics, center, half_size, replace(config, seed=int(seed)),
                     **fit_options)
        p, s, _ = score(fitted, test_camera_to_world, test_rgb, intrinsics, test_arm_mask)
        out["seeds"].append(int(seed))
        out["psnr"].append([round(float(x), 4) for x in p])
        out["ssim"].append([round(float(x), 5) for x in s])
        out["iterations"].append(fitted.iterations)
        out["seconds"].append(round(fitted.seconds, 2))
        out["cpu_seconds"].append(round(fitted.cpu_seconds, 2))
    out["psnr_mean"] = float(np.nanmean(out["psnr"]))
    out["ssim_mean"] = float(np.nanmean(out["ssim"]))
    return out
