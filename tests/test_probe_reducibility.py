"""``probe_weights: reducibility``: a probe weighs by how much the network's uncertainty
there rises per radian when its nearest view is left out (a real, small network)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from arm_nbv.planners import (Collection, load_planner_config, make_planner, planner_needs, probe_directions,
                              probe_gains, probe_reducibility)
from arm_nbv.views import view_direction, view_pose

from test_backends import _images
from test_imagined_reduction import CAM, HEMI, _candidates, _direction, _renderer

VARIANT = "experiments/planner_variants/uncertainty-probes_reducible.yaml"


def _config(max_references=1, **fusion):
    return load_planner_config(VARIANT, max_references=max_references, rays_per_view=9, resolution=(6, 6),
                               fusion={"probe_weights": "reducibility", **fusion})


def test_a_probe_weighs_the_rise_of_its_uncertainty_without_its_nearest_view_over_the_angle_it_moves():
    renderer, config = _renderer(), _config(reducibility_floor_deg=1.0)
    taken = np.stack([view_pose(HEMI, _direction(a, 30)) for a in (0, 120, 240)])
    encoded = renderer.encode(_images(3, 32, 1), taken, CAM, HEMI.center_array, HEMI.radius)
    # probe 0: nearest view 0 (azimuth 0), next view 1 (120); probe 1: nearest view 1, next view 2
    probes = np.stack([view_pose(HEMI, _direction(a, 40)) for a in (50, 170)])
    got = probe_reducibility(renderer, encoded, probes, config)

    kwargs = dict(rays_per_view=9, resolution=(6, 6))
    with_nearest = renderer.utility(encoded, probes, reference_indices=[[0], [1]], **kwargs)
    without = renderer.utility(encoded, probes, reference_indices=[[1], [2]], **kwargs)
    d = view_direction(taken, HEMI)
    p = view_direction(probes, HEMI)
    angle = np.arccos(np.clip(p @ d.T, -1, 1))
    moved = np.array([angle[0, 1] - angle[0, 0], angle[1, 2] - angle[1, 1]])
    assert (moved > math.radians(1.0)).all()  # the floor does not apply here
    want = np.clip(without - with_nearest, 0, None) / moved
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-12)
    assert (without != with_nearest).all()  # the nearest view changes what the network predicts there
    # the probes' own utility, rendered already by the caller, gives the same weights
    given = renderer.utility(encoded, probes, max_references=1, **kwargs)
    np.testing.assert_array_equal(probe_reducibility(renderer, encoded, probes, config, given), got)
    # ... and the weights are taken from the utility given, not from a render of their own
    lower = np.asarray(given) - 0.01
    shifted = probe_reducibility(renderer, encoded, probes, config, lower)
    np.testing.assert_allclose(shifted, np.clip(without - lower, 0, None) / moved, rtol=1e-6, atol=1e-12)
    assert not np.allclose(shifted, got)


def test_the_floor_bounds_the_angle_and_one_image_gives_no_weight():
    renderer = _renderer()
    taken = np.stack([view_pose(HEMI, _direction(a, 30)) for a in (0, 4)])  # 4° apart
    encoded = renderer.encode(_images(2, 32, 2), taken, CAM, HEMI.center_array, HEMI.radius)
    probes = np.stack([view_pose(HEMI, _direction(a, 30)) for a in (-30, 90)])
    low = probe_reducibility(renderer, encoded, probes, _config(reducibility_floor_deg=1.0))
    high = probe_reducibility(renderer, encoded, probes, _config(reducibility_floor_deg=20.0))
    angle = np.sort(np.arccos(np.clip(view_direction(probes, HEMI) @ view_direction(taken, HEMI).T, -1, 1)), axis=1)
    moved = angle[:, 1] - angle[:, 0]
    assert (moved > math.radians(1.0)).all() and (moved < math.radians(4.0)).all()
    # the same rise of the uncertainty, over the angle the nearest view moves or over the floor
    assert (high > 0).any()
    np.testing.assert_allclose(low * moved, high * math.radians(20.0), rtol=1e-6, atol=1e-12)
    one = renderer.encode(_images(1, 32, 3), taken[:1], CAM, HEMI.center_array, HEMI.radius)
    assert (probe_reducibility(renderer, one, probes, _config()) == 0).all()
    with pytest.raises(ValueError, match="reducibility_floor_deg"):
        _config(reducibility_floor_deg=0.0)


def test_the_planner_weighs_the_probes_by_their_reducibility():
    renderer = _renderer()
    config = _config(max_references=2, probes=8)
    assert planner_needs(config) == frozenset({"renderer"})
    planner = make_planner(config, HEMI, renderer)
    col = Collection(CAM)
    for a, image in zip((0, 120, 240), _images(3, 32, 4)):
        col.add(image, view_pose(HEMI, _direction(a, 30)))
    dirs = np.stack([_direction(a, e) for a, e in ((60, 30), (-120, 40), (0, 80), (200, 15), (10, 35))])
    ranking = planner.select(_candidates([view_pose(HEMI, d) for d in dirs]), col, np.random.default_rng(0))
    encoded = col.encoded(renderer, HEMI.center_array, HEMI.radius)
    weights = probe_reducibility(renderer, encoded, planner.probe_poses, config)
    assert weights.max() > 0 and weights.min() < weights.max()
    want = probe_gains(dirs, view_direction(col.pose_array, HEMI), probe_directions(HEMI, 8), weights)
    np.testing.assert_allclose(ranking.scores, want, rtol=1e-9)
    assert list(ranking.order) == list(np.argsort(-want, kind="stable"))
    alike = probe_gains(dirs, view_direction(col.pose_array, HEMI), probe_directions(HEMI, 8), np.ones(8))
    assert not np.allclose(want, alike)  # the weights change the scores
