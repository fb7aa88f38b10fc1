"""PSNR / SSIM against computations written independently of scikit-image."""

import math

import cv2
import numpy as np
import pytest

from arm_nbv.evaluation.metrics import psnr, psnr_ssim_batch, ssim


def _image_pair():
    """A textured image and a degraded copy (blur + noise + shift of brightness)."""
    rng = np.random.default_rng(7)
    h, w = 48, 64
    v, u = np.mgrid[0:h, 0:w]
    base = np.stack([0.5 + 0.4 * np.sin(u / 5.0), 0.5 + 0.4 * np.cos(v / 7.0), (u + v) / (h + w)], -1)
    base += 0.05 * rng.standard_normal(base.shape)
    gt = np.clip(base, 0, 1).astype(np.float32)
    degraded = cv2.GaussianBlur(gt, (5, 5), 1.2) + 0.03 * rng.standard_normal(gt.shape).astype(np.float32) + 0.02
    return np.clip(degraded, 0, 1).astype(np.float32), gt


def _ssim_reference(x: np.ndarray, y: np.ndarray) -> float:
    """Wang et al. (2004) SSIM with a 7×7 uniform window and sample (co)variances,
    written with OpenCV box filters; mean over the valid (un-padded) pixels and channels."""
    x = x.astype(np.float64)
    y = y.astype(np.float64)
    win, n = 7, 49
    c1, c2 = (0.01 * 1.0) ** 2, (0.03 * 1.0) ** 2
    values = []
    for c in range(x.shape[2]):
        a, b = x[..., c], y[..., c]

        def box(img):
            return cv2.boxFilter(img, cv2.CV_64F, (win, win), normalize=True, borderType=cv2.BORDER_REFLECT)

        mu_a, mu_b = box(a), box(b)
        cov_norm = n / (n - 1.0)
        var_a = cov_norm * (box(a * a) - mu_a**2)
        var_b = cov_norm * (box(b * b) - mu_b**2)
        cov = cov_norm * (box(a * b) - mu_a * mu_b)
        s = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a**2 + mu_b**2 + c1) * (var_a + var_b + c2))
        pad = (win - 1) // 2
        values.append(s[pad:-pad, pad:-pad].mean())
    return float(np.mean(values))


def test_psnr_matches_opencv_and_the_formula():
    rendered, gt = _image_pair()
    mse = np.mean((rendered.astype(np.float64) - gt) ** 2)
    assert psnr(rendered, gt) == pytest.approx(10 * math.log10(1.0 / mse), abs=1e-9)
    assert psnr(rendered, gt) == pytest.approx(cv2.PSNR(rendered.astype(np.float64), gt.astype(np.float64), 1.0), abs=1e-6)
    assert psnr(gt, gt) == math.inf


def test_ssim_matches_an_independent_implementation():
    rendered, gt = _image_pair()
    expected = _ssim_reference(rendered, gt)
    assert 0.3 < expected < 0.99  # a pair that is neither identical nor unrelated
    assert ssim(rendered, gt) == pytest.approx(expected, abs=1e-6)
    assert ssim(gt, gt) == pytest.approx(1.0)


def test_ssim_falls_with_degradation():
    rendered, gt = _image_pair()
    worse = np.clip(rendered + 0.15 * np.random.default_rng(1).standard_normal(rendered.shape), 0, 1)
    assert ssim(worse, gt) < ssim(rendered, gt)
    assert psnr(worse, gt) < psnr(rendered, gt)


def test_batch_and_shape_errors():
    rendered, gt = _image_pair()
    p, s = psnr_ssim_batch(np.stack([rendered, gt]), np.stack([gt, gt]))
    assert p[0] == pytest.approx(psnr(rendered, gt)) and p[1] == math.inf
    assert s[0] == pytest.approx(ssim(rendered, gt)) and s[1] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="same shape"):
        psnr(rendered, gt[:-1])
    with pytest.raises(ValueError, match="7×7"):
        ssim(rendered[:5, :5], gt[:5, :5])


def test_masked_metrics_count_only_the_masked_pixels():
    rendered, gt = _image_pair()
    h, w = gt.shape[:2]
    everything = np.ones((h, w), bool)
    assert psnr(rendered, gt, mask=everything) == pytest.approx(psnr(rendered, gt), abs=1e-9)
    assert ssim(rendered, gt, mask=everything) == pytest.approx(ssim(rendered, gt), abs=1e-9)
    # an "arm" pasted over the right third of the ground truth: masked out, the metrics are
    # those of the left part alone
    arm = np.zeros((h, w), bool)
    arm[:, 2 * w // 3:] = True
    with_arm = gt.copy()
    with_arm[arm] = 1.0
    left = ~arm
    mse = float(np.mean((rendered[left].astype(float) - gt[left]) ** 2))
    assert psnr(rendered, with_arm, mask=left) == pytest.approx(10 * math.log10(1 / mse), abs=1e-9)
    assert psnr(rendered, with_arm) < psnr(rendered, with_arm, mask=left) - 3
    # SSIM over the windows wholly left of the arm: the reference's map on those pixels
    cols = slice(3, 2 * w // 3 - 3)
    s_left = ssim(rendered[:, : 2 * w // 3], gt[:, : 2 * w // 3])
    assert ssim(rendered, with_arm, mask=left) == pytest.approx(_ssim_reference_cols(rendered, gt, cols), abs=1e-6)
    assert abs(ssim(rendered, with_arm, mask=left) - s_left) < 0.02
    p, s = psnr_ssim_batch(np.stack([rendered] * 2), np.stack([with_arm] * 2), masks=np.stack([left, everything]))
    assert p[0] > p[1] and s[0] > s[1]
    with pytest.raises(ValueError, match="no pixel"):
        psnr(rendered, gt, mask=np.zeros((h, w), bool))


def _ssim_reference_cols(x, y, cols) -> float:
    """The reference SSIM map's mean over the rows inside the border and the given columns."""
    x, y = x.astype(np.float64), y.astype(np.float64)
    c1, c2, n = 0.01**2, 0.03**2, 49
    maps = []
    for c in range(3):
        a, b = x[..., c], y[..., c]

        def box(img):
            return cv2.boxFilter(img, cv2.CV_64F, (7, 7), normalize=True, borderType=cv2.BORDER_REFLECT)

        mu_a, mu_b = box(a), box(b)
        k = n / (n - 1.0)
        var_a, var_b, cov = k * (box(a * a) - mu_a**2), k * (box(b * b) - mu_b**2), k * (box(a * b) - mu_a * mu_b)
        maps.append(((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a**2 + mu_b**2 + c1) * (var_a + var_b + c2)))
    return float(np.mean(np.mean(maps, 0)[3:-3, cols]))


def test_a_view_the_arm_fills_has_no_metrics():
    rendered, gt = _image_pair()
    masks = np.stack([np.ones(gt.shape[:2], bool), np.zeros(gt.shape[:2], bool)])
    p, s = psnr_ssim_batch(np.stack([rendered] * 2), np.stack([gt] * 2), masks=masks)
    assert np.isfinite(p[0]) and np.isfinite(s[0]) and np.isnan(p[1]) and np.isnan(s[1])
