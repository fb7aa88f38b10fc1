"""The image-part split of experiments/calibration_parts.py, on views whose geometry is known."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from arm_nbv.camera import Intrinsics, look_at
from arm_nbv.data import ObjectViews

_SPEC = importlib.util.spec_from_file_location(
    "calibration_parts", Path(__file__).resolve().parents[1] / "experiments" / "calibration_parts.py")
parts = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(parts)


def _views(camera_to_world: np.ndarray, depth: float, mask: np.ndarray) -> ObjectViews:
    size = 16
    return ObjectViews(name="probe", split="test", rgb=np.zeros((1, size, size, 3), np.uint8),
                       camera_to_world=camera_to_world[None], intrinsics=Intrinsics.from_fov(size, size, 50.0),
                       scene_center=np.array([0.45, 0.0, 0.1]), scene_radius=0.4,
                       depth=np.full((1, size, size), depth, np.float32), mask=mask[None])


def test_a_view_straight_down_is_table_except_the_masked_object():
    mask = np.zeros((16, 16), bool)
    mask[6:10, 6:10] = True
    T = look_at(np.array([0.45, 0.0, 0.6]), np.array([0.45, 0.0, 0.1]), up=np.array([1.0, 0.0, 0.0]))
    split = parts.view_parts(_views(T, 0.5, mask), 0, 16, wall_distance=1.4)
    assert split["object"].sum() == 16 and not (split["object"] & split["table"]).any()
    assert split["table"].sum() == 256 - 16 and not split["walls"].any()


def test_a_level_view_of_a_wall_two_metres_away_is_all_wall():
    # the camera 0.5 m behind the object looks along +x at a wall 1.5 m beyond it: a 2 m z-depth
    T = look_at(np.array([-0.05, 0.0, 0.1]), np.array([1.0, 0.0, 0.1]))
    split = parts.view_parts(_views(T, 2.0, np.zeros((16, 16), bool)), 0, 16, wall_distance=1.4)
    assert split["walls"].all()
    # nearer than the wall distance (1.2 m beyond the object) it is not wall
    split = parts.view_parts(_views(T, 1.7, np.zeros((16, 16), bool)), 0, 16, wall_distance=1.4)
    assert not split["walls"].any()


def test_blurring_a_smooth_error_keeps_its_order_and_blurring_speckle_loses_it():
    yy, xx = np.mgrid[0:32, 0:32]
    smooth = np.exp(-((xx - 20.0) ** 2 + (yy - 12.0) ** 2) / (2 * 6.0 ** 2))
    assert parts.blurred_error_ause(smooth, 1.5) < 0.01
    speckle = np.random.default_rng(0).exponential(size=(32, 32))
    assert parts.blurred_error_ause(speckle, 1.5) > 0.3
    assert parts.blurred_error_ause(speckle, 1e-3) < 1e-6  # no blur: the error ranks itself


def test_nearest_references_are_drawn_among_the_test_views_nearest_and_never_the_test_view():
    # 12 cameras on a ring, 30° apart, all looking at the centre: the 4 nearest of view 0
    # are views 1, 11 (30°) and 2, 10 (60°)
    ring = [look_at(np.array([np.cos(a), np.sin(a), 0.5]), np.zeros(3)) for a in np.radians(np.arange(12) * 30.0)]
    poses = np.stack(ring)
    table = np.array([[5, 6, 7, 0]] * 40)
    out = parts.nearest_references(table, poses, np.zeros(3), 4, np.random.default_rng(0))
    assert (out[:, 3] == 0).all()
    assert set(out[:, :3].ravel()) == {1, 2, 10, 11}
    assert all(len(set(row[:3])) == 3 for row in out)
    with pytest.raises(ValueError, match="at least the 3 references"):
        parts.nearest_references(table, poses, np.zeros(3), 2, np.random.default_rng(0))


def test_angle_bins_pool_each_parts_error_over_its_uncertainty():
    poses = np.stack([look_at(np.array(eye, float), np.zeros(3)) for eye in
                      ([1, 0, 0.5], [1, 0.2, 0.5], [0, 1, 0.5], [-1, 0, 0.5])])
    axes = poses[:, :3, 2]
    expected = np.degrees(np.arccos(np.clip(axes[1] @ axes[0], -1, 1)))
    assert parts.nearest_angle(poses, [1, 2, 3], 0) == pytest.approx(expected)
    assert 5 < expected < 15
    per_view = {"angle": np.array([5.0, 10.0, 20.0, 50.0])}
    for part in parts.PARTS:
        per_view[f"err_{part}"] = np.array([1.0, 1.0, 3.0, 2.0])
        per_view[f"unc_{part}"] = np.array([2.0, 2.0, 3.0, 1.0])
    per_view["unc_walls"] = np.zeros(4)
    out = parts.binned_ratios(per_view, [0, 15, 30, 180])
    assert out["ratio_table_0-15"] == pytest.approx(0.5)  # (1 + 1) / (2 + 2)
    assert out["ratio_table_15-30"] == pytest.approx(1.0)
    assert out["ratio_object_30-180"] == pytest.approx(2.0)
    assert np.isnan(out["ratio_walls_0-15"])
    assert [out[f"views_{b}"] for b in ("0-15", "15-30", "30-180")] == [2, 1, 1]
