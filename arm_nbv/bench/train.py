"""``arm-nbv bench train``: training throughput, one process against several.

Trains the default architecture for ``--steps`` steps of the default batch (4 objects ×
256 rays, 3–5 references) in each configuration of ``--configs`` (``PxT``: P processes of
T torch threads each; ``1x1`` first, as the reference), one after the other in this one
run, on the same data and seed. Per configuration:

- ``s_per_step``: the median over log rows (every 10 steps, the first row left out as
  warm-up) of the wall time per step;
- ``speedup``: the ``1x1`` median over this one's;
- ``max_weight_diff``: the largest difference of any weight from the ``1x1`` run's
  after the same steps (data-parallel runs take the same steps up to float rounding).

Without ``--data`` it first renders a small training set of its own (8 train-split objects
× 12 views at 64 px, about half a minute) into a temporary folder. Wall times depend on
what else runs on the machine; the 1-minute load average is printed beside them.
"""

from __future__ import annotations

import csv
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ArmNbvError
from ._report import Report


@dataclass(frozen=True)
class Settings:
    """What ``arm-nbv bench train`` measures (one flag per field)."""

    data: str | None = None
    """Training data folder; none: render a small one."""
    steps: int = 120
    """Steps per configuration."""
    configs: str = "1x1,1x2,2x1"
    """Comma-separated PROCESSESxTHREADS configurations; 1x1 is always run first."""
    seed: int = 0
    """Seed of the data and the runs."""


def _configs(text: str) -> list[tuple[int, int]]:
    out = []
    for item in (t.strip() for t in text.split(",") if t.strip()):
        try:
            p, t = (int(x) for x in item.lower().split("x"))
        except ValueError:
            raise ArmNbvError(f"--configs: '{item}' is not PROCESSESxTHREADS, e.g. 2x1") from None
        if p < 1 or t < 1:
            raise ArmNbvError(f"--configs: '{item}' needs at least one process and one thread")
        out.append((p, t))
    return [(1, 1)] + [c for c in out if c != (1, 1)]


def run(opts: Settings, note: Callable[[str], None] | None = None) -> Report:
    """Train in each configuration (see the module docstring); ``note`` hears what is being
    done before the timed runs."""
    import torch  # with train/ and nn/ below; cv2 and tqdm (data): only when it runs

    from ..data import DataOptions, object_list, render_dataset
    from ..nn import load_model
    from ..train import TrainConfig, train

    configs = _configs(opts.configs)
    if opts.steps < 20:
        raise ArmNbvError(f"--steps {opts.steps}: need at least 20 for a median over log rows")
    with tempfile.TemporaryDirectory(prefix="arm-nbv-bench-train-") as tmp:
        data = opts.data
        if data is None:
            data = Path(tmp) / "data"
            if note is not None:
                note("rendering 8 objects × 12 views at 64 px …")
            render_dataset(data, object_list("0-7"), seed=opts.seed, opts=DataOptions(views=12, size=64),
                           progress=False)
        cfg = TrainConfig(steps=opts.steps, seed=opts.seed, log_every=10, checkpoint_minutes=1e9)
        rows, weights = [], {}
        for p, t in configs:
            torch.set_num_threads(t)
            out = Path(tmp) / f"run_{p}x{t}"
            train(cfg, data, out, progress=False, processes=p)
            with open(out / "log.csv") as f:
                wall = [float(r["wall_s"]) for r in csv.DictReader(f)]
            per_step = np.diff(wall) / cfg.log_every
            weights[(p, t)] = load_model(out / "model.pt").state_dict()
            rows.append({"config": f"{p}x{t}", "processes": p, "threads": t,
                         "s_per_step": float(np.median(per_step))})
        base = rows[0]["s_per_step"]
        ref = weights[(1, 1)]
        for row, (p, t) in zip(rows, configs):
            row["speedup"] = base / row["s_per_step"]
            row["max_weight_diff"] = max(float((ref[k] - weights[(p, t)][k]).abs().max()) for k in ref)
    load = os.getloadavg()[0]
    figures = {"steps": opts.steps, "load_1min": round(load, 2),
               **{f"s_per_step_{r['config']}": r["s_per_step"] for r in rows},
               **{f"speedup_{r['config']}": r["speedup"] for r in rows},
               **{f"max_weight_diff_{r['config']}": r["max_weight_diff"] for r in rows[1:]}}
    return Report([(f"training throughput, {opts.steps} steps each (1-minute load {load:.2f})", rows)], figures)
