"""Image-quality metrics of rendered views: PSNR and SSIM.

Both take float images in [0, 1] of shape ``(H, W, 3)`` (or ``(H, W)``), rendered and
ground truth at the same resolution. SSIM is scikit-image's
:func:`~skimage.metrics.structural_similarity` (Wang et al. 2004, its default 7×7
uniform window, sample covariance, K1 = 0.01, K2 = 0.03), averaged over the colour
channels, with ``data_range = 1`` — the implementation NeRF-family papers report.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["psnr", "ssim", "psnr_ssim_batch"]


def _check_pair(rendered: np.ndarray, ground_truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(rendered, dtype=np.float64)
    b = np.asarray(ground_truth, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"rendered image {a.shape} and ground truth {b.shape} must have the same shape")
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[-1] not in (1, 3, 4)):
        raise ValueError(f"expected an (H, W) or (H, W, C) image, got shape {a.shape}")
    return a, b


def psnr(rendered: np.ndarray, ground_truth: np.ndarray, data_range: float = 1.0) -> float:
    """Peak signal-to-noise ratio [dB]: ``10 log10(data_range² / MSE)``; ``inf`` if equal."""
    a, b = _check_pair(rendered, ground_truth)
    mse = float(np.mean((a - b) ** 2))
    if mse == 0.0:
        return math.inf
    return 10.0 * math.log10(data_range**2 / mse)


def ssim(rendered: np.ndarray, ground_truth: np.ndarray, data_range: float = 1.0) -> float:
    """Structural similarity (scikit-image, mean over pixels and channels), in [-1, 1]."""
    from skimage.metrics import structural_similarity

    a, b = _check_pair(rendered, ground_truth)
    if min(a.shape[:2]) < 7:
        raise ValueError(f"SSIM needs images of at least 7×7 pixels (its window), got {a.shape[:2]}")
    channel_axis = -1 if a.ndim == 3 else None
    return float(structural_similarity(a, b, channel_axis=channel_axis, data_range=data_range))


def psnr_ssim_batch(rendered: np.ndarray, ground_truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PSNR [dB] and SSIM of each view of a batch ``(M, H, W, 3)``; returns two ``(M,)`` arrays."""
    rendered = np.asarray(rendered)
    ground_truth = np.asarray(ground_truth)
    if rendered.shape != ground_truth.shape or rendered.ndim != 4:
        raise ValueError(f"expected two (M, H, W, 3) batches of the same shape, got {rendered.shape} and {ground_truth.shape}")
    p = np.array([psnr(r, g) for r, g in zip(rendered, ground_truth)])
    s = np.array([ssim(r, g) for r, g in zip(rendered, ground_truth)])
    return p, s
