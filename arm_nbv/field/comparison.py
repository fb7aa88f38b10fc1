"""The offline field in ``arm-nbv eval planners --offline-field``: per mission, fields fitted
to the collected images; over the sweep, each planner against the reference planner.

Per mission, :func:`mission_field_metrics` fits one field per seed (``FIELD_SEEDS`` unless
``--field-seeds`` says how many) to
the mission's images and scores each on ``FIELD_TEST_VIEWS`` views captured from the
simulator at ``FIELD_RESOLUTION``, drawn with the mission's seed: the views
``arm-nbv fit RUN --test-seed SEED`` scores, the same for every planner of that seed. As
there, the arm's pixels are left out of the fit (the mission's masks) and of the scores
(the test views' segmentation).

Over the sweep, :func:`paired_differences` pairs each planner's missions with the
reference planner's on the same (object, robot, seed). A mission's score is the mean over
its field seeds and test views; the difference ``d = psnr(planner) − psnr(reference)`` is
averaged over the pairs, with its standard error ``SE = std(d, ddof=1) / √n`` and the 95 %
interval ``mean ± t_{0.975, n−1} · SE``; ``wins`` counts the pairs where the planner is ahead.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from ..evaluation.paired import PairedDifference, paired_difference
from ..recorder import atomic_write_bytes, atomic_write_text
from ..sweep import load_results
from .config import FieldConfig
from .fit import fit_and_score

__all__ = ["FIELD_SEEDS", "FIELD_TEST_VIEWS", "FIELD_RESOLUTION", "field_settings_digest", "mission_field_metrics",
           "paired_differences", "report"]

FIELD_SEEDS = (0, 1)
FIELD_TEST_VIEWS = 20
FIELD_RESOLUTION = (100, 100)  # [px] (h, w)


def field_settings_digest() -> str:
    """A digest of the fit's settings (:class:`~arm_nbv.field.config.FieldConfig`'s
    defaults) and of what is left out of it: part of each mission's id, so that a sweep
    fitted with other settings does not reuse these results."""
    text = json.dumps({"config": asdict(FieldConfig()), "arm": "left out of the fit and the scores"}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def mission_field_metrics(robot, scene, camera, seed: int, images: np.ndarray, camera_to_world: np.ndarray,
                          intrinsics, iterations: int | None = None, valid: np.ndarray | None = None,
                          seeds: Sequence[int] = FIELD_SEEDS) -> dict:
    """Fit and score the fields of one mission (see the module docstring); ``valid``
    ``(N, H, W)`` bool leaves the arm's pixels of the images out of the fit, and the test
    views' arm pixels are left out of the scores.

    Returns :func:`arm_nbv.field.fit.fit_and_score`'s dict with ``test_views_sha``, the
    digest of the test views' poses.
    """
    from ..evaluation.planner_comparison import capture_test_views

    test = capture_test_views(robot, scene, camera, seed, FIELD_TEST_VIEWS, FIELD_RESOLUTION)
    config = FieldConfig() if iterations is None else replace(FieldConfig(), iterations=int(iterations))
    out = fit_and_score(images, camera_to_world, intrinsics, test.camera_to_world, test.rgb, scene.object_center,
                        config.inner_scale * scene.object_radius, config, seeds=tuple(seeds),
                        test_arm_mask=test.arm_mask, valid=valid, near=camera.near, far=camera.far)
    out["test_views_sha"] = test.digest
    return out


def paired_differences(scores: dict[str, dict[tuple, float]], reference: str) -> dict[str, PairedDifference]:
    """``scores[planner][(object, robot, seed)]`` → each other planner against ``reference``,
    over the keys both have (:func:`arm_nbv.evaluation.paired.paired_difference`)."""
    out = {}
    for planner, by_key in scores.items():
        if planner == reference:
            continue
        keys = sorted(set(by_key) & set(scores.get(reference, {})))
        out[planner] = paired_difference([by_key[k] for k in keys], [scores[reference][k] for k in keys])
    return out


def report(specs: Sequence, results_dir: str | os.PathLike, out: str | os.PathLike, reference: str,
           show: Callable[[str], None] | None = None) -> dict:
    """Read the field metrics of a sweep's results, add a section to ``out/table.md`` (and
    hand its Markdown to ``show``), draw ``out/plots/offline_field.png``, and return the
    figures for the last JSON line: ``field_psnr_<planner>``, ``field_ssim_<planner>``, and
    for every other planner ``dpsnr_field_<planner>`` and ``dpsnr_field_lo_<planner>``
    (``-`` written ``_``)."""
    records = {r["id"]: r for r in load_results(results_dir, specs)}
    psnr: dict[str, dict[tuple, float]] = defaultdict(dict)
    ssim: dict[str, dict[tuple, float]] = defaultdict(dict)
    planners = list(dict.fromkeys(s.planner for s in specs))
    for spec in specs:
        rec = records.get(spec.id)
        field = (rec or {}).get("result", {}).get("offline_field") if (rec or {}).get("status") == "ok" else None
        if field:
            key = (spec.object, spec.robot, spec.seed)
            psnr[spec.planner][key] = float(np.nanmean(field["psnr"]))
            ssim[spec.planner][key] = float(np.nanmean(field["ssim"]))
    figures: dict[str, float] = {}
    lines = ["", "### Offline voxel field fitted to each mission's images (mean over objects, seeds, field seeds "
             "and held-out views)", "", "| planner | missions | PSNR [dB] | SSIM | ΔPSNR vs " + reference +
             " [dB] | 95 % interval | ahead |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    paired = paired_differences(psnr, reference)
    for planner in planners:
        key = planner.replace("-", "_")
        vals = list(psnr.get(planner, {}).values())
        figures[f"field_psnr_{key}"] = float(np.mean(vals)) if vals else math.nan
        figures[f"field_ssim_{key}"] = float(np.mean(list(ssim[planner].values()))) if vals else math.nan
        p = paired.get(planner)
        if p is not None:
            figures[f"dpsnr_field_{key}"] = p.mean
            figures[f"dpsnr_field_lo_{key}"] = p.lo
            diff = f"{p.mean:+.2f} (SE {p.se:.2f})", f"[{p.lo:+.2f}, {p.hi:+.2f}]", f"{p.wins}/{p.pairs}"
        else:
            diff = ("reference", "", "")
        lines.append(f"| {planner} | {len(vals)} | {figures[f'field_psnr_{key}']:.2f} | "
                     f"{figures[f'field_ssim_{key}']:.3f} | " + " | ".join(diff) + " |")
    out = Path(out)
    table = out / "table.md"
    text = table.read_text() if table.is_file() else ""
    atomic_write_text(table, text + "\n".join(lines) + "\n")
    atomic_write_bytes(out / "plots" / "offline_field.png", _plot(psnr, planners, reference))
    if show is not None:
        show("\n".join(lines))
    return figures


def _plot(psnr: dict[str, dict[tuple, float]], planners: list[str], reference: str) -> bytes:
    """Each mission's field PSNR per planner, the missions of one (object, seed) joined."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.8, 3.4))
    keys = sorted({k for p in planners for k in psnr.get(p, {})})
    for k in keys:
        xs = [i for i, p in enumerate(planners) if k in psnr.get(p, {})]
        ax.plot(xs, [psnr[planners[i]][k] for i in xs], color="0.7", lw=0.8, marker="o", ms=3)
    means = [np.mean(list(psnr[p].values())) if psnr.get(p) else np.nan for p in planners]
    ax.plot(range(len(planners)), means, color="C3", marker="s", ms=6, lw=2, label="mean")
    ax.set_xticks(range(len(planners)), planners)
    ax.set_ylabel("held-out PSNR [dB]")
    ax.set_title(f"offline voxel field (paired with {reference})", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()
