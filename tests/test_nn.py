"""The uncertainty renderer: loss, sampling, projection, reference-order invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from arm_nbv.camera import Intrinsics, invert_pose, look_at, project
from arm_nbv.nn import (ModelConfig, Renderer, UncertaintyNetwork, estimate_scene, logistic_normal_nll,
                        nearest_references, project_points, render, sample_colour)
from arm_nbv.nn.loss import view_calibration_loss

TINY = ModelConfig(input_height=16, input_width=16, encoder_channels=(8, 8), feature_dim=8, pe_frequencies=2,
                   feat_hidden=16, agg_dim=8, lstm_hidden=8, out_hidden=16, steps=4)


def _poses(n: int, center=(0.5, 0.0, 0.1), radius=0.4, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        az, el = rng.uniform(0, 2 * np.pi), rng.uniform(0.3, 1.3)
        eye = np.asarray(center) + radius * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        out.append(look_at(eye, center))
    return np.stack(out)


def test_loss_equals_hand_computed_logistic_normal_nll():
    mu = torch.tensor([[0.3, -1.2, 2.0]])
    logvar = torch.tensor([[-0.5, 0.7, -2.0]])
    y = torch.tensor([[0.6, 0.0, 1.0]])  # 0 and 1 are clamped to 0.001 / 0.999
    expected = 0.0
    for m, lv, yi in zip(mu[0].tolist(), logvar[0].tolist(), [0.6, 0.001, 0.999]):
        var = math.exp(lv)
        logit = math.log(yi / (1 - yi))
        expected += 0.5 * lv + math.log(yi * (1 - yi)) + (logit - m) ** 2 / (2 * var)
    got = logistic_normal_nll(mu, logvar, y)
    assert got.shape == (1,)
    assert got.item() == pytest.approx(expected, rel=1e-5)


def test_beta_nll_weights_each_channel_by_its_variance_without_its_gradient():
    mu = torch.tensor([[0.3, -1.2, 2.0]], requires_grad=True)
    logvar = torch.tensor([[-0.5, 0.7, -2.0]], requires_grad=True)
    y = torch.tensor([[0.6, 0.2, 0.9]])
    plain = [0.5 * lv + math.log(yi * (1 - yi)) + (math.log(yi / (1 - yi)) - m) ** 2 / (2 * math.exp(lv))
             for m, lv, yi in zip(mu[0].tolist(), logvar[0].tolist(), y[0].tolist())]
    got = logistic_normal_nll(mu, logvar, y, beta=0.5)
    assert got.item() == pytest.approx(sum(p * math.exp(0.5 * lv) for p, lv in zip(plain, logvar[0].tolist())), rel=1e-5)
    got.backward()
    # d/dμ of the weighted term: the plain gradient (μ − logit y)/σ² times σ (the weight is a constant)
    for k in range(3):
        m, lv, yi = mu[0, k].item(), logvar[0, k].item(), y[0, k].item()
        expected = (m - math.log(yi / (1 - yi))) / math.exp(lv) * math.exp(0.5 * lv)
        assert mu.grad[0, k].item() == pytest.approx(expected, rel=1e-5)
    # β = 0 is Eq. 2 itself
    assert logistic_normal_nll(mu, logvar, y, beta=0.0).item() == pytest.approx(sum(plain), rel=1e-5)


def test_loss_is_minimal_at_the_true_logit_mean():
    y = torch.full((1, 3), 0.7)
    logit = math.log(0.7 / 0.3)
    logvar = torch.zeros(1, 3)
    at = logistic_normal_nll(torch.full((1, 3), logit), logvar, y)
    for off in (-0.3, 0.2):
        assert logistic_normal_nll(torch.full((1, 3), logit + off), logvar, y) > at


def test_view_calibration_term_matches_each_views_mean_uncertainty_to_its_error_through_the_variance_alone():
    gen = torch.Generator().manual_seed(0)
    mu = torch.randn(2, 64, 3, generator=gen, requires_grad=True)
    target = torch.rand(2, 64, 3, generator=gen)
    logvar = torch.full((2, 64, 3), -6.0, requires_grad=True)  # far too sure: ū ≪ ē
    term = view_calibration_loss(mu, logvar, target, samples=32, generator=torch.Generator().manual_seed(1))
    z = torch.randn((32, 2, 64, 3), generator=torch.Generator().manual_seed(1))
    c = torch.sigmoid(mu.detach() + math.exp(-3.0) * z)  # the same draws by hand
    unc = c.var(0, unbiased=True).mean((1, 2))
    err = ((c.mean(0) - target) ** 2).mean((1, 2))
    assert term.shape == (2,)
    assert torch.allclose(term, (torch.log(unc + 1e-5) - torch.log(err + 1e-5)) ** 2)
    assert torch.all(term > 20)  # ū/ē ≈ e^-5
    term.sum().backward()
    assert mu.grad is None  # the mean colour does not learn from it
    assert (logvar.grad < 0).all()  # every variance is pushed up
    # Adam on the variance alone brings each view's ratio to 1
    logvar = torch.full((2, 64, 3), -6.0, requires_grad=True)
    opt = torch.optim.Adam([logvar], lr=0.1)
    for _ in range(400):
        opt.zero_grad()
        view_calibration_loss(mu.detach(), logvar, target).mean().backward()
        opt.step()
    rgb, unc = sample_colour(mu.detach(), logvar.detach(), 2000, torch.Generator().manual_seed(2))
    ratio = unc.mean(1) / ((rgb - target) ** 2).mean((1, 2))
    assert torch.all((ratio - 1).abs() < 0.05), ratio  # 1.01 and 1.006 here
    with pytest.raises(ValueError, match="views, rays, 3"):
        view_calibration_loss(mu[0], logvar[0], target[0])


def test_uncertainty_within_bounds_and_matches_logit_normal():
    g = torch.Generator().manual_seed(0)
    mu = torch.randn(500, 3, generator=g) * 3
    logvar = torch.randn(500, 3, generator=g) * 3
    rgb, unc = sample_colour(mu, logvar, 100, torch.Generator().manual_seed(1))
    assert rgb.shape == (500, 3) and unc.shape == (500,)
    assert float(unc.min()) >= 0.0 and float(unc.max()) <= 0.25
    assert float(rgb.min()) >= 0.0 and float(rgb.max()) <= 1.0
    # tiny variance: colour = sigmoid(mu), no uncertainty; huge variance: near Bernoulli(½) → 0.25
    rgb0, unc0 = sample_colour(torch.tensor([[1.0, 0.0, -2.0]]), torch.full((1, 3), -20.0), 100)
    assert torch.allclose(rgb0, torch.sigmoid(torch.tensor([[1.0, 0.0, -2.0]])), atol=1e-4)
    assert float(unc0) < 1e-6
    _, unc_big = sample_colour(torch.zeros(1, 3), torch.full((1, 3), 8.0), 2000, torch.Generator().manual_seed(2))
    assert 0.2 < float(unc_big) <= 0.25
    # same generator seed -> same result
    a = sample_colour(mu, logvar, 100, torch.Generator().manual_seed(5))[1]
    b = sample_colour(mu, logvar, 100, torch.Generator().manual_seed(5))[1]
    assert torch.equal(a, b)


def test_point_projects_where_the_pinhole_model_says():
    intr = Intrinsics.from_fov(64, 48, 50.0)
    pose = look_at([0.3, -0.2, 0.5], [0.0, 0.1, 0.0], roll=0.2)
    pts = np.array([[0.0, 0.1, 0.0], [0.05, 0.12, -0.03], [-0.1, 0.0, 0.05]])
    uv_ref, z_ref = project(pts, pose, intr)
    w2c = invert_pose(pose)
    p_cam = torch.tensor(pts @ w2c[:3, :3].T + w2c[:3, 3], dtype=torch.float64)
    k = torch.tensor([intr.fx, intr.fy, intr.cx, intr.cy], dtype=torch.float64)
    uv, grid, valid = project_points(p_cam, k, (intr.height, intr.width))
    np.testing.assert_allclose(uv.numpy(), uv_ref, atol=1e-9)
    # the target point is on the optical axis: the image centre
    np.testing.assert_allclose(uv.numpy()[0], [intr.cx, intr.cy], atol=1e-9)
    # grid_sample coordinates: pixel u maps to u / W * 2 - 1 (align_corners=False)
    np.testing.assert_allclose(grid.numpy()[:, 0], uv_ref[:, 0] / 64 * 2 - 1, atol=1e-9)
    assert valid.all()
    # a point behind the camera is invalid
    behind = torch.tensor([[0.0, 0.0, -1.0]], dtype=torch.float64)
    assert not project_points(behind, k, (48, 64))[2].any()


def test_sampled_feature_is_the_pixel_the_point_projects_to():
    """A reference image whose every pixel has a distinct colour: the raw colour the
    network samples at a point equals the pixel the pinhole model says."""
    torch.manual_seed(0)
    model = UncertaintyNetwork(TINY).eval()
    intr = Intrinsics.from_fov(16, 16, 60.0)
    pose = look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    img = np.random.default_rng(0).random((1, 16, 16, 3)).astype(np.float32)
    r = Renderer(model)
    enc = r.encode(img, pose[None], intr, scene_center=(0, 0, 0), scene_radius=1.0)
    refs = r._gather(enc, np.zeros((1, 1), int), np.ones((1, 1), bool))
    u, v = 5, 11  # pixel centre (5.5, 11.5)
    d_cam = np.array([(u + 0.5 - intr.cx) / intr.fx, (v + 0.5 - intr.cy) / intr.fy, 1.0])
    point = (pose[:3, :3] @ (0.7 * d_cam) + pose[:3, 3])[None, None].astype(np.float32)
    x_ref = torch.einsum("vkij,vrj->vkri", refs.rotation, torch.from_numpy(point)) + refs.translation[:, :, None]
    _, grid, valid = project_points(x_ref, refs.intrinsics[:, :, None], refs.image_size)
    sampled = torch.nn.functional.grid_sample(enc.rgb, grid.reshape(1, 1, 1, 2), align_corners=False)
    np.testing.assert_allclose(sampled[0, :, 0, 0].numpy(), img[0, v, u], atol=1e-5)
    assert valid.all()


@torch.no_grad()
def test_photo_consistency_pools_the_raw_colours_and_the_share_of_references_that_see_the_point():
    """With ``photo_consistency`` the pooled feature ends with the weighted mean and
    variance of the sampled raw colours and the fraction of references that see the point."""
    from dataclasses import replace

    torch.manual_seed(0)
    model = UncertaintyNetwork(replace(TINY, photo_consistency=True)).eval()
    assert model.pooled_dim == 2 * TINY.agg_dim + 7
    intr = Intrinsics.from_fov(16, 16, 60.0)
    poses = np.stack([look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]), look_at([1.0, 0.0, 0.3], [0.0, 0.0, 0.0]),
                      look_at([0.0, 0.0, -1.0], [0.0, 0.3, -2.0])])  # the third looks away from the origin
    colours = np.array([[0.2, 0.4, 0.6], [0.8, 0.4, 0.0], [0.5, 0.5, 0.5]], np.float32)
    imgs = np.broadcast_to(colours[:, None, None, :], (3, 16, 16, 3)).copy()
    r = Renderer(model)
    enc = r.encode(imgs, poses, intr, scene_center=(0, 0, 0), scene_radius=1.0)
    point, direction = torch.zeros(1, 1, 3), torch.tensor([[[0.0, 0.0, -1.0]]])
    pooled = {}
    for order in ([0, 1, 2], [2, 0, 1]):
        refs = r._gather(enc, np.array([order]), np.ones((1, 3), bool))
        pooled[tuple(order)] = model.aggregate(point, direction, refs)[0, 0]
    a = pooled[(0, 1, 2)]
    torch.testing.assert_close(a, pooled[(2, 0, 1)], rtol=0, atol=1e-6)
    c_mean, c_var, seen = a[-7:-4], a[-4:-1], a[-1]
    assert float(seen) == pytest.approx(2 / 3)  # two of the three references see the origin
    # the mean lies on the segment between the two colours that are seen; the variance is its spread
    lam = float((c_mean[0] - colours[1, 0]) / (colours[0, 0] - colours[1, 0]))
    assert 0.0 < lam < 1.0
    np.testing.assert_allclose(c_mean.numpy(), lam * colours[0] + (1 - lam) * colours[1], atol=1e-5)
    np.testing.assert_allclose(c_var.numpy(), lam * (1 - lam) * (colours[0] - colours[1]) ** 2, atol=1e-5)
    # one colour everywhere: the references agree, the variance is zero
    same = r.encode(np.full((3, 16, 16, 3), 0.3, np.float32), poses, intr, scene_center=(0, 0, 0), scene_radius=1.0)
    b = model.aggregate(point, direction, r._gather(same, np.array([[0, 1, 2]]), np.ones((1, 3), bool)))[0, 0]
    np.testing.assert_allclose(b[-7:-4].numpy(), 0.3, atol=1e-5)
    np.testing.assert_allclose(b[-4:-1].numpy(), 0.0, atol=1e-6)


@torch.no_grad()
def test_out_reads_colours_gives_mlp_out_the_references_colour_mean_and_spread_at_the_final_point():
    """``out_reads_colours``: at a point two of three flat-coloured references see, the
    six added inputs are the weighted mean of their colours and its per-channel spread
    (√variance), in any reference order; a model grown to read them starts as it was."""
    from dataclasses import replace

    torch.manual_seed(0)
    cfg = replace(TINY, out_reads_colours=True)
    model = UncertaintyNetwork(cfg).eval()
    assert model.mlp_out[0].in_features == 2 * TINY.agg_dim + UncertaintyNetwork.COLOUR_FEATURES
    intr = Intrinsics.from_fov(16, 16, 60.0)
    poses = np.stack([look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0]), look_at([1.0, 0.0, 0.3], [0.0, 0.0, 0.0]),
                      look_at([0.0, 0.0, -1.0], [0.0, 0.3, -2.0])])  # the third looks away from the origin
    colours = np.array([[0.2, 0.4, 0.6], [0.8, 0.4, 0.0], [0.5, 0.5, 0.5]], np.float32)
    r = Renderer(model)
    enc = r.encode(np.broadcast_to(colours[:, None, None, :], (3, 16, 16, 3)).copy(), poses, intr,
                   scene_center=(0, 0, 0), scene_radius=1.0)
    point, direction = torch.zeros(1, 1, 3), torch.tensor([[[0.0, 0.0, -1.0]]])
    t = torch.zeros(1, 1, 1)
    stats = {}
    for order in ([0, 1, 2], [2, 0, 1]):
        refs = r._gather(enc, np.array([order]), np.ones((1, 3), bool))
        stats[tuple(order)] = model._pool(t, model.ray_frames(point, direction, refs), refs, colours=True)[1][0, 0]
    a = stats[(0, 1, 2)]
    torch.testing.assert_close(a, stats[(2, 0, 1)], rtol=0, atol=1e-6)
    lam = float((a[0] - colours[1, 0]) / (colours[0, 0] - colours[1, 0]))
    assert 0.0 < lam < 1.0  # only the two references that see the point count
    np.testing.assert_allclose(a[:3].numpy(), lam * colours[0] + (1 - lam) * colours[1], atol=1e-5)
    spread = np.sqrt(lam * (1 - lam) * (colours[0] - colours[1]) ** 2 + 1e-6)
    np.testing.assert_allclose(a[3:].numpy(), spread, atol=1e-5)
    assert float(a[4]) < 2e-3  # the green channel agrees
    # grown from a model without it (here one reading the marcher and the angles), it renders as that one did
    start_cfg = replace(TINY, out_reads_marcher=True, out_reads_angles=True)
    start = UncertaintyNetwork(start_cfg).eval()
    grown = UncertaintyNetwork(replace(start_cfg, out_reads_colours=True)).eval()
    _grown_renders_as_it_was(grown, start, seed=4)
    with pytest.raises(ValueError, match="use_reference_rgb"):
        UncertaintyNetwork(replace(cfg, use_reference_rgb=False))


@torch.no_grad()
def test_place_is_the_final_points_height_horizontal_distance_ray_slope_and_distance():
    """``out_reads_place``: a ray from (2, 0, 1) straight down to x = (2, 0, -0.5) at
    t = 1.5 gives height −0.5, horizontal distance 2, d_z = −1 and t; MLP_out reads four
    more inputs, and a model grown to read them starts as it was."""
    from dataclasses import replace

    origins = torch.tensor([[[2.0, 0.0, 1.0], [0.0, 0.0, 0.5]]])
    directions = torch.tensor([[[0.0, 0.0, -1.0], [0.6, 0.8, 0.0]]])
    t = torch.tensor([[[1.5], [2.0]]])
    place = UncertaintyNetwork.place(origins, directions, t)[0]
    torch.testing.assert_close(place[0], torch.tensor([-0.5, 2.0, -1.0, 1.5]))
    torch.testing.assert_close(place[1], torch.tensor([0.5, 2.0, 0.0, 2.0]))
    torch.manual_seed(0)
    start = UncertaintyNetwork(TINY).eval()
    grown = UncertaintyNetwork(replace(TINY, out_reads_place=True)).eval()
    assert grown.mlp_out[0].in_features == start.mlp_out[0].in_features + UncertaintyNetwork.PLACE_FEATURES
    a = _grown_renders_as_it_was(grown, start, seed=5)
    grown.mlp_out[0].weight[:, -UncertaintyNetwork.PLACE_FEATURES:] = 0.5
    assert np.abs(_three_reference_render(grown, seed=5).uncertainty - a.uncertainty).max() > 1e-4


@torch.no_grad()
def test_a_model_grown_an_uncertainty_head_starts_as_it_was_and_its_colour_stays_with_mlp_out():
    """``uncertainty_hidden``: MLP_var takes over the log-variance. Grown from a model
    without it (and with an input switched on at once) the render is unchanged; changing
    MLP_var moves the uncertainty and leaves the colour alone."""
    from dataclasses import replace

    from arm_nbv.nn.network import initialise_from

    torch.manual_seed(2)
    start = UncertaintyNetwork(replace(TINY, out_reads_marcher=True)).eval()
    grown = UncertaintyNetwork(replace(TINY, out_reads_marcher=True, out_reads_angles=True,
                                       uncertainty_hidden=2 * TINY.out_hidden)).eval()
    a = _grown_renders_as_it_was(grown, start, seed=6)
    grown.mlp_var[4].weight.add_(0.3)
    c = _three_reference_render(grown, seed=6)
    assert np.abs(c.uncertainty - a.uncertainty).max() > 1e-4
    np.testing.assert_allclose(c.rgb.mean((1, 2)), a.rgb.mean((1, 2)), atol=0.05)  # mean colour barely moves
    # growing on from a model that has one keeps it
    again = UncertaintyNetwork(replace(grown.config, out_reads_colours=True)).eval()
    initialise_from(again, grown)
    np.testing.assert_allclose(_three_reference_render(again, seed=6).uncertainty, c.uncertainty, atol=1e-7)
    with pytest.raises(ValueError, match="uncertainty_hidden"):  # a head is not dropped
        initialise_from(UncertaintyNetwork(replace(again.config, uncertainty_hidden=0)), again)
    with pytest.raises(ValueError, match="uncertainty_hidden"):
        replace(TINY, uncertainty_hidden=TINY.out_hidden - 1)


def _three_reference_render(model, seed: int):
    """Two 8×8 target views rendered by ``model`` from three random 16×16 references."""
    intr = Intrinsics.from_fov(16, 16, 60.0)
    poses = _poses(5, center=(0, 0, 0), radius=1.0)
    imgs = np.random.default_rng(seed).random((5, 16, 16, 3)).astype(np.float32)
    return render(imgs[:3], poses[:3], intr, poses[3:], (8, 8), model, scene_center=(0, 0, 0), scene_radius=1.0)


def _grown_renders_as_it_was(grown, start, seed: int):
    """Grow ``grown`` from ``start`` (:func:`initialise_from`) and check that it renders
    what ``start`` does; returns ``start``'s render."""
    from arm_nbv.nn.network import initialise_from

    initialise_from(grown, start)
    a, b = _three_reference_render(start, seed=seed), _three_reference_render(grown, seed=seed)
    np.testing.assert_allclose(b.rgb, a.rgb, atol=1e-6)
    np.testing.assert_allclose(b.uncertainty, a.uncertainty, atol=1e-7)
    np.testing.assert_allclose(b.depth, a.depth, atol=1e-6)
    return a


