"""``uncertainty-reduction``: the uncertainty a candidate's image would remove at the
probes, as the network predicts it from an image it renders there (a real, small network)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from arm_nbv.camera import Intrinsics
from arm_nbv.errors import ArmNbvError
from arm_nbv.nn import Renderer, UncertaintyNetwork
from arm_nbv.nn.render import resize_images
from arm_nbv.planners import (Collection, imagined_reductions, load_planner_config, make_planner, planner_needs,
                              probe_directions, probe_gains)
from arm_nbv.views import Hemisphere, view_direction, view_pose

from test_backends import SMALL, _images

HEMI = Hemisphere(center=(0.5, 0.0, 0.1), radius=0.4, min_elevation_deg=10.0)
CAM = Intrinsics.from_fov(32, 32, 60.0)


def _direction(azimuth_deg, elevation_deg):
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])


def _renderer():
    torch.manual_seed(5)
    return Renderer(UncertaintyNetwork(dataclasses.replace(SMALL, steps=3)).eval(), backend="eager")


def _config(**fusion):
    return load_planner_config("experiments/planner_variants/uncertainty-reduction.yaml", max_references=1,
                               rays_per_view=9, resolution=(6, 6), fusion={"imagined_resolution": (8, 8), **fusion})


def _candidates(poses):
    from arm_nbv.reach import Reason, ReachResult

    return [ReachResult(index=i, target=p, reason=Reason.REACHABLE, q=np.zeros(6), roll=0.0, camera_to_world=p)
            for i, p in enumerate(poses)]


def test_a_candidate_scores_what_its_imagined_image_takes_off_the_probes_it_would_be_nearest_to():
    renderer, config = _renderer(), _config()
    taken = np.stack([view_pose(HEMI, _direction(a, 30)) for a in (0, 120, 240)])
    encoded = renderer.encode(_images(3, 32, 1), taken, CAM, HEMI.center_array, HEMI.radius)
    probes = np.stack([view_pose(HEMI, _direction(a, 40)) for a in (50, 180)])
    # nearer to probe 0 than the views taken (so the probe's nearest), farther from probe 1
    # than its nearest view; and one that is nearest to neither probe
    near0, neither = view_pose(HEMI, _direction(50, 45)), view_pose(HEMI, _direction(300, 10))
    got = imagined_reductions(renderer, encoded, np.stack([near0, neither]), probes, config)
    assert got[1] == 0.0  # enters no probe's nearest view: nothing rendered again, nothing removed

    # by hand: render the candidate, take it as a reference, render probe 0 from its nearest view and it
    kwargs = dict(rays_per_view=9, resolution=(6, 6), samples=400)
    before = renderer.utility(encoded, probes, max_references=1, **kwargs)
    image = renderer.render(encoded, np.stack([near0, neither]), (8, 8), max_references=1).rgb[:1]  # drawn together
    grown = renderer.encode_more(encoded, resize_images(image, 32, 32), near0[None])
    after = renderer.utility(grown, probes[:1], reference_indices=[[0, 3]], **kwargs)  # view 0 (azimuth 0) is nearest
    assert got[0] == pytest.approx((before[0] - after[0]) / 2, rel=1e-6)
    assert abs(got[0]) > 1e-6  # the imagined reference changed the probe's uncertainty


def test_the_planner_imagines_the_screened_candidates_and_orders_the_rest_by_probe_coverage():
    renderer = _renderer()
    config = _config(reduction_screen=2, probes=6)
    planner = make_planner(config, HEMI, renderer)
    assert planner.name == "uncertainty-reduction" and planner_needs(config) == frozenset({"renderer"})
    col = Collection(CAM)
    for a, image in zip((0, 120), _images(2, 32, 4)):
        col.add(image, view_pose(HEMI, _direction(a, 30)))
    dirs = [_direction(a, e) for a, e in ((60, 30), (-120, 40), (0, 80), (200, 15), (10, 35))]
    ranking = planner.select(_candidates([view_pose(HEMI, d) for d in dirs]), col, np.random.default_rng(0))
    geometric = probe_gains(np.stack(dirs), view_direction(col.pose_array, HEMI), probe_directions(HEMI, 6), np.ones(6))
    by_geometry = list(np.lexsort((np.arange(5), -geometric)))
    screened = by_geometry[:2]
    assert sorted(ranking.order) == list(range(5))
    assert set(ranking.order[:2]) == set(screened) and list(ranking.order[2:]) == by_geometry[2:]
    assert np.isnan(ranking.scores[by_geometry[2:]]).all() and np.isfinite(ranking.scores[screened]).all()
    assert ranking.scores[ranking.order[0]] >= ranking.scores[ranking.order[1]]
    encoded = col.encoded(renderer, HEMI.center_array, HEMI.radius)
    poses = np.stack([view_pose(HEMI, dirs[i]) for i in screened])
    np.testing.assert_allclose(ranking.scores[screened],
                               imagined_reductions(renderer, encoded, poses, planner.probe_poses, config), rtol=1e-6)


def test_the_strategy_needs_the_renderer_and_refuses_a_screen_of_none():
    with pytest.raises(ArmNbvError, match="needs the renderer"):
        make_planner(_config(), HEMI)
    with pytest.raises(ValueError, match="reduction_screen"):
        _config(reduction_screen=0)
    with pytest.raises(ValueError, match="imagined_resolution"):
        _config(imagined_resolution=(0, 8))
