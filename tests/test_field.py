"""The offline voxel field: its rendering maths against hand computations, its gradient
against finite differences, checkpoints, run directories, and fits of a ray-cast scene."""

import json
import math
import os
from dataclasses import replace

import numpy as np
import pytest
import torch

from arm_nbv.camera import Intrinsics, look_at
from arm_nbv.errors import ArmNbvError, AssetError, CheckpointError
from arm_nbv.field import FieldConfig, FittedField, VoxelField, fit, score
from arm_nbv.field.runs import arm_pixels, load_run
from arm_nbv.field.rendering import composite, sample_distances
from arm_nbv.field.voxel_field import contract, uncontract

torch.set_num_threads(1)


# ------------------------------------------------------------------ maths
def test_composite_matches_a_hand_computation():
    # Two samples: σ = (1, 2) over gaps (0.5, 0.25): α1 = 1 − e^−0.5, T2 = e^−0.5, α2 = 1 − e^−0.5.
    sigma = torch.tensor([[1.0, 2.0]])
    delta = torch.tensor([[0.5, 0.25]])
    t = torch.tensor([[1.0, 1.5]])
    colour = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    bg = torch.tensor([0.0, 0.0, 1.0])
    out = composite(sigma, colour, t, delta, bg, far=4.0)
    a = 1 - math.exp(-0.5)
    w1, w2 = a, math.exp(-0.5) * a
    rest = 1 - w1 - w2
    assert out["weights"][0].tolist() == pytest.approx([w1, w2], abs=1e-7)
    assert out["colour"][0].tolist() == pytest.approx([w1, w2, rest], abs=1e-7)
    assert float(out["depth"][0]) == pytest.approx(w1 * 1.0 + w2 * 1.5 + rest * 4.0, abs=1e-6)
    assert rest == pytest.approx(math.exp(-1.0))  # transmittance through both: e^−(0.5 + 0.5)


def test_an_opaque_sample_hides_what_lies_behind_it():
    out = composite(torch.tensor([[1e4, 1e4]]), torch.tensor([[[0.2, 0.3, 0.4], [1.0, 1.0, 1.0]]]),
                    torch.tensor([[1.0, 2.0]]), torch.tensor([[1.0, 1.0]]), torch.ones(3), far=5.0)
    assert out["colour"][0].tolist() == pytest.approx([0.2, 0.3, 0.4], abs=1e-6)
    assert float(out["opacity"][0]) == pytest.approx(1.0)


def test_contraction_is_the_identity_inside_and_bounded_outside():
    inside = torch.tensor([[0.3, -0.9, 0.99], [1.0, 0.0, 0.0]])
    assert torch.allclose(contract(inside), inside)
    far = torch.tensor([[2.0, 1.0, 0.0], [1e6, -3.0, 2.0]])
    c = contract(far)
    assert c[0].tolist() == pytest.approx([1.5, 0.75, 0.0])  # (2 − 1/2)·u/2
    assert float(c.abs().max()) < 2.0 and float(c[1, 0]) == pytest.approx(2.0, abs=1e-5)
    u = torch.randn(200, 3, dtype=torch.float64) * 3
    assert torch.allclose(uncontract(contract(u)), u, atol=1e-9)


def test_samples_are_ordered_and_reach_the_far_plane():
    gen = torch.Generator().manual_seed(0)
    t, delta = sample_distances(torch.tensor([[0.0, 0.0, 3.0], [2.0, 0.0, 0.0]]), 0.1, 50.0, 16, 8, gen)
    assert torch.all(torch.diff(t, dim=1) > 0)
    assert torch.allclose(t[:, -1] + delta[:, -1], torch.full((2,), 50.0))
    assert float(t.min()) >= 0.1


