"""Table I side by side: ``arm-nbv eval calibration --methods ours,entropy,confidence``.

Each method's renderer (:func:`arm_nbv.nn.methods.load_method_renderer`: ours, the
volume-rendering variant with ray entropy, the confidence-loss network) runs the protocol
of :func:`arm_nbv.evaluation.calibration.calibrate_object` on the *same* test sets of
every held-out object — the sets are drawn from a generator seeded by ``(seed, object
index)``, identical for every method — and the table gives SRCC (↑) and AUSE (↓), with
PSNR beside them, per object and as the mean over objects, like the paper's Table I.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..data import load_object
from ..errors import ArmNbvError
from .calibration import calibrate_object, write_table_files

__all__ = ["parse_method_models", "compare_methods", "methods_table", "methods_markdown", "write_methods"]


def parse_method_models(methods: str, pairs: Sequence[str], default_ours: str | None) -> dict[str, str | None]:
    """``{method: checkpoint}`` in the order of ``methods``; clear errors for what is missing."""
    from ..nn.methods import METHODS  # torch

    names = [m.strip() for m in methods.split(",") if m.strip()]
    unknown = [m for m in names if m not in METHODS]
    if unknown or not names:
        raise ArmNbvError(f"--methods: unknown method '{unknown[0] if unknown else methods}'; known: {', '.join(METHODS)}")
    paths: dict[str, str | None] = {}
    for pair in pairs:
        if "=" not in pair:
            raise ArmNbvError(f"--method-model expects METHOD=PATH, got '{pair}'")
        m, p = pair.split("=", 1)
        if m not in METHODS:
            raise ArmNbvError(f"--method-model: unknown method '{m}'; known: {', '.join(METHODS)}")
        paths[m] = p
    out = {}
    for m in names:
        if m == "ours":
            out[m] = paths.get("ours", default_ours)
        elif m not in paths:
            raise ArmNbvError(f"--methods {m} needs its checkpoint: --method-model {m}=PATH "
                              f"(train it with `arm-nbv train --method {m}`)")
        else:
            out[m] = paths[m]
    return out


def compare_methods(models: dict[str, str | None], folders: Sequence[Path], sets: int = 100, references: int = 3,
                    resolution: int = 64, seed: int = 0, steps: int | None = None, progress: bool = True) -> dict:
    """Every method on the same test sets of every object.

    Returns ``{"objects": [names], "results": {method: [ObjectCalibration per object]}}``.
    """
    from ..nn.methods import load_method_renderer  # torch

    views = [load_object(f) for f in folders]
    results = {}
    for method, path in models.items():
        renderer = load_method_renderer(method, path)
        results[method] = [
            calibrate_object(renderer, v, sets, references, resolution, np.random.default_rng([seed, k]),
                             steps=steps if method != "entropy" else None, seed=seed)
            for k, v in enumerate(tqdm(views, desc=f"calibration {method}", unit="obj", disable=not progress))
        ]
    return {"objects": [v.name for v in views], "results": results}


def methods_table(comparison: dict) -> tuple[list[dict], dict]:
    """Rows (one per object, then the mean) with ``srcc_<m>``, ``ause_<m>``, ``psnr_<m>``, and
    the figures of the last JSON line (means over objects)."""
    methods = list(comparison["results"])
    rows = []
    for k, name in enumerate(comparison["objects"]):
        row = {"object": name}
        for metric in ("srcc", "ause", "psnr"):
            for m in methods:
                row[f"{metric}_{m}"] = float(getattr(comparison["results"][m][k], metric))
        rows.append(row)
    mean = {"object": "mean"}
    for key in rows[0]:
        if key != "object":
            mean[key] = float(np.nanmean([r[key] for r in rows]))
    figures = {k: v for k, v in mean.items() if k != "object"}
    figures["objects"] = len(rows)
    return rows + [mean], figures


def methods_markdown(rows: list[dict], methods: Sequence[str]) -> str:
    """The rows of :func:`methods_table` as the Markdown of Table I."""
    head = ["object"] + [f"SRCC ↑ {m}" for m in methods] + [f"AUSE ↓ {m}" for m in methods] + [f"PSNR {m}" for m in methods]
    keys = ["object"] + [f"{x}_{m}" for x in ("srcc", "ause", "psnr") for m in methods]
    lines = ["| " + " | ".join(head) + " |", "| --- |" + " ---: |" * (len(head) - 1)]
    for r in rows:
        cells = [f"**{r['object']}**" if r["object"] == "mean" else r["object"]]
        cells += [f"{r[k]:.2f}" if math.isfinite(r[k]) else "nan" for k in keys[1:]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_methods(out: str | Path, rows: list[dict], figures: dict, models: dict[str, str | None]) -> None:
    """``calibration_methods.csv``, ``.md`` and ``.json`` (the figures and the checkpoints) under ``out``."""
    write_table_files(out, "calibration_methods", rows, methods_markdown(rows, list(models)),
                      {**figures, "models": models})