@torch.no_grad()
def test_a_model_grown_to_read_the_marcher_state_starts_as_the_model_it_grew_from():
    """``initialise_from`` gives MLP_out zero weight on the marcher state it gains, so the
    grown model renders exactly what its start did; once that weight moves, the state counts."""
    from dataclasses import replace

    from arm_nbv.nn.network import initialise_from

    torch.manual_seed(0)
    start = UncertaintyNetwork(TINY).eval()
    grown = UncertaintyNetwork(replace(TINY, out_reads_marcher=True)).eval()
    assert grown.mlp_out[0].in_features == start.mlp_out[0].in_features + TINY.lstm_hidden
    initialise_from(grown, start)
    a, b = _three_reference_render(start, seed=2), _three_reference_render(grown, seed=2)
    np.testing.assert_allclose(b.rgb, a.rgb, atol=1e-6)
    np.testing.assert_allclose(b.uncertainty, a.uncertainty, atol=1e-7)
    np.testing.assert_allclose(b.depth, a.depth, atol=1e-6)
    grown.mlp_out[0].weight[:, -TINY.lstm_hidden:] = 0.5
    c = _three_reference_render(grown, seed=2)
    assert np.abs(c.uncertainty - a.uncertainty).max() > 1e-4
    np.testing.assert_allclose(c.depth, a.depth, atol=1e-6)  # the march itself is untouched
    with pytest.raises(ValueError, match="out_reads_marcher"):
        initialise_from(UncertaintyNetwork(replace(TINY, lstm_hidden=12)), start)


