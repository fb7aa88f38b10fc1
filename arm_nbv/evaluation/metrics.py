"""Image-quality metrics of rendered views: PSNR and SSIM.

Both take float images in [0, 1] of shape ``(H, W, 3)`` (or ``(H, W)``), rendered and
ground truth at the same resolution. SSIM is scikit-image's
:func:`~skimage.metrics.structural_similarity` (Wang et al. 2004, its default 7×7
uniform window, sample covariance, K1 = 0.01, K2 = 0.03), averaged over the colour
channels, with ``data_range = 1`` — the implementation NeRF-family papers report.

Both take an optional ``mask`` ``(H, W)`` of the pixels to count (true) — false on the
arm in a wrist-camera image, which no renderer of the scene should be asked to draw.
PSNR is then taken over the counted pixels' squared errors; SSIM is averaged over the
pixels whose whole 7×7 window is counted (a window that reaches an arm pixel compares
the arm too), within the border scikit-image leaves out.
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


def _check_mask(mask, shape) -> np.ndarray | None:
    if mask is None:
        return None
    m = np.asarray(mask, bool)
    if m.shape != tuple(shape[:2]):
        raise ValueError(f"mask {m.shape} must be the image's (H, W) = {tuple(shape[:2])}")
    if not m.any():
        raise ValueError("the mask leaves no pixel to compare")
    return m


def psnr(rendered: np.ndarray, ground_truth: np.ndarray, data_range: float = 1.0, mask: np.ndarray | None = None) -> float:
    """Peak signal-to-noise ratio [dB]: ``10 log10(data_range² / MSE)``; ``inf`` if equal.
    With ``mask`` ``(H, W)`` the MSE is over its true pixels only."""
    a, b = _check_pair(rendered, ground_truth)
    m = _check_mask(mask, a.shape)
    err = (a - b) ** 2
    mse = float(np.mean(err if m is None else err[m]))
    if mse == 0.0:
        return math.inf
    return 10.0 * math.log10(data_range**2 / mse)


def ssim(rendered: np.ndarray, ground_truth: np.ndarray, data_range: float = 1.0, mask: np.ndarray | None = None) -> float:
    """Structural similarity (scikit-image, mean over pixels and channels), in [-1, 1].
    With ``mask`` ``(H, W)`` the mean is over the pixels whose 7×7 window lies wholly in
    its true pixels (``nan`` when there is none)."""
    from skimage.metrics import structural_similarity

    a, b = _check_pair(rendered, ground_truth)
    if min(a.shape[:2]) < 7:
        raise ValueError(f"SSIM needs images of at least 7×7 pixels (its window), got {a.shape[:2]}")
    m = _check_mask(mask, a.shape)
    channel_axis = -1 if a.ndim == 3 else None
    if m is None:
        return float(structural_similarity(a, b, channel_axis=channel_axis, data_range=data_range))
    from scipy.ndimage import binary_erosion

    _, full = structural_similarity(a, b, channel_axis=channel_axis, data_range=data_range, full=True)
    pad = 3  # the window's half width, which scikit-image's own mean leaves out at the border
    inner = np.zeros_like(m)
    inner[pad:-pad, pad:-pad] = True
    valid = binary_erosion(m, structure=np.ones((7, 7), bool), border_value=1) & inner
    if not valid.any():
        return math.nan
    per_pixel = full.mean(-1) if full.ndim == 3 else full
    return float(per_pixel[valid].mean())


def psnr_ssim_batch(rendered: np.ndarray, ground_truth: np.ndarray,
                    masks: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """PSNR [dB] and SSIM of each view of a batch ``(M, H, W, 3)``; returns two ``(M,)``
    arrays. ``masks`` ``(M, H, W)``: the pixels to count in each view (see :func:`psnr`);
    a view with none gets ``nan`` for both."""
    rendered = np.asarray(rendered)
    ground_truth = np.asarray(ground_truth)
    if rendered.shape != ground_truth.shape or rendered.ndim != 4:
        raise ValueError(f"expected two (M, H, W, 3) batches of the same shape, got {rendered.shape} and {ground_truth.shape}")
    ms = [None] * len(rendered) if masks is None else list(np.asarray(masks, bool))
    if len(ms) != len(rendered):
        raise ValueError(f"{len(ms)} masks for {len(rendered)} views")
    empty = [m is not None and not m.any() for m in ms]  # the arm fills the view: nothing to compare
    p = np.array([math.nan if e else psnr(r, g, mask=m) for r, g, m, e in zip(rendered, ground_truth, ms, empty)])
    s = np.array([math.nan if e else ssim(r, g, mask=m) for r, g, m, e in zip(rendered, ground_truth, ms, empty)])
    return p, s
