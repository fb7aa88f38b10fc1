"""Surface coverage against values derived by hand: a sphere seen from a known distance,
an occluder in front of it, the faces of a box weighted by their area."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from arm_nbv.camera import Intrinsics, look_at, rays
from arm_nbv.evaluation.coverage import coverage_curve, sample_scene_surface, sample_surface, seen_points

R, D = 0.1, 0.4  # sphere radius, camera distance from its centre [m]
K = Intrinsics.from_fov(160, 160, 50.0)


def _sphere(count=20000, seed=0):
    import trimesh

    mesh = trimesh.creation.icosphere(subdivisions=5, radius=R)
    return sample_surface(mesh.vertices, mesh.faces, count, np.random.default_rng(seed))


def _sphere_depth(camera_to_world, far=3.0):
    """Depth along the optical axis of the sphere of radius R at the origin, ray by ray."""
    o, d = rays(camera_to_world, K)
    b = np.sum(o * d, -1)
    disc = b * b - (np.sum(o * o, -1) - R * R)
    t = -b - np.sqrt(np.clip(disc, 0, None))
    return np.where(disc > 0, t * (d @ camera_to_world[:3, 2]), far)


def _expected_share(max_incidence_deg=75.0):
    """Area share of the sphere whose normal is within the angle of the camera at D:
    cos β(α) = (D cos α − R) / |camera − point| for the point at polar angle α."""
    def cos_beta(alpha):
        return (D * math.cos(alpha) - R) / math.sqrt(D * D + R * R - 2 * D * R * math.cos(alpha))

    alpha = brentq(lambda a: cos_beta(a) - math.cos(math.radians(max_incidence_deg)), 0.0, math.pi / 2)
    return (1 - math.cos(alpha)) / 2


def test_a_sphere_seen_from_one_side_is_covered_as_derived():
    samples = _sphere()
    pose = look_at(np.array([D, 0.0, 0.0]), np.zeros(3))
    seen = seen_points(samples, _sphere_depth(pose), pose, K)
    # the derivation: the cap up to α* = 61.0° (the horizon is at acos(R / D) = 75.5°)
    assert _expected_share() == pytest.approx((1 - math.cos(math.radians(61.0))) / 2, abs=1e-3)
    assert seen.mean() == pytest.approx(_expected_share(), abs=0.01)
    # at most 60° from the normal: a smaller cap, as derived
    assert seen_points(samples, _sphere_depth(pose), pose, K, 60.0).mean() == pytest.approx(_expected_share(60.0),
                                                                                             abs=0.01)
    # every point seen faces the camera
    assert np.all(samples.points[seen] @ np.array([1.0, 0, 0]) > 0)


def test_an_occluder_hides_the_sphere_and_the_opposite_view_adds_the_other_cap():
    samples = _sphere()
    front = look_at(np.array([D, 0.0, 0.0]), np.zeros(3))
    back = look_at(np.array([-D, 0.0, 0.0]), np.zeros(3))
    wall = np.full((K.height, K.width), D - R - 0.05)  # a surface between camera and sphere
    assert not seen_points(samples, wall, front, K).any()
    curve = coverage_curve(samples, [_sphere_depth(front), _sphere_depth(back), _sphere_depth(front)],
                           [front, back, front], K, [1, 2, 3])
    share = _expected_share()
    assert curve[0] == pytest.approx(share, abs=0.01)
    assert curve[1] == pytest.approx(2 * share, abs=0.015)  # the two caps do not overlap (α* < 90°)
    assert curve[2] == curve[1]  # the same view again sees nothing new
    with pytest.raises(ValueError, match="increasing"):
        coverage_curve(samples, [_sphere_depth(front)], [front], K, [2])


def test_scene_samples_are_area_weighted_over_the_parts_as_placed():
    from arm_nbv.scene import ObjectPart, load_scene

    T = np.eye(4)
    T[:3, 3] = (0.5, 0.0, 0.2)

    class _Scene:
        name = "box"
        parts = (ObjectPart("box/0", "box", "box", size=(0.1, 0.2, 0.3), part_to_world=tuple(T.ravel())),)

    s = sample_scene_surface(_Scene(), 40000, np.random.default_rng(1))
    local = s.points - T[:3, 3]
    assert np.all(np.abs(local) <= np.array([0.05, 0.1, 0.15]) + 1e-12)
    top_bottom = np.abs(np.abs(s.normals[:, 2]) - 1) < 1e-9
    # the ±z faces hold 2 · 0.1 · 0.2 of the 2 · (0.02 + 0.03 + 0.06) m² of the box
    assert top_bottom.mean() == pytest.approx(0.04 / 0.22, abs=0.006)
    scene = load_scene("random:900")
    pts = sample_scene_surface(scene, 2000, np.random.default_rng(0)).points
    assert np.linalg.norm(pts - scene.object_center, axis=1).max() <= scene.object_radius + 1e-6
