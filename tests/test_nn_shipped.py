"""The shipped checkpoint: it loads by itself and its uncertainty predicts its error on
held-out objects (test split) it has never seen."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from arm_nbv.data import DataOptions, load_object, object_list, render_dataset
from arm_nbv.evaluation.calibration import calibrate_object
from arm_nbv.nn import DEFAULT_CHECKPOINT, Renderer, load_model, read_checkpoint


def test_shipped_checkpoint_loads_with_nothing_else():
    assert DEFAULT_CHECKPOINT.is_file(), "arm_nbv/models/default.pt is missing"
    assert DEFAULT_CHECKPOINT.stat().st_size <= 20 * 2**20
    blob = read_checkpoint(DEFAULT_CHECKPOINT)
    assert "optimizer" not in blob
    model = load_model()
    assert model.config.steps == 16
    assert sum(p.numel() for p in model.parameters()) > 50_000


@pytest.fixture(scope="module")
def held_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("held_out")
    folders = render_dataset(out, object_list("900,901"), seed=7, opts=DataOptions(views=16, size=64),
                             progress=False)
    return [load_object(f) for f in folders]


def test_uncertainty_ranks_the_error_on_held_out_objects(held_out):
    torch.set_num_threads(1)
    renderer = Renderer(load_model())
    results = [calibrate_object(renderer, views, sets=40, references=3, resolution=24,
                                rng=np.random.default_rng(k)) for k, views in enumerate(held_out)]
    assert all(v.split == "test" for v in held_out)
    # 0.7 lies below what the shipped model scores on these sets and far above what an
    # uninformative uncertainty scores (MODEL_CARD.md, "On smaller test sets").
    srcc = np.mean([r.srcc for r in results])
    assert srcc > 0.7, [r.srcc for r in results]
    # the renders beat copying the nearest reference
    assert np.mean([r.psnr for r in results]) > np.mean([r.psnr_nearest for r in results])
    assert all(0.0 <= r.mean_uncertainty <= 0.25 for r in results)