@torch.no_grad()
def test_a_marcher_reading_model_grown_to_read_the_view_angles_starts_as_it_was():
    """Growing ``out_reads_angles`` onto a model that already reads the marcher keeps every
    old column of MLP_out in place; the new ones start at zero weight."""
    from dataclasses import replace

    from arm_nbv.nn.network import initialise_from

    torch.manual_seed(1)
    march = replace(TINY, out_reads_marcher=True)
    start = UncertaintyNetwork(march).eval()
    grown = UncertaintyNetwork(replace(march, out_reads_angles=True)).eval()
    assert grown.mlp_out[0].in_features == start.mlp_out[0].in_features + UncertaintyNetwork.ANGLE_FEATURES
    initialise_from(grown, start)
    a, b = _three_reference_render(start, seed=3), _three_reference_render(grown, seed=3)
    np.testing.assert_allclose(b.rgb, a.rgb, atol=1e-6)
    np.testing.assert_allclose(b.uncertainty, a.uncertainty, atol=1e-7)
    grown.mlp_out[0].weight[:, -UncertaintyNetwork.ANGLE_FEATURES:] = 0.5
    c = _three_reference_render(grown, seed=3)
    assert np.abs(c.uncertainty - a.uncertainty).max() > 1e-4
    # from a model with neither input, both can be switched on at once
    bare = UncertaintyNetwork(TINY).eval()
    both = UncertaintyNetwork(replace(march, out_reads_angles=True)).eval()
    initialise_from(both, bare)
    d, e = _three_reference_render(bare, seed=3), _three_reference_render(both, seed=3)
    np.testing.assert_allclose(e.uncertainty, d.uncertainty, atol=1e-7)