def test_trilinear_interpolation_is_exact_on_a_linear_field_and_its_gradient_is_right():
    field = VoxelField(9)
    axis = torch.linspace(-2, 2, 9)
    c = torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
    with torch.no_grad():
        field.grid[:, 0] = c @ torch.tensor([0.5, -1.0, 2.0]) + 0.25  # linear: interpolation is exact
    points = torch.tensor([[0.1, -1.3, 0.77], [-1.99, 1.2, 0.13]])
    raw = field.trilinear(points)
    assert raw[:, 0].tolist() == pytest.approx((points @ torch.tensor([0.5, -1.0, 2.0]) + 0.25).tolist(), abs=1e-5)
    # d out / d grid against finite differences of a double-precision copy
    grid = torch.randn(9**3, 4, dtype=torch.float64)
    field.grid = grid.clone().requires_grad_(True)
    weights = torch.randn(2, 4, dtype=torch.float64)
    (field.trilinear(points.double()) * weights).sum().backward()
    analytic = field.grid.grad
    nonzero = analytic.abs().sum(1).nonzero().squeeze(1)
    assert len(nonzero) == 16  # eight vertices per point
    for v in nonzero[:6].tolist():
        for ch in (0, 2):
            e = torch.zeros_like(grid)
            e[v, ch] = 1e-6
            field.grid = (grid + e)
            up = float((field.trilinear(points.double()) * weights).sum())
            field.grid = (grid - e)
            down = float((field.trilinear(points.double()) * weights).sum())
            assert (up - down) / 2e-6 == pytest.approx(float(analytic[v, ch]), abs=1e-6)


def test_growing_the_grid_keeps_the_field():
    field = VoxelField(17)
    with torch.no_grad():
        field.grid.normal_()
    points = torch.rand(50, 3) * 3.6 - 1.8
    coarse = field.trilinear(points)
    # 33 = 2·16 + 1: every fine cell lies in one coarse cell, where the coarse field is
    # trilinear, so the fine grid's interpolation reproduces it exactly
    fine = field.grown(33)
    assert torch.allclose(fine.trilinear(points), coarse, atol=1e-5)
    assert fine.density_bias == field.density_bias and bool(fine.occupied.all())


def test_arm_pixels_read_the_arm_label():
    mask = np.array([[128, 255, 0], [0, 0, 128]], np.uint8)  # 0 arm, 128 rest, 255 object
    assert arm_pixels(mask).tolist() == [[False, False, True], [True, True, False]]
    assert arm_pixels(np.dstack([mask] * 3)).tolist() == arm_pixels(mask).tolist()


# ------------------------------------------------------------------ a ray-cast scene
SPHERE = (np.array([0.15, -0.1, 0.0]), 0.35)
BOX = (np.array([-0.45, 0.25, -0.15]), np.array([0.2, 0.2, 0.2]))  # centre, half-extents [m]
LIGHT = np.array([0.4, -0.3, 0.87]) / np.linalg.norm([0.4, -0.3, 0.87])
BACKGROUND = np.array([0.55, 0.6, 0.65])


def raycast(camera_to_world: np.ndarray, intr: Intrinsics, with_depth: bool = False):
    """``(H, W, 3)`` image of a sphere coloured by its height and a blue box, Lambert-shaded,
    before a plain background (no perspective effect on colour: a Lambertian scene); with
    ``with_depth`` also ``(H, W)`` depth along the optical axis (0 where the ray hits nothing)."""
    from arm_nbv.camera import rays

    o, d = rays(camera_to_world, intr)
    o, d = o.reshape(-1, 3), d.reshape(-1, 3)
    best = np.full(len(d), np.inf)
    colour = np.tile(BACKGROUND, (len(d), 1))
    c, r = SPHERE  # |o + t d − c|² = r²
    oc = o - c
    b = np.sum(oc * d, 1)
    disc = b**2 - (np.sum(oc * oc, 1) - r * r)
    t = np.where(disc > 0, -b - np.sqrt(np.maximum(disc, 0)), np.inf)
    hit = (t > 0) & (t < best)
    p = o + np.where(hit, t, 0.0)[:, None] * d
    n = (p - c) / r
    albedo = np.stack([0.9 * np.ones(len(d)), 0.5 + 0.4 * n[:, 2], 0.2 * np.ones(len(d))], 1)
    colour[hit] = (albedo * (0.35 + 0.65 * np.clip(n @ LIGHT, 0, 1))[:, None])[hit]
    best[hit] = t[hit]
    c, h = BOX  # slabs
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (c - h - o) / d, (c + h - o) / d
    tmin, tmax = np.minimum(t1, t2).max(1), np.maximum(t1, t2).min(1)
    hit = (tmax >= tmin) & (tmin > 0) & (tmin < best)
    face = np.argmax(np.minimum(t1, t2), 1)
    n = np.zeros_like(d)
    n[np.arange(len(d)), face] = -np.sign(d[np.arange(len(d)), face])
    colour[hit] = (np.array([0.15, 0.3, 0.9]) * (0.35 + 0.65 * np.clip(n @ LIGHT, 0, 1))[:, None])[hit]
    best[hit] = tmin[hit]
    rgb = colour.reshape(intr.height, intr.width, 3).astype(np.float32)
    if not with_depth:
        return rgb
    depth = np.where(np.isfinite(best), best * (d @ camera_to_world[:3, 2]), 0.0)  # ray length → optical axis
    return rgb, depth.reshape(intr.height, intr.width).astype(np.float32)


