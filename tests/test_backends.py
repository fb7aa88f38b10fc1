"""The runtimes of the renderer's march: each installed one renders what torch eager
float32 renders (1e-3 per pixel, rankings with Spearman ≥ 0.99), the restructured march
is the reference's function, and the reference cache encodes each image once."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from scipy.stats import spearmanr

from arm_nbv.camera import Intrinsics, look_at
from arm_nbv.nn import ModelConfig, ReferenceCache, Renderer, UncertaintyNetwork, load_model
from arm_nbv.nn import backends
from arm_nbv.nn.backends import UnknownBackendError, installed_backends, resolve_backend
from arm_nbv.nn.march import Marcher, MarchInputs

SMALL = ModelConfig(input_height=16, input_width=16, encoder_channels=(8, 8), feature_dim=8, pe_frequencies=2,
                    feat_hidden=16, agg_dim=8, lstm_hidden=8, out_hidden=16, steps=4, out_reads_marcher=True,
                    out_reads_angles=True)
# exporting a graph to another runtime takes tens of seconds: those run with the slow tests
FAST = [b if b == "torch" else pytest.param(b, marks=pytest.mark.slow)
        for b in installed_backends() if b not in ("eager", "torch-compile")]
CENTER = np.array([0.5, 0.0, 0.1])


def _poses(n: int, seed: int, radius: float = 0.4) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        az, el = rng.uniform(0, 2 * np.pi), rng.uniform(0.3, 1.3)
        eye = CENTER + radius * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        out.append(look_at(eye, CENTER))
    return np.stack(out)


def _images(n: int, size: int, seed: int) -> np.ndarray:
    """Smooth random images (blobs of colour), so that features vary across a view."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size] / size
    out = np.zeros((n, size, size, 3), np.float32)
    for i in range(n):
        for _ in range(6):
            cx, cy, s = rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(0.05, 0.3)
            out[i] += rng.uniform(0, 0.6, 3) * np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * s * s))[..., None]
    return np.clip(out, 0.0, 1.0)


def _agree(model, name: str, images, poses, targets, resolution, max_references: int):
    intr = Intrinsics.from_fov(images.shape[2], images.shape[1], 60.0)
    out = {}
    for b in ("eager", name):
        r = Renderer(model, backend=b)
        enc = r.encode(images, poses, intr, CENTER, 0.4)
        out[b] = r.render(enc, targets, resolution, max_references=max_references)
    ref, got = out["eager"], out[name]
    assert np.abs(got.rgb - ref.rgb).max() <= 1e-3
    assert np.abs(got.uncertainty - ref.uncertainty).max() <= 1e-3
    assert spearmanr(got.utility, ref.utility).statistic >= 0.99
    return ref, got


@pytest.mark.parametrize("name", FAST)
def test_each_installed_backend_matches_eager_on_a_small_model(name):
    torch.manual_seed(0)
    model = UncertaintyNetwork(SMALL).eval()
    ref, _ = _agree(model, name, _images(4, 32, 0), _poses(4, 0), _poses(12, 1), (6, 6), 3)
    assert np.ptp(ref.utility) > 0  # the views differ: the ranking is not a tie


@pytest.fixture(scope="module")
def scene():
    """Four PyBullet images of the car at 64 px and 16 candidate views around them."""

    from arm_nbv.scene import load_camera_config, load_scene
    from arm_nbv.sim.objects import render_scene_views
    from arm_nbv.views import sample_global, sample_local

    sc = load_scene("car")
    hemi, cam = sc.hemisphere, load_camera_config()
    intr = Intrinsics.from_fov(64, 64, cam.fov_deg)
    rng = np.random.default_rng(3)
    poses = sample_global(hemi, 4, rng)
    images = render_scene_views(sc, poses, intr, cam.near, cam.far)
    return dict(images=images, poses=poses, intr=intr, center=hemi.center_array, radius=hemi.radius,
                candidates=sample_local(hemi, poses[-1], 16, rng))


