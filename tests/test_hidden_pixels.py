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


@pytest.mark.parametrize("name", [pytest.param(b, marks=pytest.mark.skipif(
    b not in installed_backends(), reason=f"{b} is not installed (pip install '.[runtimes]')"))
    for b in ("onnxruntime", "openvino")])
def test_an_exported_backend_refuses_masks_and_says_which_backends_take_them(name):
    r = Renderer(_model(), backend=name)
    enc = r.encode(_images(2, 32, 0), _poses(2, 0), INTR, CENTER, 0.4, hidden=np.ones((2, 32, 32), bool))
    with pytest.raises(ArmNbvError, match="use backend 'torch' or 'eager'"):
        r.render(enc, _poses(2, 1), (4, 4))


def test_a_pixel_is_hidden_exactly_where_its_square_is():
    """Pixel ``i`` spans ``[i, i + 1)`` (grid_sample's align_corners=False); the border clamps."""
    from arm_nbv.nn.network import hidden_at

    hidden = torch.zeros(2, 4, 5, dtype=torch.bool)
    hidden[1, 2, 3] = True
    u = torch.tensor([3.0, 3.999, 2.999, 4.0, 3.5, 3.5, 9.0])
    v = torch.tensor([2.0, 2.999, 2.5, 2.5, 1.999, 3.0, 2.5])
    got = hidden_at(hidden, torch.ones(7, dtype=torch.long), u, v)
    assert got.tolist() == [True, True, False, False, False, False, False]
    assert not hidden_at(hidden, torch.zeros(1, dtype=torch.long), torch.tensor([3.5]), torch.tensor([2.5])).any()


@pytest.mark.parametrize("backend", ["eager", "torch"])
def test_a_mask_on_a_reference_no_target_uses_runs_the_masked_march_and_changes_nothing(backend):
    """Not the all-clear short-cut: a real mask, on the one reference the targets do not read."""
    model, images, poses, targets = _model(), _images(4, 32, 8), _poses(4, 8), _poses(5, 9)
    hidden = np.zeros((4, 32, 32), bool)
    hidden[3, 4:28, 4:28] = True
    plain = _render(model, backend, images, poses, targets, refs=[[0, 1, 2]])
    masked = _render(model, backend, images, poses, targets, hidden=hidden, refs=[[0, 1, 2]])
    assert np.array_equal(plain.rgb, masked.rgb) and np.array_equal(plain.uncertainty, masked.uncertainty)


def test_the_input_size_pixel_is_hidden_where_any_of_its_source_pixels_is():
    r = Renderer(_model(), backend="torch")  # input 16 × 16 from 32 × 32 images: 2 × 2 blocks
    hidden = np.zeros((2, 32, 32), bool)
    hidden[0, 7, 11] = True
    enc = r.encode(_images(2, 32, 0), _poses(2, 0), INTR, CENTER, 0.4, hidden=hidden)
    assert enc.hidden.shape == (2, 16, 16)
    assert torch.nonzero(enc.hidden).tolist() == [[0, 3, 5]]


def test_the_cache_joins_unmasked_then_masked_images_as_one_encoding(tmp_path):
    model, images, poses = _model(), _images(4, 32, 10), _poses(4, 10)
    hidden = np.zeros((4, 32, 32), bool)
    hidden[3, 10:30] = True
    for backend in ("eager", "torch"):
        r = Renderer(model, backend=backend)
        cache = ReferenceCache(r)
        cache.encoded(images[:2], poses[:2], INTR, CENTER, 0.4, hidden[:2])  # nothing hidden yet
        grown = cache.encoded(images, poses, INTR, CENTER, 0.4, hidden)
        assert cache.encoded_images == 4
        once = r.encode(images, poses, INTR, CENTER, 0.4, hidden=hidden)
        a, b = r.render(grown, _poses(4, 11), (5, 5)), r.render(once, _poses(4, 11), (5, 5))
        assert np.allclose(a.rgb, b.rgb, atol=1e-5) and np.allclose(a.uncertainty, b.uncertainty, atol=1e-5)


def test_commands_with_masks_refuse_a_backend_that_cannot_take_them_before_they_start(tmp_path, capsys, monkeypatch):
    from arm_nbv import cli

    monkeypatch.setenv("ARM_NBV_BACKEND", "eager")  # a known, installed backend ...
    from arm_nbv.nn import backends

    monkeypatch.setattr(backends, "MASKED", ("torch",))  # ... treated as one that cannot take masks
    out = tmp_path / "eval"
    assert cli.main(["eval", "planners", "--protocol", "quick", "--references-without-arm", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--references-without-arm" in err and "'eager'" in err and not out.exists()
    planner = tmp_path / "p.yaml"
    planner.write_text("strategy: uncertainty\nbudget: 3\nreferences_without_arm: true\n")
    run = tmp_path / "run"
    assert cli.main(["run", "--robot", "ur5", "--object", "car", "--planner", str(planner), "--out", str(run),
                     "--no-progress"]) == 2
    assert "cannot leave out" in capsys.readouterr().err and not run.exists()