@torch.no_grad()
def test_view_angles_are_the_cosines_between_the_target_ray_and_each_reference_ray():
    """Three references at known angles around a point at the origin; the target looks
    at it along one of them rotated by 10°. Expected: best cos 10°, mean of the three
    cosines, and the fraction of references whose image holds the point."""
    from dataclasses import replace


    model = UncertaintyNetwork(replace(TINY, out_reads_angles=True)).eval()
    r = Renderer(model)
    intr = Intrinsics.from_fov(16, 16, 60.0)
    elevations = np.radians([80.0, 50.0, 20.0])
    cams = [np.array([np.cos(e), 0.0, np.sin(e)]) * 2.0 for e in elevations]
    poses = np.stack([look_at(c, (0, 0, 0)) for c in cams]).astype(np.float32)
    enc = r.encode(np.zeros((3, 16, 16, 3), np.float32), poses, intr, scene_center=(0, 0, 0), scene_radius=1.0)
    refs = r._gather(enc, np.array([[0, 1, 2]]), np.ones((1, 3), bool))
    target_elev = np.radians(60.0)
    origin = torch.tensor([[[np.cos(target_elev) * 2.0, 0.0, np.sin(target_elev) * 2.0]]], dtype=torch.float32)
    direction = -origin / origin.norm(dim=-1, keepdim=True)
    frames = model.ray_frames(origin, direction, refs)
    t = torch.full((1, 1, 1), 2.0)
    best, mean, frac = model.view_angles(t, frames, refs)[0, 0].tolist()
    cosines = np.cos(np.radians([20.0, 10.0, 40.0]))
    assert best == pytest.approx(cosines.max(), abs=1e-5)
    assert mean == pytest.approx(cosines.mean(), abs=1e-5)
    assert frac == pytest.approx(1.0)
    # a point far off to the side projects into none of the images
    best, mean, frac = model.view_angles(torch.full((1, 1, 1), 2.0), model.ray_frames(
        origin + torch.tensor([[[0.0, 5.0, 0.0]]]), direction, refs), refs)[0, 0].tolist()
    assert (best, mean, frac) == (0.0, 0.0, 0.0)