@pytest.mark.parametrize("name", FAST)
def test_each_installed_backend_matches_eager_on_the_shipped_model(scene, name):
    torch.set_num_threads(1)
    model = load_model()
    out = {}
    for b in ("eager", name):
        r = Renderer(model, backend=b)
        enc = r.encode(scene["images"], scene["poses"], scene["intr"], scene["center"], scene["radius"])
        out[b] = r.render(enc, scene["candidates"], (8, 8), max_references=3)
    ref, got = out["eager"], out[name]
    assert np.abs(got.rgb - ref.rgb).max() <= 1e-3
    assert np.abs(got.uncertainty - ref.uncertainty).max() <= 1e-3
    assert np.abs(got.depth - ref.depth).max() <= 1e-3 * scene["radius"] * 10
    assert spearmanr(got.utility, ref.utility).statistic >= 0.99


@pytest.mark.slow
def test_torch_compile_matches_eager_on_a_small_model():
    torch.manual_seed(0)
    _agree(UncertaintyNetwork(SMALL).eval(), "torch-compile", _images(4, 32, 0), _poses(4, 0), _poses(8, 1),
           (4, 4), 3)


@pytest.mark.parametrize("switch", ["photo_consistency", "out_reads_colours", "out_reads_place",
                                    "uncertainty_hidden"])
def test_the_march_is_the_reference_function_with_every_input_switched_on(switch):
    value = 16 if switch == "uncertainty_hidden" else True
    torch.manual_seed(1)
    model = UncertaintyNetwork(dataclasses.replace(SMALL, **{switch: value})).eval()
    _agree(model, "torch", _images(5, 32, 2), _poses(5, 2), _poses(10, 3), (5, 5), 4)


def test_the_dense_and_the_sparse_march_agree_to_rounding():
    """Skipping the pairs no reference sees changes nothing but float rounding."""
    torch.manual_seed(2)
    model = UncertaintyNetwork(SMALL).eval()
    r = Renderer(model, backend="torch")
    images, poses = _images(4, 32, 4), _poses(4, 4)
    intr = Intrinsics.from_fov(32, 32, 60.0)
    enc = r.encode(images, poses, intr, CENTER, 0.4)
    targets, cam, h, w, idx, mask, norm = r._prepare_targets(enc, _poses(6, 5), (6, 6), None, None, 3)
    from arm_nbv.camera import rays

    o = torch.tensor(np.stack([rays(n, cam)[0].reshape(-1, 3) for n in norm]), dtype=torch.float32)
    d = torch.tensor(np.stack([rays(n, cam)[1].reshape(-1, 3) for n in norm]), dtype=torch.float32)
    refs = r._gather(enc, idx, mask)
    inputs = MarchInputs(o, d, refs.rotation, refs.translation, refs.intrinsics, refs.mask, refs.index)
    table = enc.feature_table()
    with torch.inference_mode():
        outs = [Marcher(model, dense=dense)(*inputs.as_tuple(), table.features, table.rgb, table.image_size,
                                            table.feature_size) for dense in (False, True)]
        ref = model(o, d, refs)
    for a, b, c in zip(*outs, ref):
        assert torch.allclose(a, b, atol=1e-4) and torch.allclose(a, c, atol=1e-4)


def test_an_unknown_backend_names_the_installed_ones():
    with pytest.raises(UnknownBackendError) as err:
        Renderer(UncertaintyNetwork(SMALL), backend="tensorrt")
    msg = str(err.value)
    assert "'tensorrt'" in msg and "installed: auto, eager, torch" in msg
    assert resolve_backend(None) == resolve_backend("auto") in installed_backends()


def test_an_uninstalled_backend_says_what_to_install(monkeypatch):
    monkeypatch.setattr(backends, "_missing", lambda name: "onnxruntime" if name == "onnxruntime" else None)
    with pytest.raises(UnknownBackendError, match=r"needs the Python package 'onnxruntime'.*installed: auto, eager"):
        resolve_backend("onnxruntime")
    assert "onnxruntime" not in installed_backends()


def test_auto_falls_back_to_eager_when_nothing_faster_is_installed(monkeypatch):
    monkeypatch.setattr(backends, "PREFERENCE", ("openvino",))
    monkeypatch.setattr(backends, "_missing", lambda name: "openvino" if name.startswith("openvino") else None)
    assert resolve_backend("auto") == "eager"


