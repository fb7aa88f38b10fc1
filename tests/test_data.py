"""Rendered multi-view data: layout, split, determinism, resumption, geometry."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from arm_nbv.camera import project
from arm_nbv.data import DataOptions, load_object, list_objects, object_list, render_dataset
from arm_nbv.errors import ArmNbvError

OPTS = DataOptions(views=3, size=32)


def test_splits_never_mix():
    train = object_list("train")
    test = object_list("test")
    train_idx = {e.index for e in train if e.source.startswith("random:")}
    test_idx = {e.index for e in test}
    assert train_idx == set(range(900)) and test_idx == set(range(900, 1000))
    assert all(e.split == "train" for e in train) and all(e.split == "test" for e in test)
    names = {e.name for e in train} & {e.name for e in test}
    assert not names
    assert [e.split for e in object_list("5,899-901")] == ["train", "train", "test", "test"]
    with pytest.raises(ArmNbvError, match="out of 0-999"):
        object_list("1000")
    with pytest.raises(ArmNbvError, match="not train, test"):
        object_list("car")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    folders = render_dataset(out, object_list("7,903"), seed=3, opts=OPTS, progress=False)
    return out, folders


def test_layout_and_cameras_json(rendered):
    out, folders = rendered
    assert [f.relative_to(out).as_posix() for f in folders] == ["train/random_007", "test/random_903"]
    meta = json.loads((folders[0] / "cameras.json").read_text())
    for key in ("object", "split", "seed", "scene_center", "scene_radius", "intrinsics", "frames", "scale"):
        assert key in meta
    assert meta["object"] == "random:007" and meta["split"] == "train" and len(meta["frames"]) == 3
    for fr in meta["frames"]:
        for sub in ("rgb", "depth", "mask"):
            assert (folders[0] / fr[sub]).is_file()
    assert list_objects(out, "test") == [folders[1]]


def test_loaded_views_are_consistent_with_the_pinhole_model(rendered):
    _, folders = rendered
    ob = load_object(folders[0], depth=True, mask=True)
    assert ob.rgb.shape == (3, 32, 32, 3) and ob.rgb.dtype == np.uint8
    assert ob.intrinsics.width == 32 and ob.depth.shape == (3, 32, 32)
    for T in ob.camera_to_world:
        # rotation orthonormal, camera on the jittered hemisphere, the centre in view
        np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6)
        dist = np.linalg.norm(T[:3, 3] - ob.scene_center)
        assert 0.85 * ob.scene_radius - 1e-6 <= dist <= 1.2 * ob.scene_radius + 1e-6
        uv, z = project(ob.scene_center[None], T, ob.intrinsics)
        assert z[0] > 0 and np.all(np.abs(uv[0] - 16) < 8)
    # the object is seen, and its depth is about the camera distance (± the object's size)
    assert ob.mask.any(axis=(1, 2)).all()
    d_obj = ob.depth[ob.mask]
    assert np.all(d_obj > 0.1) and np.all(d_obj < 0.8)


def test_deterministic_for_a_seed_and_resumable(rendered, tmp_path):
    out, folders = rendered
    again = render_dataset(tmp_path, object_list("7"), seed=3, opts=OPTS, progress=False)
    a, b = load_object(folders[0]), load_object(again[0])
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_allclose(a.camera_to_world, b.camera_to_world)
    other = render_dataset(tmp_path / "other", object_list("7"), seed=4, opts=OPTS, progress=False)
    assert not np.allclose(load_object(other[0]).camera_to_world, a.camera_to_world)
    # resuming skips finished objects (their files are not rewritten)
    stamp = (again[0] / "cameras.json").stat().st_mtime_ns
    render_dataset(tmp_path, object_list("7"), seed=3, opts=OPTS, progress=False)
    assert (again[0] / "cameras.json").stat().st_mtime_ns == stamp
    # an unfinished folder (no cameras.json) is rendered again
    (again[0] / "cameras.json").unlink()
    assert render_dataset(tmp_path, object_list("7"), seed=3, opts=OPTS, progress=False) == again


def test_the_data_command_renders_what_render_dataset_does(rendered, tmp_path, capsys):
    """``arm-nbv data``: the options from ``--config`` under the flags given; the same
    object folder as :func:`render_dataset` with those options."""
    from arm_nbv.cli import build_parser
    from arm_nbv.commands import data as command
    from arm_nbv.errors import ConfigError

    _, folders = rendered

    def run(*words: str) -> int:
        argv = ["data", "--out", str(tmp_path / "out"), "--objects", "7", "--seed", "3", *words]
        return command.main(build_parser(argv).parse_args(argv))

    (tmp_path / "opts.yaml").write_text("views: 3\nsize: 64\n")
    assert run("--config", str(tmp_path / "opts.yaml"), "--size", "32") == 0  # OPTS: 3 views from the file, 32 px
    assert capsys.readouterr().out.strip() == f"1 of 1 objects rendered in {tmp_path / 'out'}"
    a, b = load_object(folders[0]), load_object(tmp_path / "out" / "train" / "random_007")
    np.testing.assert_array_equal(a.rgb, b.rgb)
    np.testing.assert_array_equal(a.camera_to_world, b.camera_to_world)
    (tmp_path / "bad.yaml").write_text("view: 3\n")
    with pytest.raises(ConfigError, match=f"^{re.escape(str(tmp_path / 'bad.yaml'))}, key 'view': unknown key"):
        run("--config", str(tmp_path / "bad.yaml"))
    with pytest.raises(ArmNbvError, match="need --views ≥ 1 and --size ≥ 8, got 0 and 200"):
        run("--views", "0")