@pytest.fixture(scope="module")
def tiny_setup():
    torch.manual_seed(0)
    model = UncertaintyNetwork(TINY).eval()
    intr = Intrinsics.from_fov(24, 24, 60.0)
    poses = _poses(7)
    imgs = np.random.default_rng(1).random((7, 24, 24, 3)).astype(np.float32)
    return model, intr, poses, imgs


def test_reference_order_does_not_change_the_output(tiny_setup):
    model, intr, poses, imgs = tiny_setup
    center, radius = (0.5, 0.0, 0.1), 0.4
    a = render(imgs[:5], poses[:5], intr, poses[5:], (8, 8), model, scene_center=center, scene_radius=radius)
    perm = [3, 0, 4, 2, 1]
    b = render(imgs[perm], poses[perm], intr, poses[5:], (8, 8), model, scene_center=center, scene_radius=radius)
    np.testing.assert_allclose(a.rgb, b.rgb, atol=1e-5)
    np.testing.assert_allclose(a.uncertainty, b.uncertainty, atol=1e-6)
    np.testing.assert_allclose(a.depth, b.depth, atol=1e-5)


@pytest.mark.parametrize("n_refs", [1, 2, 3, 4, 5, 6])
def test_any_number_of_references_works(tiny_setup, n_refs):
    model, intr, poses, imgs = tiny_setup
    res = render(imgs[:n_refs], poses[:n_refs], intr, poses[6:], (6, 5), model,
                 scene_center=(0.5, 0.0, 0.1), scene_radius=0.4)
    assert res.rgb.shape == (1, 6, 5, 3) and res.uncertainty.shape == (1, 6, 5) and res.depth.shape == (1, 6, 5)
    assert np.isfinite(res.rgb).all() and np.isfinite(res.depth).all()
    assert (res.uncertainty >= 0).all() and (res.uncertainty <= 0.25).all()
    # depth lies between the model's near and far bounds (normalised units × radius)
    assert (res.depth <= TINY.far * 0.4 + 1e-6).all() and (res.depth > 0).all()