def test_the_cache_ranks_as_encoding_from_scratch():
    torch.manual_seed(3)
    model = UncertaintyNetwork(SMALL).eval()
    r = Renderer(model)
    images, poses, targets = _images(5, 32, 6), _poses(5, 6), _poses(10, 7)
    intr = Intrinsics.from_fov(32, 32, 60.0)
    cache = ReferenceCache(r)
    cache.encoded(images[:2], poses[:2], intr, CENTER, 0.4)
    cache.encoded(images[:4], poses[:4], intr, CENTER, 0.4)
    grown = cache.encoded(list(images), poses, intr, CENTER, 0.4)
    assert cache.encoded_images == 5 and len(grown) == 5
    assert cache.encoded(images, poses, intr, CENTER, 0.4) is grown  # nothing new: nothing encoded
    scratch = r.encode(images, poses, intr, CENTER, 0.4)
    u_grown = r.utility(grown, targets, max_references=3, rays_per_view=16)
    u_scratch = r.utility(scratch, targets, max_references=3, rays_per_view=16)
    np.testing.assert_allclose(u_grown, u_scratch, rtol=1e-5, atol=1e-7)
    assert list(np.argsort(-u_grown)) == list(np.argsort(-u_scratch))
    # another scene frame does not reuse the features
    cache.encoded(images, poses, intr, CENTER + 0.01, 0.4)
    assert cache.encoded_images == 10


def test_the_environment_names_the_default(monkeypatch):
    monkeypatch.setenv("ARM_NBV_BACKEND", "eager")
    assert resolve_backend(None) == "eager" and Renderer(UncertaintyNetwork(SMALL)).backend.name == "eager"
    monkeypatch.setenv("ARM_NBV_BACKEND", "nope")
    with pytest.raises(UnknownBackendError, match="'nope'"):
        resolve_backend("auto")


def test_training_mode_marches_the_reference_function_with_its_gradients():
    """In training mode the forward is the restructured march: same outputs, same gradients."""
    import copy

    from arm_nbv.camera import invert_pose
    from arm_nbv.nn import References

    torch.manual_seed(4)
    model = UncertaintyNetwork(dataclasses.replace(SMALL, out_reads_colours=True))
    V, K, R = 3, 3, 24
    images = torch.tensor(_images(V * K, 16, 8)).permute(0, 3, 1, 2).contiguous()
    cams = _poses(V * K, 9, radius=1.0)
    cams[:, :3, 3] -= CENTER  # the normalised frame: the scene centre at the origin, radius 1
    w2c = torch.tensor(invert_pose(cams), dtype=torch.float32).reshape(V, K, 4, 4)
    eye = torch.tensor(_poses(V, 10, radius=1.0)[:, :3, 3] - CENTER, dtype=torch.float32)
    o = eye[:, None].expand(V, R, 3).contiguous()
    d = torch.nn.functional.normalize(-o + 0.3 * torch.randn(V, R, 3), dim=-1)
    intr = torch.tensor([16.0, 16.0, 8.0, 8.0]).expand(V, K, 4)
    grads, outs = [], []
    for train in (True, False):
        m = copy.deepcopy(model).train(train)
        refs = References(maps=m.sampling_map(images), rgb=images, image_size=(16, 16), rotation=w2c[..., :3, :3],
                          translation=w2c[..., :3, 3], intrinsics=intr, mask=torch.ones(V, K, dtype=torch.bool))
        mu, logvar, t = m(o, d, refs)
        ((mu ** 2).mean() + logvar.mean() + t.mean()).backward()
        outs.append((mu.detach(), logvar.detach(), t.detach()))
        grads.append({n: p.grad for n, p in m.named_parameters()})
    for a, b in zip(*outs):
        assert torch.allclose(a, b, atol=1e-4)
    assert grads[1]["encoder.stages.0.0.weight"].abs().max() > 0  # the features learn through the march
    for n, g in grads[1].items():
        assert torch.nn.functional.cosine_similarity(grads[0][n].flatten(), g.flatten(), dim=0) > 0.999, n


def test_run_and_eval_refuse_an_unknown_backend_naming_the_installed_ones(tmp_path, capsys):
    from arm_nbv import cli
    from arm_nbv.nn.backends import installed_backends

    out = tmp_path / "run"
    assert cli.main(["run", "--backend", "tensorrt", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "tensorrt" in err and all(name in err for name in installed_backends()), err
    assert not out.exists()
    assert cli.main(["eval", "planners", "--backend", "tensorrt", "--out", str(tmp_path / "eval")]) == 2
    assert "tensorrt" in capsys.readouterr().err
