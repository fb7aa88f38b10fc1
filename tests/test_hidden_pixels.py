"""References whose hidden pixels (the arm) are left out: a point seen there counts as
unseen by that reference, in every backend that takes masks, and the others refuse them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from arm_nbv.camera import Intrinsics
from arm_nbv.errors import ArmNbvError
from arm_nbv.nn import ReferenceCache, Renderer, UncertaintyNetwork
from arm_nbv.nn.backends import installed_backends

from test_backends import CENTER, SMALL, _images, _poses

INTR = Intrinsics.from_fov(32, 32, 60.0)


def _model(seed=3, **switches):
    import dataclasses

    torch.manual_seed(seed)
    return UncertaintyNetwork(dataclasses.replace(SMALL, **switches)).eval()


def _render(model, backend, images, poses, targets, hidden=None, refs=None):
    r = Renderer(model, backend=backend)
    enc = r.encode(images, poses, INTR, CENTER, 0.4, hidden=hidden)
    return r.render(enc, targets, (6, 6), reference_indices=refs, max_references=None if refs else 3)


@pytest.mark.parametrize("backend", ["eager", "torch"])
def test_an_empty_mask_renders_what_no_mask_renders(backend):
    model, images, poses, targets = _model(), _images(4, 32, 0), _poses(4, 0), _poses(5, 1)
    a = _render(model, backend, images, poses, targets)
    b = _render(model, backend, images, poses, targets, hidden=np.zeros((4, 32, 32), bool))
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.uncertainty, b.uncertainty)


@pytest.mark.parametrize("backend", ["eager", "torch"])
def test_a_fully_hidden_reference_is_one_that_sees_none_of_the_points(backend):
    """Hidden is unseen: as a reference turned away from the scene (every point behind it),
    it still counts among the references, but no point is sampled in it."""
    model, images, poses, targets = _model(), _images(4, 32, 2), _poses(4, 2), _poses(5, 3)
    hidden = np.zeros((4, 32, 32), bool)
    hidden[1] = True
    away = poses.copy()
    away[1, :3, :3] = away[1, :3, :3] @ np.diag([-1.0, 1.0, -1.0])  # the camera turned about its y axis
    masked = _render(model, backend, images, poses, targets, hidden=hidden)
    turned = _render(model, backend, images, away, targets, hidden=None, refs=None)
    kept = _render(model, backend, images, poses, targets)
    assert np.abs(masked.rgb - turned.rgb).max() < 1e-5
    assert np.abs(masked.uncertainty - turned.uncertainty).max() < 1e-5
    assert np.abs(kept.rgb - masked.rgb).max() > 1e-3  # the reference mattered


@pytest.mark.parametrize("switches", [dict(), dict(photo_consistency=True, out_reads_colours=True)])
def test_the_fast_march_leaves_out_what_the_reference_function_leaves_out(switches):
    model = _model(**switches)
    images, poses, targets = _images(4, 32, 4), _poses(4, 4), _poses(6, 5)
    hidden = np.zeros((4, 32, 32), bool)
    hidden[:, 8:20, 10:26] = True
    eager = _render(model, "eager", images, poses, targets, hidden=hidden)
    fast = _render(model, "torch", images, poses, targets, hidden=hidden)
    assert np.abs(eager.rgb - fast.rgb).max() <= 1e-4
    assert np.abs(eager.uncertainty - fast.uncertainty).max() <= 1e-4
    plain = _render(model, "torch", images, poses, targets)
    assert np.abs(plain.rgb - fast.rgb).max() > 1e-3  # the mask took effect


def test_the_cache_keeps_each_images_mask():
    model, images, poses = _model(), _images(5, 32, 6), _poses(5, 6)
    hidden = np.zeros((5, 32, 32), bool)
    hidden[2, :16] = True
    r = Renderer(model, backend="torch")
    cache = ReferenceCache(r)
    cache.encoded(images[:3], poses[:3], INTR, CENTER, 0.4, hidden[:3])
    grown = cache.encoded(images, poses, INTR, CENTER, 0.4, hidden)
    assert cache.encoded_images == 5
    once = r.encode(images, poses, INTR, CENTER, 0.4, hidden=hidden)
    targets = _poses(4, 7)
    a, b = r.render(grown, targets, (5, 5)), r.render(once, targets, (5, 5))
    assert np.allclose(a.rgb, b.rgb, atol=1e-5)
    cache.encoded(images, poses, INTR, CENTER, 0.4, np.zeros_like(hidden))  # another mask: encoded again
    assert cache.encoded_images == 10


def test_a_mask_of_the_wrong_shape_says_which_shape_is_right():
    r = Renderer(_model(), backend="torch")
    with pytest.raises(ValueError, match=r"\(N, H, W\) = \(2, 32, 32\)"):
        r.encode(_images(2, 32, 0), _poses(2, 0), INTR, CENTER, 0.4, hidden=np.zeros((2, 16, 16), bool))


@pytest.mark.parametrize("name", [b for b in installed_backends() if b in ("onnxruntime", "openvino")])
def test_a_backend_that_cannot_take_masks_says_which_can(name):
    r = Renderer(_model(), backend=name)
    enc = r.encode(_images(2, 32, 0), _poses(2, 0), INTR, CENTER, 0.4, hidden=np.ones((2, 32, 32), bool))
    with pytest.raises(ArmNbvError, match="use backend 'torch' or 'eager'"):
        r.render(enc, _poses(2, 1), (4, 4))
