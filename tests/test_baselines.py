"""The calibration baselines: volume rendering + ray entropy (Lee et al.) and the
confidence loss (Rosu et al.)."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from arm_nbv.camera import Intrinsics, look_at
from arm_nbv.nn import ModelConfig, UncertaintyNetwork
from arm_nbv.nn.confidence import ConfidenceRenderer, confidence_from_head, confidence_loss
from arm_nbv.nn.confidence import training_loss as confidence_training_loss
from arm_nbv.nn.volume import (VolumeConfig, VolumeNetwork, VolumeRenderer, composite, load_volume_model, ray_entropy,
                               sample_pdf, save_volume_checkpoint, training_loss, volume_loss)

SMALL = ModelConfig(input_height=16, input_width=16, encoder_channels=(8, 8), feature_dim=8, pe_frequencies=2,
                    feat_hidden=16, agg_dim=8, lstm_hidden=8, out_hidden=16, steps=4)


@pytest.mark.parametrize("n", [2, 7, 96])
def test_entropy_of_one_hot_is_zero_and_of_uniform_is_log_n(n):
    for k in (0, n - 1):
        assert float(ray_entropy(torch.eye(n, dtype=torch.float64)[k])) == pytest.approx(0.0, abs=1e-8)
    uniform = torch.full((3, n), 0.37, dtype=torch.float64)  # unnormalised: normalised first
    assert torch.allclose(ray_entropy(uniform), torch.full((3,), math.log(n), dtype=torch.float64), atol=1e-8)
    p = torch.softmax(torch.randn(5, n, dtype=torch.float64, generator=torch.Generator().manual_seed(n)), -1)
    h = ray_entropy(p)
    assert torch.allclose(h, -(p * p.log()).sum(-1), atol=1e-8)
    assert bool(((h > 0) & (h < math.log(n))).all())


def test_composite_of_an_opaque_sample_and_of_empty_space():
    t = torch.linspace(0.5, 2.0, 8, dtype=torch.float64)
    rgb = torch.rand(8, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    sigma = torch.zeros(8, dtype=torch.float64)
    sigma[3] = 1e6  # a wall at t[3]
    colour, depth, weights = composite(sigma, rgb, t)
    assert torch.allclose(weights, torch.eye(8, dtype=torch.float64)[3], atol=1e-6)
    assert torch.allclose(colour, rgb[3], atol=1e-6) and float(depth) == pytest.approx(float(t[3]))
    colour, _, weights = composite(torch.zeros(8, dtype=torch.float64), rgb, t)
    assert float(weights.sum()) == pytest.approx(0.0, abs=1e-9) and torch.allclose(colour, torch.zeros(3, dtype=torch.float64))
    # constant density σ over spacing δ: w_i = exp(-σ δ i)(1 - exp(-σ δ)) before the last sample
    sigma = torch.full((8,), 0.8, dtype=torch.float64)
    _, _, weights = composite(sigma, rgb, t)
    delta = float(t[1] - t[0])
    expected = [math.exp(-0.8 * delta * i) * (1 - math.exp(-0.8 * delta)) for i in range(7)]
    assert np.allclose(weights[:7].numpy(), expected, atol=1e-8)


def test_importance_samples_follow_the_coarse_weights():
    bins = torch.linspace(0.0, 4.0, 5, dtype=torch.float64).expand(2, 5)
    weights = torch.tensor([[0.0, 0.0, 1.0, 0.0], [1.0, 1.0, 1.0, 1.0]], dtype=torch.float64)
    s = sample_pdf(bins, weights, 16)
    inside = (s[0] >= 2.0 - 1e-3) & (s[0] <= 3.0 + 1e-3)
    assert bool(inside.all())
    # uniform pdf: deterministic quantiles are the inverse CDF of (k + 0.5) / n
    assert np.allclose(s[1].numpy(), 4.0 * (np.arange(16) + 0.5) / 16, atol=1e-3)
    r = sample_pdf(bins, weights, 200, torch.Generator().manual_seed(1), deterministic=False)
    assert bool((r[0] >= 2.0 - 1e-3).all() & (r[0] <= 3.0 + 1e-3).all())
    assert bool((r[:, 1:] >= r[:, :-1]).all())


def _scene(n_refs=3, size=24, seed=0):
    rng = np.random.default_rng(seed)
    intr = Intrinsics.from_fov(size, size, 50.0)
    poses = []
    for k in range(n_refs + 1):
        a = 2 * math.pi * k / (n_refs + 1)
        poses.append(look_at(np.array([0.6 * math.cos(a), 0.6 * math.sin(a), 0.4]), np.zeros(3)))
    images = rng.random((n_refs, size, size, 3)).astype(np.float32)
    return images, np.array(poses[:-1]), np.array(poses[-1:]), intr


def test_volume_network_renders_through_the_renderer_api_and_round_trips(tmp_path):
    torch.manual_seed(0)
    model = VolumeNetwork(SMALL, VolumeConfig(coarse_samples=8, fine_samples=4, head_hidden=16)).eval()
    assert not hasattr(model, "lstm") and hasattr(model, "encoder") and hasattr(model, "mlp_feat")
    images, ref_poses, target, intr = _scene()
    renderer = VolumeRenderer(model, chunk_points=500)
    enc = renderer.encode(images, ref_poses, intr, scene_center=np.zeros(3), scene_radius=0.75)
    res = renderer.render(enc, target, resolution=(6, 5))
    assert res.rgb.shape == (1, 6, 5, 3) and res.uncertainty.shape == (1, 6, 5) and res.depth.shape == (1, 6, 5)
    assert np.all((res.rgb >= 0) & (res.rgb <= 1))
    assert np.all((res.uncertainty >= -1e-6) & (res.uncertainty <= math.log(12) + 1e-5))
    # chunking does not change the result
    again = VolumeRenderer(model, chunk_points=10_000).render(enc, target, resolution=(6, 5))
    assert np.allclose(res.rgb, again.rgb, atol=1e-5) and np.allclose(res.uncertainty, again.uncertainty, atol=1e-5)
    save_volume_checkpoint(tmp_path / "v.pt", model, meta={"method": "entropy"})
    loaded = load_volume_model(tmp_path / "v.pt")
    res2 = VolumeRenderer(loaded).render(VolumeRenderer(loaded).encode(images, ref_poses, intr, np.zeros(3), 0.75),
                                         target, resolution=(6, 5))
    assert np.allclose(res.rgb, res2.rgb, atol=1e-6) and np.allclose(res.uncertainty, res2.uncertainty, atol=1e-6)
    from arm_nbv.errors import CheckpointError

    torch.save({"format": "something else"}, tmp_path / "x.pt")
    with pytest.raises(CheckpointError, match="not a volume-rendering checkpoint"):
        load_volume_model(tmp_path / "x.pt")


def _rays_and_refs(model, seed=0):
    images, ref_poses, target, intr = _scene(seed=seed)
    from arm_nbv.nn.render import Renderer

    r = Renderer(model)
    enc = r.encode(images, ref_poses, intr, np.zeros(3), 0.75)
    refs = r._gather(enc, np.array([[0, 1, 2]]), np.ones((1, 3), bool))
    # the renderer encodes in inference mode: plain copies of its tensors enter autograd
    refs = dataclasses.replace(refs, **{f.name: getattr(refs, f.name).clone() for f in dataclasses.fields(refs)
                                        if isinstance(getattr(refs, f.name), torch.Tensor)})
    g = torch.Generator().manual_seed(seed)
    o = torch.zeros(1, 10, 3) + torch.as_tensor(target[0, :3, 3] / 0.75, dtype=torch.float32)
    d = torch.nn.functional.normalize(-o + 0.1 * torch.randn(1, 10, 3, generator=g), dim=-1)
    y = torch.rand(1, 10, 3, generator=g)
    return o, d, refs, y


def test_volume_training_reduces_its_loss_and_trains_the_shared_modules():
    torch.manual_seed(1)
    model = VolumeNetwork(SMALL, VolumeConfig(coarse_samples=8, fine_samples=4, head_hidden=16)).train()
    o, d, refs, y = _rays_and_refs(model)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for _ in range(120):
        opt.zero_grad()
        loss = training_loss(model, o, d, refs, y, torch.Generator().manual_seed(0))
        loss.backward()
        assert model.mlp_feat[0].weight.grad.abs().sum() > 0 and model.head[0].weight.grad.abs().sum() > 0
        opt.step()
        losses.append(float(loss.detach()))
    assert min(losses[-10:]) < 0.5 * losses[0]
    with torch.no_grad():
        out = model.eval()(o, d, refs)
    assert float(volume_loss(out, y)) == pytest.approx(float(torch.mean((out.rgb_coarse - y) ** 2) + torch.mean((out.rgb - y) ** 2)))


def test_confidence_loss_matches_the_hand_computed_value_and_its_minimiser():
    rgb = torch.tensor([[0.2, 0.5, 0.9]])
    y = torch.tensor([[0.3, 0.5, 0.6]])
    q = torch.tensor([0.7])
    expected = abs(0.7 * (0.2 - 0.3)) / 3 + 0 + abs(0.7 * (0.9 - 0.6)) / 3 + 0.1 * 0.3**2
    assert float(confidence_loss(rgb, q, y)) == pytest.approx(expected, rel=1e-6)
    # minimiser over q: 1 - mean|rgb - y| / (2 λ)
    qs = torch.linspace(0, 1, 10001)
    losses = confidence_loss(rgb.expand(len(qs), 3), qs, y.expand(len(qs), 3))
    e = (0.1 + 0.0 + 0.3) / 3
    assert float(qs[losses.argmin()]) == pytest.approx(1 - e / 0.2, abs=1e-3)
    assert torch.allclose(confidence_from_head(torch.zeros(2, 3)), torch.full((2,), 0.5))


def test_confidence_training_lowers_its_loss_and_renders_uncertainty_in_0_1():
    torch.manual_seed(2)
    model = UncertaintyNetwork(SMALL).train()
    o, d, refs, y = _rays_and_refs(model, seed=3)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = None
    for _ in range(80):
        opt.zero_grad()
        loss = confidence_training_loss(model, o, d, refs, y)
        loss.backward()
        opt.step()
        first = float(loss.detach()) if first is None else first
    assert float(loss.detach()) < 0.9 * first
    images, ref_poses, target, intr = _scene(seed=3)
    renderer = ConfidenceRenderer(model.eval())
    res = renderer.render(renderer.encode(images, ref_poses, intr, np.zeros(3), 0.75), target, resolution=(4, 4))
    assert res.rgb.shape == (1, 4, 4, 3) and np.all((res.uncertainty > 0) & (res.uncertainty < 1))


@pytest.mark.parametrize("method", ["ours", "entropy", "confidence"])
def test_every_method_trains_saves_and_loads_through_one_interface(method, tmp_path):
    from arm_nbv.errors import ArmNbvError
    from arm_nbv.nn.loss import logistic_normal_nll
    from arm_nbv.nn.methods import build_model, load_method_renderer, method_of_checkpoint, save_method_checkpoint
    from arm_nbv.nn.methods import training_loss as method_loss

    torch.manual_seed(0)
    model = build_model(method, SMALL)
    torch.manual_seed(0)
    reference = UncertaintyNetwork(SMALL)
    # same seed, same initial encoder and MLP_feat for every method
    assert torch.equal(model.encoder.fuse.weight, reference.encoder.fuse.weight)
    assert torch.equal(model.mlp_feat[0].weight, reference.mlp_feat[0].weight)
    o, d, refs, y = _rays_and_refs(model)
    terms = method_loss(method, model, o, d, refs, y)
    depth = terms.depth
    assert depth.shape == (1, 10) and bool((depth >= SMALL.near - 1e-6).all() & (depth <= SMALL.far + 1e-6).all())
    assert terms.loss.requires_grad and 0 <= float(terms.mse.detach()) <= 1
    if method == "ours":
        mu, logvar, _ = model(o, d, refs)
        assert float(terms.loss.detach()) == pytest.approx(float(logistic_normal_nll(mu, logvar, y).mean().detach()),
                                                           rel=1e-6)
    with pytest.raises(dataclasses.FrozenInstanceError):
        terms.loss = terms.mse
    save_method_checkpoint(method, tmp_path / "m.pt", model, {"note": "x"})
    assert method_of_checkpoint(tmp_path / "m.pt") == method
    images, ref_poses, target, intr = _scene()
    renderer = load_method_renderer(method, tmp_path / "m.pt")
    res = renderer.render(renderer.encode(images, ref_poses, intr, np.zeros(3), 0.75), target, resolution=(4, 4))
    assert res.rgb.shape == (1, 4, 4, 3) and np.isfinite(res.uncertainty).all()
    other = "confidence" if method != "confidence" else "ours"
    if method != "entropy":
        with pytest.raises(ArmNbvError, match=f"trained with --method {method}"):
            load_method_renderer(other, tmp_path / "m.pt")


def test_volume_twin_shares_the_encoder_and_feature_mlp():
    from arm_nbv.nn.volume import volume_twin

    torch.manual_seed(5)
    model = UncertaintyNetwork(SMALL)
    twin = volume_twin(model)
    shared = [k for k in model.state_dict() if k.startswith(("encoder.", "mlp_feat."))]
    assert shared and all(torch.equal(model.state_dict()[k], twin.state_dict()[k]) for k in shared)
    images, ref_poses, _, intr = _scene()
    from arm_nbv.nn.render import Renderer

    enc_a = Renderer(model).encode(images, ref_poses, intr, np.zeros(3), 0.75)
    enc_b = VolumeRenderer(twin).encode(images, ref_poses, intr, np.zeros(3), 0.75)
    assert torch.allclose(enc_a.features, enc_b.features)


def test_parse_method_models_names_what_is_missing():
    from arm_nbv.errors import ArmNbvError
    from arm_nbv.evaluation.calibration_methods import parse_method_models

    assert parse_method_models("ours,entropy", ["entropy=e.pt"], None) == {"ours": None, "entropy": "e.pt"}
    assert parse_method_models("ours", ["ours=o.pt"], "default.pt") == {"ours": "o.pt"}
    with pytest.raises(ArmNbvError, match="--method-model confidence=PATH"):
        parse_method_models("ours,confidence", [], None)
    with pytest.raises(ArmNbvError, match="unknown method 'pixelnerf'"):
        parse_method_models("ours,pixelnerf", [], None)
    with pytest.raises(ArmNbvError, match="METHOD=PATH"):
        parse_method_models("entropy", ["entropy"], None)


def test_every_method_is_evaluated_on_the_same_test_sets(tmp_path):
    """Three methods on one rendered held-out object: the same sets (hence the same PSNR of
    the copied nearest reference for all), figures in range."""
    pytest.importorskip("arm_nbv.evaluation.calibration")
    from arm_nbv.data import DataOptions, object_list, render_dataset
    from arm_nbv.evaluation.calibration_methods import compare_methods, methods_table
    from arm_nbv.nn.methods import build_model, save_method_checkpoint

    folders = render_dataset(tmp_path / "data", object_list("950"), seed=0, opts=DataOptions(views=8, size=32),
                             progress=False)
    models = {}
    for method in ("ours", "entropy", "confidence"):
        torch.manual_seed(0)
        model = build_model(method, SMALL)
        if method == "entropy":
            model.volume = VolumeConfig(coarse_samples=8, fine_samples=4)
        save_method_checkpoint(method, tmp_path / f"{method}.pt", model)
        models[method] = str(tmp_path / f"{method}.pt")
    comp = compare_methods(models, folders, sets=6, references=3, resolution=8, seed=1, progress=False)
    res = comp["results"]
    assert comp["objects"] == ["random_950"] and all(len(r) == 1 for r in res.values())
    nearest = {m: r[0].psnr_nearest for m, r in res.items()}
    assert len(set(nearest.values())) == 1
    assert len({r[0].psnr for r in res.values()}) == 3  # but three different renderers
    rows, figures = methods_table(comp)
    assert [r["object"] for r in rows] == ["random_950", "mean"]
    for m in models:
        assert 0.0 <= figures[f"ause_{m}"] <= 1.0 and figures[f"psnr_{m}"] > 0
        assert math.isnan(figures[f"srcc_{m}"]) or -1.0 <= figures[f"srcc_{m}"] <= 1.0


@pytest.mark.parametrize("method", ["entropy", "confidence"])
def test_train_method_runs_the_shared_loop_and_resumes(method, tmp_path):
    """``arm-nbv train --method``: the baselines train in the same loop as ours (same data,
    batches, schedule), write loadable checkpoints, resume, and refuse another method."""
    from arm_nbv.data import DataOptions, object_list, render_dataset
    from arm_nbv.errors import CheckpointError
    from arm_nbv.nn.methods import load_method_renderer, method_of_checkpoint
    from arm_nbv.train import TrainConfig, train

    torch.set_num_threads(1)
    data = tmp_path / "data"
    render_dataset(data, object_list("11"), seed=0, opts=DataOptions(views=6, size=16), progress=False)
    tiny = ModelConfig(input_height=16, input_width=16, encoder_channels=(8, 8), feature_dim=8, pe_frequencies=2,
                       feat_hidden=16, agg_dim=8, lstm_hidden=8, out_hidden=16, steps=4)
    cfg = TrainConfig(model=tiny, steps=4, warmup_steps=1, objects_per_batch=1, rays_per_object=16, log_every=2,
                      checkpoint_minutes=100.0)
    out = tmp_path / "run"
    assert train(cfg, data, out, progress=False, method=method)["steps"] == 4
    assert method_of_checkpoint(out / "model.pt") == method
    renderer = load_method_renderer(method, out / "model.pt")
    assert type(renderer) is {"entropy": VolumeRenderer, "confidence": ConfidenceRenderer}[method]
    assert renderer.model.config == tiny  # the network trained here, not a default one
    longer = TrainConfig(**{**cfg.__dict__, "steps": 6})
    with pytest.raises(CheckpointError, match="other settings"):  # the settings are checked as for ours
        train(longer, data, out, progress=False, method=method, resume=True)
    again = train(cfg, data, out, progress=False, method=method, resume=True)
    assert again["steps"] == 4  # already finished: resumed at step 4, nothing left
    with pytest.raises(CheckpointError, match=f"trained with --method {method}"):
        train(cfg, data, out, progress=False, method="ours", resume=True)


def test_the_method_registry_holds_the_three_methods_and_names_them_for_an_unknown_one():
    from arm_nbv.errors import ArmNbvError
    from arm_nbv.nn.methods import METHODS, REGISTRY, LossSettings, get_method

    assert METHODS == ("ours", "entropy", "confidence") == tuple(REGISTRY)
    assert all(get_method(m) is REGISTRY[m] and get_method(REGISTRY[m]) is REGISTRY[m] for m in METHODS)
    with pytest.raises(ArmNbvError, match="unknown uncertainty method 'pixelnerf'; known: ours, entropy, confidence"):
        get_method("pixelnerf")
    views = LossSettings(view_weight=1.0)
    get_method("ours").check_settings(views)  # the view terms calibrate ours only
    with pytest.raises(ArmNbvError, match="confidence has its own loss"):
        get_method("confidence").check_settings(views)


def test_the_renderer_of_every_method_is_what_the_scorer_and_planners_need():
    from arm_nbv.nn.render import Renderer
    from arm_nbv.nn.volume import volume_twin
    from arm_nbv.planners import Ranking as planners_ranking
    from arm_nbv.scorer import Ranking, UtilityRenderer

    model = UncertaintyNetwork(SMALL).eval()
    for renderer in (Renderer(model), ConfidenceRenderer(model), VolumeRenderer(volume_twin(model))):
        assert isinstance(renderer, UtilityRenderer), type(renderer).__name__
    assert not isinstance(model, UtilityRenderer)  # a network alone does not encode or score
    assert planners_ranking is Ranking
