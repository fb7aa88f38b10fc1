"""Uncertainty calibration on held-out objects (paper Sec. IV-B, Table I): ``arm-nbv eval calibration``.

Protocol, per test object: ``sets`` (100) test sets of 4 distinct random views, 3 as
references and 1 as the test view. For each test view the renderer predicts colour and
per-pixel uncertainty; the view's mean uncertainty and its MSE against the ground truth
give one pair, and the object's **SRCC** is Spearman's rank correlation over its pairs.
**AUSE**: pixels are removed in order of decreasing predicted uncertainty and, for the
oracle, of decreasing true error; after removing each fraction 0, 0.01, …, 1 the MSE of
the remaining pixels, divided by the full image's MSE, forms the two sparsification
curves; the area (trapezoid rule) between them is the view's AUSE, averaged over the
object's views. PSNR and SSIM of the renders are reported beside them.

Two trivial references on the same sets: the SRCC of "angular distance from the test
view to its nearest reference" as the uncertainty, and the PSNR of copying that nearest
reference as the render.

Output: a table (one row per object and a mean row) printed and written as CSV and
Markdown under ``--out``, then, as the last line, one JSON object with ``srcc_mean``,
``ause_mean``, ``psnr_mean``, ``ssim_mean`` (and the baselines') over the objects.
"""

from __future__ import annotations

import csv
import json
import logging
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from ..data import load_object
from ..errors import ArmNbvError
from ..views import angular_distance
from .metrics import psnr as psnr_fn
from .metrics import ssim as ssim_fn

log = logging.getLogger(__name__)

__all__ = ["sparsification_curve", "ause", "ObjectCalibration", "calibrate_object", "draw_test_sets",
           "render_test_sets", "downsized", "spearman", "calibrate_objects", "calibration_table", "write_calibration"]

FRACTIONS = np.linspace(0.0, 1.0, 101)
"""Removed fractions of the pixels: 0 to 1 in 1 % steps."""


def sparsification_curve(error: np.ndarray, order: np.ndarray, fractions: np.ndarray = FRACTIONS) -> np.ndarray:
    """Mean of ``error`` over the pixels left after removing the first ``f·P`` of ``order``,
    for each fraction ``f``, divided by the mean over all pixels (1 at f = 0, 0 at f = 1).

    Args:
        error: per-pixel error ``(P,)``.
        order: pixel indices ``(P,)`` in the order they are removed.
    """
    e = np.asarray(error, dtype=np.float64).ravel()[order]
    n = len(e)
    full = e.mean()
    if n == 0 or full <= 0.0:
        return np.zeros(len(fractions))
    tail = np.concatenate([np.cumsum(e[::-1])[::-1], [0.0]])  # tail[k] = sum of e[k:]
    k = np.clip(np.round(np.asarray(fractions) * n).astype(int), 0, n)
    remaining = np.where(k < n, tail[k] / np.maximum(n - k, 1), 0.0)
    return remaining / full


def ause(uncertainty: np.ndarray, error: np.ndarray, fractions: np.ndarray = FRACTIONS) -> float:
    """Area under the sparsification error curve of one view (trapezoid rule).

    ``uncertainty`` and ``error`` are per-pixel maps of the same size; 0 means the
    uncertainty ranks the pixels exactly as the error does.
    """
    u = np.asarray(uncertainty, dtype=np.float64).ravel()
    e = np.asarray(error, dtype=np.float64).ravel()
    if u.shape != e.shape:
        raise ValueError(f"uncertainty {u.shape} and error {e.shape} must have the same number of pixels")
    by_uncertainty = sparsification_curve(e, np.argsort(-u, kind="stable"), fractions)
    oracle = sparsification_curve(e, np.argsort(-e, kind="stable"), fractions)
    return float(np.trapezoid(by_uncertainty - oracle, fractions))


def draw_test_sets(n_views: int, sets: int, references: int, rng: np.random.Generator) -> np.ndarray:
    """``(sets, references + 1)`` distinct view indices per set; the last one is the test view."""
    if n_views < references + 1:
        raise ValueError(f"an object needs at least {references + 1} views, it has {n_views}")
    return np.stack([rng.choice(n_views, references + 1, replace=False) for _ in range(sets)])


@dataclass(frozen=True)
class ObjectCalibration:
    """The figures of one object (means over its test views)."""

    object: str
    srcc: float
    ause: float
    psnr: float
    ssim: float
    srcc_distance: float
    psnr_nearest: float
    mean_uncertainty: float
    views: int


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman's rank correlation of two samples; NaN when either one is constant."""
    from scipy.stats import spearmanr  # scipy.stats: only when calibrating

    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(spearmanr(a, b).statistic)


def downsized(views, i: int, resolution: int) -> np.ndarray:
    """View ``i`` of ``views`` as float RGB in [0, 1], area-resized to ``resolution`` square."""
    im = views.rgb[i].astype(np.float32) / 255.0
    if im.shape[:2] != (resolution, resolution):
        im = cv2.resize(im, (resolution, resolution), interpolation=cv2.INTER_AREA)
    return im