def test_utility_with_padded_reference_lists_matches_per_view_calls(tiny_setup):
    model, intr, poses, imgs = tiny_setup
    r = Renderer(model)
    enc = r.encode(imgs[:5], poses[:5], intr, scene_center=(0.5, 0.0, 0.1), scene_radius=0.4)
    lists = [[0, 1, 2], [3, 4], [1, 2, 3, 4]]
    together = r.utility(enc, poses[:3], reference_indices=lists, rays_per_view=16, seed=3)
    alone = [r.utility(enc, poses[i : i + 1], reference_indices=[lists[i]], rays_per_view=16, seed=3)[0]
             for i in range(3)]
    assert together.shape == (3,)
    # the sampling noise differs between calls, the network output does not
    np.testing.assert_allclose(together, alone, rtol=0.1)
    full = r.utility(enc, poses[:3], reference_indices=lists, rays_per_view=None, resolution=(8, 8))
    assert full.shape == (3,) and (full >= 0).all() and (full <= 0.25).all()


def test_nearest_references_by_view_direction():
    center = np.zeros(3)
    refs = np.stack([look_at([np.cos(a), np.sin(a), 0.0], center) for a in np.radians([0, 90, 180, 270])])
    tgt = look_at([np.cos(np.radians(100)), np.sin(np.radians(100)), 0.0], center)[None]
    idx = nearest_references(refs, tgt, center, 2)
    assert idx.tolist() == [[1, 2]]