def ring(n: int, radius: float, elevation_deg: float, phase: float = 0.0) -> np.ndarray:
    az = phase + np.linspace(0, 2 * np.pi, n, endpoint=False)
    el = math.radians(elevation_deg)
    eyes = radius * np.stack([np.cos(az) * math.cos(el), np.sin(az) * math.cos(el), np.full(n, math.sin(el))], 1)
    return np.stack([look_at(e, np.zeros(3)) for e in eyes])


INTR = Intrinsics.from_fov(40, 40, 50.0)
TRAIN = np.concatenate([ring(6, 2.0, 20.0), ring(6, 2.0, 55.0, phase=0.5)])  # 12 views
TEST = np.concatenate([ring(2, 2.0, 35.0, phase=0.25), ring(2, 2.0, 45.0, phase=1.9)])
QUICK = FieldConfig(iterations=400, rays_per_batch=1024, inner_samples=64, outer_samples=8, resolutions=(32, 64),
                    grow_at=(0.3,), inner_scale=1.0, tv_weight=0.0)


def fit_scene(poses: np.ndarray, config: FieldConfig = QUICK) -> FittedField:
    images = np.stack([raycast(T, INTR) for T in poses])
    return fit(images, poses, INTR, np.zeros(3), 0.9, config, near=0.1, far=20.0)


def test_a_few_steps_fit_a_ray_cast_scene_better_than_none(tmp_path):
    images = np.stack([raycast(T, INTR) for T in TRAIN[:4]])
    assert 0.05 < float((images != BACKGROUND.astype(np.float32)).any(-1).mean()) < 0.8  # the objects are in view
    # a denser start than the defaults' (whose density takes a few hundred steps to grow)
    config = replace(QUICK, iterations=120, rays_per_batch=512, resolutions=(32,), grow_at=(), alpha_init=1e-2)
    fitted = fit(images, TRAIN[:4], INTR, np.zeros(3), 0.9, config, near=0.1, far=20.0)
    truth = np.stack([raycast(T, INTR) for T in TRAIN[:2]])
    p_fit, _, _ = score(fitted, TRAIN[:2], truth, INTR)
    empty = fit(images, TRAIN[:4], INTR, np.zeros(3), 0.9, replace(config, iterations=1), near=0.1, far=20.0)
    p_empty, _, _ = score(empty, TRAIN[:2], truth, INTR)
    assert fitted.iterations == 120 and p_fit.mean() > p_empty.mean() + 2.0
    # the checkpoint renders what the fitted field renders
    path = fitted.save(tmp_path / "field" / "checkpoint.pt")
    again = FittedField.load(path)
    a, _ = fitted.render(TEST[:1], INTR)
    b, _ = again.render(TEST[:1], INTR)
    assert np.array_equal(a, b) and again.config == config