def render_test_sets(renderer, views, sets: int = 100, references: int = 3, resolution: int = 64,
                     rng: np.random.Generator | None = None, steps: int | None = None,
                     samples: int = 100, seed: int = 0, table: np.ndarray | None = None):
    """Draw one object's test sets and render every test view from its references.

    Returns ``(table, result)``: the ``(sets, references + 1)`` view indices (the last one is
    the test view) and the renderer's result, one image per set. A ``table`` given is
    rendered instead of drawing one.
    """
    if table is None:
        rng = rng if rng is not None else np.random.default_rng(seed)
        table = draw_test_sets(len(views.rgb), sets, references, rng)
    encoded = renderer.encode(views.rgb, views.camera_to_world, views.intrinsics, views.scene_center,
                              views.scene_radius)
    res = renderer.render(encoded, views.camera_to_world[table[:, references]], (resolution, resolution),
                          reference_indices=[list(row[:references]) for row in table], steps=steps,
                          samples=samples, seed=seed)
    return table, res


def calibrate_object(renderer, views, sets: int = 100, references: int = 3, resolution: int = 64,
                     rng: np.random.Generator | None = None, steps: int | None = None,
                     samples: int = 100, seed: int = 0) -> ObjectCalibration:
    """Run the protocol on one object's :class:`arm_nbv.data.ObjectViews`."""
    table, res = render_test_sets(renderer, views, sets, references, resolution, rng, steps, samples, seed)
    refs = [list(row[:references]) for row in table]
    tests = table[:, references]
    center = views.scene_center
    unc_mean, mse, ause_v, psnr_v, ssim_v, dist, psnr_near = [], [], [], [], [], [], []
    for s, t in enumerate(tests):
        gt = downsized(views, int(t), resolution)
        err = ((res.rgb[s] - gt) ** 2).mean(-1)
        unc_mean.append(float(res.uncertainty[s].mean()))
        mse.append(float(err.mean()))
        ause_v.append(ause(res.uncertainty[s], err))
        psnr_v.append(psnr_fn(res.rgb[s], gt))
        ssim_v.append(ssim_fn(res.rgb[s], gt) if resolution >= 7 else float("nan"))
        d_t = views.camera_to_world[t][:3, 3] - center
        d_r = views.camera_to_world[refs[s]][:, :3, 3] - center
        angles = np.atleast_1d(angular_distance(d_r, d_t))
        dist.append(float(angles.min()))
        psnr_near.append(psnr_fn(downsized(views, int(refs[s][int(np.argmin(angles))]), resolution), gt))
    unc_mean, mse = np.asarray(unc_mean), np.asarray(mse)
    return ObjectCalibration(
        object=views.name, srcc=spearman(unc_mean, mse), ause=float(np.mean(ause_v)),
        psnr=float(np.mean(psnr_v)), ssim=float(np.nanmean(ssim_v)) if resolution >= 7 else float("nan"),
        srcc_distance=spearman(np.asarray(dist), mse), psnr_nearest=float(np.mean(psnr_near)),
        mean_uncertainty=float(unc_mean.mean()), views=len(tests),
    )


def _markdown(rows: list[dict]) -> str:
    keys = list(rows[0].keys())
    fmt = lambda v: f"{v:.3f}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- over objects
def calibrate_objects(renderer, folders: Sequence[Path], sets: int = 100, references: int = 3, resolution: int = 64,
                      seed: int = 0, steps: int | None = None, allow_train: bool = False,
                      progress: bool = False) -> list[ObjectCalibration]:
    """:func:`calibrate_object` on each object folder in turn (object ``k``'s test sets drawn
    from a generator seeded by ``(seed, k)``); a progress bar only with ``progress``.

    Raises:
        ArmNbvError: a folder holds a train-split object (unless ``allow_train``).
    """
    results = []
    for k, folder in enumerate(tqdm(folders, desc="calibration", unit="obj", disable=not progress)):
        views = load_object(folder)
        if views.split != "test" and not allow_train:
            raise ArmNbvError(f"{folder} is not a test-split object")
        rng = np.random.default_rng([seed, k])
        results.append(calibrate_object(renderer, views, sets, references, resolution, rng, steps=steps, seed=seed))
    return results


def calibration_table(results: Sequence[ObjectCalibration], sets: int, resolution: int) -> tuple[list[dict], dict]:
    """One row per object, then their mean; and the figures of the last JSON line (the means)."""
    rows = [asdict(r) for r in results]
    mean = {k: (float(np.nanmean([r[k] for r in rows])) if isinstance(rows[0][k], (float, int)) else "mean")
            for k in rows[0]}
    mean["views"] = int(sum(r["views"] for r in rows))
    figures = {
        "srcc_mean": mean["srcc"], "ause_mean": mean["ause"], "psnr_mean": mean["psnr"], "ssim_mean": mean["ssim"],
        "srcc_distance_mean": mean["srcc_distance"], "psnr_nearest_mean": mean["psnr_nearest"],
        "objects": len(rows), "sets": sets, "resolution": resolution,
    }
    return rows + [mean], figures


def write_table_files(out: str | Path, stem: str, rows: list[dict], markdown: str, figures: dict) -> None:
    """``stem.csv`` (``rows``, one column per key), ``stem.md`` (``markdown``) and
    ``stem.json`` (``figures``) under ``out`` (created)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / f"{stem}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0].keys()))
        w.writeheader()
        w.writerows(rows)
    (out / f"{stem}.md").write_text(markdown)
    (out / f"{stem}.json").write_text(json.dumps(figures, indent=1))


def write_calibration(out: str | Path, table_rows: list[dict], figures: dict) -> None:
    """``calibration.csv``, ``.md`` and ``.json`` under ``out``."""
    write_table_files(out, "calibration", table_rows, _markdown(table_rows), figures)