def test_scene_estimate_recovers_centre_and_radius():
    center = np.array([0.5, -0.1, 0.2])
    poses = _poses(6, center=center, radius=0.35)
    c, r = estimate_scene(poses)
    np.testing.assert_allclose(c, center, atol=1e-6)
    assert r == pytest.approx(0.35, rel=1e-6)


def test_bad_inputs_are_clear_errors(tiny_setup):
    model, intr, poses, imgs = tiny_setup
    r = Renderer(model)
    with pytest.raises(ValueError, match="one pose per reference"):
        r.encode(imgs[:3], poses[:2], intr)
    with pytest.raises(ValueError, match="intrinsics describe"):
        r.encode(imgs[:2, :10], poses[:2], intr)
    enc = r.encode(imgs[:2], poses[:2], intr, (0.5, 0, 0.1), 0.4)
    with pytest.raises(ValueError, match="out of range"):
        r.utility(enc, poses[:1], reference_indices=[[0, 5]])


def test_threads_below_one_are_a_clear_error_and_valid_counts_reach_torch():
    from arm_nbv.errors import ArmNbvError
    from arm_nbv.nn.runtime import set_threads

    before = torch.get_num_threads()
    with pytest.raises(ArmNbvError, match="--threads must be at least 1, got 0"):
        set_threads(0)
    try:
        set_threads(1)
        assert torch.get_num_threads() == 1
        set_threads(None)  # leaves it as it is
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)