def test_the_pixels_left_out_are_never_fitted():
    # the left-out half of every image is NaN: one of them in a batch would make the field NaN
    images = np.stack([raycast(T, INTR) for T in TRAIN[:3]])
    valid = np.zeros(images.shape[:3], bool)
    valid[:, :, : INTR.width // 2] = True
    images[~valid] = np.nan
    config = replace(QUICK, iterations=20, resolutions=(16,), grow_at=())
    fitted = fit(images, TRAIN[:3], INTR, np.zeros(3), 0.9, config, valid=valid, near=0.1, far=20.0)
    assert torch.isfinite(fitted.field.grid).all()
    with pytest.raises(ValueError, match="no valid pixel"):
        fit(images, TRAIN[:3], INTR, np.zeros(3), 0.9, config, valid=np.zeros_like(valid), near=0.1, far=20.0)


def test_the_arms_pixels_of_a_held_out_view_are_left_out_of_its_scores():
    from arm_nbv.evaluation.metrics import psnr_ssim_batch

    images = np.stack([raycast(T, INTR) for T in TRAIN[:4]])
    config = replace(QUICK, iterations=60, rays_per_batch=512, resolutions=(24,), grow_at=(), alpha_init=1e-2)
    fitted = fit(images, TRAIN[:4], INTR, np.zeros(3), 0.9, config, near=0.1, far=20.0)
    truth = np.stack([raycast(T, INTR) for T in TEST[:2]])
    arm = np.zeros(truth.shape[:3], bool)
    arm[0, 25:, 10:30] = True  # the arm reaching into the first view's lower edge
    seen = truth.copy()
    seen[arm] = (0.9, 0.1, 0.9)  # the arm's colour where the scene lies
    p_clean, s_clean, rendered = score(fitted, TEST[:2], truth, INTR)
    p_arm, s_arm, _ = score(fitted, TEST[:2], seen, INTR)
    p_left, s_left, _ = score(fitted, TEST[:2], seen, INTR, arm_mask=arm)
    assert p_arm[0] < p_clean[0] - 3.0  # counting the arm costs the field for what it never saw
    # left out, the arm's pixels weigh nothing: the clean image scored on the same pixels
    p_ref, s_ref = psnr_ssim_batch(rendered, truth, ~arm)
    assert p_left.tolist() == pytest.approx(p_ref.tolist(), abs=1e-9)
    assert s_left.tolist() == pytest.approx(s_ref.tolist(), abs=1e-9)
    assert p_left[1] == pytest.approx(p_clean[1], abs=1e-9) and s_left[1] == pytest.approx(s_clean[1], abs=1e-9)
    whole = np.zeros_like(arm)
    whole[0] = True  # a view the arm covers wholly has no score
    p_none, _, _ = score(fitted, TEST[:2], seen, INTR, arm_mask=whole)
    assert math.isnan(p_none[0]) and p_none[1] == pytest.approx(p_clean[1], abs=1e-9)


def test_depth_supervision_changes_the_fit_and_brings_its_depth_closer():
    pairs = [raycast(T, INTR, with_depth=True) for T in TRAIN[:6]]
    images, depth = np.stack([p[0] for p in pairs]), np.stack([p[1] for p in pairs])
    assert 0.05 < float((depth > 0).mean()) < 0.8
    config = replace(QUICK, iterations=100, rays_per_batch=512, resolutions=(32,), grow_at=(), alpha_init=1e-2)
    truth = [raycast(T, INTR, with_depth=True) for T in TEST[:2]]
    hit = np.stack([t[1] for t in truth]) > 0
    errors = {}
    for weight in (0.0, 0.1):
        fitted = fit(images, TRAIN[:6], INTR, np.zeros(3), 0.9, replace(config, depth_weight=weight), depth=depth,
                     near=0.1, far=20.0)
        _, d = fitted.render(TEST[:2], INTR)
        errors[weight] = float(np.abs(d - np.stack([t[1] for t in truth]))[hit].mean())
    assert FieldConfig().depth_weight == 0.0  # off unless asked for (`arm-nbv fit --depth`)
    assert errors[0.1] < 0.8 * errors[0.0], errors


@pytest.mark.slow
def test_twelve_views_fit_the_scene_and_six_fit_it_worse():
    truth = np.stack([raycast(T, INTR) for T in TEST])
    full = fit_scene(TRAIN)
    p_full, s_full, _ = score(full, TEST, truth, INTR)
    assert p_full.mean() >= 25.0, p_full
    half = fit_scene(TRAIN[::2])
    p_half, _, _ = score(half, TEST, truth, INTR)
    assert p_half.mean() < p_full.mean() - 0.3, (p_half, p_full)  # figures: docs/measurements.md
    assert s_full.mean() > 0.8, s_full


# ------------------------------------------------------------------ errors
def test_a_corrupt_or_foreign_checkpoint_is_refused_clearly(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(CheckpointError, match="not a readable torch checkpoint"):
        FittedField.load(bad)
    foreign = tmp_path / "network.pt"
    torch.save({"model": {"w": torch.zeros(2)}, "config": {}}, foreign)
    with pytest.raises(CheckpointError, match="not a voxel-field checkpoint"):
        FittedField.load(foreign)
    damaged = tmp_path / "damaged.pt"
    torch.save({"format": "arm-nbv voxel field", "version": 1, "field": {"resolution": 8}}, damaged)
    with pytest.raises(CheckpointError, match="damaged field checkpoint"):
        FittedField.load(damaged)
    with pytest.raises(CheckpointError, match="no such field checkpoint"):
        FittedField.load(tmp_path / "missing.pt")


def test_a_run_without_images_says_so(tmp_path, capsys):
    from arm_nbv.cli import main

    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "config.yaml").write_text("mission: {robot: ur5, object: car}\n")
    with pytest.raises(AssetError, match="no captured image"):
        load_run(tmp_path / "run")
    assert main(["fit", str(tmp_path / "run"), "--no-progress"]) == 2
    assert "no captured image" in capsys.readouterr().err
    with pytest.raises(AssetError, match="not a run directory"):
        load_run(tmp_path / "nowhere")
    assert issubclass(AssetError, ArmNbvError)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="grow_at"):
        FieldConfig(resolutions=(32, 64), grow_at=())
    with pytest.raises(ValueError, match="minutes"):
        FieldConfig(minutes=0)
    assert json.dumps(FieldConfig().__dict__, default=list)  # the config serialises


