"""Tests of arm_nbv.arm_occlusion: the arm's share of a view, without rendering.

The reference is the simulator's own segmentation: at configurations where the UR5's
wrist camera sees its arm (found among random reachable views of the car), the share of
the image the arm covers and the share of the object's pixels it hides are counted in
PyBullet's render, with the arm and without it, and compared with the estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from arm_nbv.arm_occlusion import ArmOcclusion, Occlusion, drop_occluded
from arm_nbv.robot import Robot
from arm_nbv.scene import load_scene
from arm_nbv.sim import World
from arm_nbv.sim.render import render_view

# (q [rad], share of the image the arm covers, share of the object it hides) in PyBullet's render
VIEWS = [
    ([-2.315605, -2.593446, 2.403591, -0.416634, -1.081884, 1.100362], 0.377, 0.279),
    ([-2.822523, -2.750496, 2.46684, -0.224926, -1.45231, 1.636597], 0.713, 0.939),
    ([-0.004595, -0.298182, -2.559572, -2.934587, 1.7712, -3.035598], 0.301, 0.0),
    ([-2.328424, -2.657893, 2.339838, -0.32645, -1.123037, 0.314588], 0.249, 0.101),
    ([-0.068146, -1.999102, 1.931007, -1.723116, -1.731177, -0.166162], 0.0, 0.0),
]


@pytest.fixture(scope="module")
def world():
    with World(Robot("ur5"), load_scene("car")) as w:
        yield w


@pytest.fixture(scope="module")
def occlusion(world):
    return ArmOcclusion(world.robot, world.scene, world.intrinsics, world.camera.near)


@pytest.mark.parametrize("q, arm, hidden", VIEWS)
def test_estimate_matches_the_simulators_segmentation(world, occlusion, q, arm, hidden):
    world.set_configuration(q)
    cap = world.capture()
    _, _, seg = render_view(world._view_client, cap.camera_to_world, world.intrinsics, world.camera.near,
                            world.camera.far)
    object_alone = np.isin(seg, world._view_bodies.object_ids)
    true_hidden = (object_alone & cap.arm_mask).sum() / max(object_alone.sum(), 1)
    assert cap.arm_fraction == pytest.approx(arm, abs=2e-3) and true_hidden == pytest.approx(hidden, abs=2e-3)
    est = occlusion.measure(np.asarray(q), cap.camera_to_world)
    assert est.arm_fraction == pytest.approx(cap.arm_fraction, abs=0.02)
    assert est.hidden_fraction == pytest.approx(true_hidden, abs=0.03)
    # the FK camera pose gives the same (the planner has no simulator)
    fk = occlusion.measure(np.asarray(q))
    assert fk.arm_fraction == pytest.approx(est.arm_fraction, abs=1e-3)
    assert fk.hidden_fraction == pytest.approx(est.hidden_fraction, abs=1e-3)
    arm_mask, _ = occlusion.masks(np.asarray(q))
    assert arm_mask.mean() == pytest.approx(fk.arm_fraction)


def test_capture_arm_mask_is_the_arm_bodies_and_fraction_its_share(world):
    world.set_configuration(VIEWS[0][0])
    cap = world.capture()
    assert cap.arm_mask.dtype == bool and cap.arm_mask.shape == cap.mask.shape
    assert not (cap.arm_mask & cap.mask).any()
    assert cap.arm_fraction == pytest.approx(cap.arm_mask.mean())
    world.set_configuration(VIEWS[-1][0])
    assert world.capture().arm_fraction == 0.0


@dataclass(frozen=True)
class _Candidate:
    index: int
    q: np.ndarray
    camera_to_world: np.ndarray


class _FixedOcclusion:
    def __init__(self, hidden, image):
        self.hidden, self.image = hidden, image

    def measure(self, q, camera_to_world=None):
        return Occlusion(self.image[int(q[0])], self.hidden[int(q[0])])


def test_drop_occluded_keeps_the_candidates_within_the_shares():
    cands = [_Candidate(i, np.array([i]), np.eye(4)) for i in range(4)]
    occ = _FixedOcclusion({0: 0.5, 1: 0.0, 2: 0.2, 3: 0.21}, {0: 0.3, 1: 0.1, 2: 0.0, 3: 0.0})
    kept, found = drop_occluded(cands, occ, 0.2)
    assert [c.index for c in kept] == [1, 2] and found[0] == Occlusion(0.3, 0.5)
    assert [c.index for c in drop_occluded(cands, occ, max_image=0.0)[0]] == [2, 3]
    assert [c.index for c in drop_occluded(cands, occ, 0.2, 0.0)[0]] == [2]
    assert drop_occluded(cands, occ)[0] == cands  # no bound: every candidate
    kept, _ = drop_occluded(cands[:1] + cands[3:], occ, 0.1)  # none qualifies: the least hidden alone
    assert [c.index for c in kept] == [3]


def test_utility_leaves_the_arms_rays_out():
    """rank_by_utility with arm masks: nothing masked is the plain utility (the same ray
    grid); half the grid masked is the mean over the other half of the rendered grid."""
    from arm_nbv.camera import Intrinsics
    from arm_nbv.nn import Renderer, load_model
    from arm_nbv.scorer import _ray_grid, rank_by_utility
    from arm_nbv.views import Hemisphere, sample_global

    hemi = Hemisphere(center=np.array([0.45, 0.0, 0.1]), radius=0.4, min_elevation_deg=15.0, max_elevation_deg=90.0)
    rng = np.random.default_rng(3)
    refs = sample_global(hemi, 3, rng)
    cands = sample_global(hemi, 5, rng)
    K = Intrinsics.from_fov(32, 32, 50.0)
    v, u = np.mgrid[0:32, 0:32] / 32.0
    images = np.stack([np.stack([u, v, 0.5 * (u + v) * (k + 1) / 3], -1) for k in range(3)]).astype(np.float32)
    renderer = Renderer(load_model(None))
    args = dict(scene_center=hemi.center, scene_radius=hemi.radius, max_references=2, resolution=(12, 12),
                rays_per_view=36, prescreen_rays=None)
    plain = rank_by_utility(renderer, images, refs, K, cands, **args)
    grid = _ray_grid(36, (12, 12))
    assert grid == (6, 6)
    calls = []

    def nothing(positions, shape):
        calls.append((tuple(positions), shape))
        return np.zeros((len(positions), *shape), bool)

    none_masked = rank_by_utility(renderer, images, refs, K, cands, arm_masks=nothing, **args)
    np.testing.assert_allclose(none_masked.scores, plain.scores, rtol=1e-5, atol=1e-7)
    assert calls == [(tuple(range(5)), (6, 6))]

    def left_half(positions, shape):
        m = np.zeros((len(positions), *shape), bool)
        m[:, :, : shape[1] // 2] = True
        m[-1] = True  # the arm fills the last candidate's view
        return m

    halved = rank_by_utility(renderer, images, refs, K, cands, arm_masks=left_half, **args)
    unc = renderer.render(renderer.encode(images, refs, K, scene_center=hemi.center, scene_radius=hemi.radius),
                          cands, grid, max_references=2).uncertainty
    np.testing.assert_allclose(halved.scores[:-1], unc[:-1, :, 3:].reshape(4, -1).mean(1), rtol=1e-5, atol=1e-7)
    assert halved.scores[-1] == 0.0 and halved.order[-1] == 4