# ------------------------------------------------------------------ the sweep's report
def test_the_paired_report_of_a_sweep_matches_a_hand_computation(tmp_path):
    from arm_nbv.field.comparison import paired_differences, report
    from arm_nbv.sweep import MissionSpec, Outcome, result_path

    settings = {"offline_field": {"seeds": [0, 1]}}
    specs = [MissionSpec("car", "ur5", p, s, 20, settings) for p in ("uncertainty", "random") for s in (0, 1, 2)]
    field_psnr = {("uncertainty", 0): 22.0, ("uncertainty", 1): 21.0, ("uncertainty", 2): 23.0,
                  ("random", 0): 21.0, ("random", 1): 21.5, ("random", 2): 21.0}
    for spec in specs:
        v = field_psnr[(spec.planner, spec.seed)]
        result = {"offline_field": {"seeds": [0, 1], "psnr": [[v - 0.5, v + 0.5], [v, v]], "ssim": [[0.5, 0.5]] * 2}}
        path = result_path(tmp_path / "results", spec)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(Outcome(spec, True, result).to_record()))
    figures = report(specs, tmp_path / "results", tmp_path, reference="random")
    d = np.array([1.0, -0.5, 2.0])  # uncertainty − random per seed
    se = d.std(ddof=1) / math.sqrt(3)
    assert figures["dpsnr_field_uncertainty"] == pytest.approx(d.mean())
    assert figures["dpsnr_field_lo_uncertainty"] == pytest.approx(d.mean() - 4.302653 * se, abs=1e-4)  # t(0.975, 2)
    assert figures["field_psnr_random"] == pytest.approx(21.1666667)
    assert "dpsnr_field_random" not in figures
    assert "| uncertainty | 3 | 22.00 |" in (tmp_path / "table.md").read_text()
    assert (tmp_path / "plots" / "offline_field.png").stat().st_size > 1000
    only = paired_differences({"a": {1: 1.0}, "b": {1: 0.0}}, "b")["a"]
    assert only.pairs == 1 and only.wins == 1 and math.isnan(only.se)


@pytest.mark.slow
def test_eval_planners_fits_the_offline_field_through_a_local_ray_instance(tmp_path, capsys):
    pytest.importorskip("ray")
    from arm_nbv.cli import main
    from arm_nbv.sweep import load_results

    out = tmp_path / "eval"
    rc = main(["eval", "planners", "--objects", "car", "--planners", "random", "--seeds", "1", "--budget", "3",
               "--test-views", "2", "--resolution", "16", "16", "--eval-every", "2", "--offline-field",
               "--field-iterations", "20", "--ray", "local", "--out", str(out)])
    printed = capsys.readouterr().out
    assert rc == 0, printed
    records = load_results(out / "results")
    (record,) = records  # one mission: --seeds 1 is the missions' seeds, the fits have their own
    assert record["spec"]["seed"] == 0
    assert record["status"] == "ok" and record["worker"].rsplit(":", 1)[-1] != str(os.getpid())  # a Ray worker
    field = record["result"]["offline_field"]
    assert field["seeds"] == [0, 1] and field["iterations"] == [20, 20]
    psnr = np.array(field["psnr"])
    assert psnr.shape == (2, 20) and np.isfinite(psnr).all() and 5.0 < psnr.mean() < 40.0
    assert record["spec"]["settings"]["offline_field"]["iterations"] == 20
    last = json.loads(printed.strip().splitlines()[-1])
    assert last["field_psnr_random"] == pytest.approx(float(psnr.mean()), abs=1e-5)
    assert "Offline voxel field" in (out / "table.md").read_text()
