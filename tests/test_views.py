"""The hemisphere action space: samples on the sphere, in the band, within the view-change bounds."""

import math

import numpy as np
import pytest

from arm_nbv import views
from arm_nbv.views import Hemisphere, NoViewsError

HEMI = Hemisphere(center=(0.45, -0.1, 0.05), radius=0.4, min_elevation_deg=15.0, max_elevation_deg=80.0)


def _check_views(poses, hemi):
    c = np.array(hemi.center)
    for T in poses:
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # On the sphere.
        assert np.linalg.norm(T[:3, 3] - c) == pytest.approx(hemi.radius, abs=1e-12)
        # Optical axis (OpenCV z) through the centre.
        to_center = (c - T[:3, 3]) / hemi.radius
        np.testing.assert_allclose(R[:, 2], to_center, atol=1e-12)
        # Roll 0: the image x axis is horizontal, image "up" (−y) points to world +z.
        assert abs(R[2, 0]) < 1e-12
        assert -R[2, 1] >= -1e-12
    el = np.degrees(views.elevation(views.view_direction(poses, hemi)))
    assert np.all(el >= hemi.min_elevation_deg - 1e-9) and np.all(el <= hemi.max_elevation_deg + 1e-9)


def test_global_samples_lie_on_the_hemisphere_band_and_look_at_the_centre():
    poses = views.sample_global(HEMI, 500, np.random.default_rng(0))
    assert poses.shape == (500, 4, 4)
    _check_views(poses, HEMI)


def test_global_samples_are_uniform_in_area():
    # Area on a sphere is uniform in z: the share of samples above the mid z of the band is 1/2,
    # and the azimuth is uniform (mean of cos and sin ~ 0).
    hemi = Hemisphere((0.0, 0.0, 0.0), 1.0, 0.0, 90.0)
    d = views.view_direction(views.sample_global(hemi, 20000, np.random.default_rng(1)), hemi)
    assert np.mean(d[:, 2] > 0.5) == pytest.approx(0.5, abs=0.015)
    phi = np.arctan2(d[:, 1], d[:, 0])
    assert abs(np.mean(np.cos(phi))) < 0.02 and abs(np.mean(np.sin(phi))) < 0.02
    # Elevation is not uniform: half the area of a hemisphere lies below 30°.
    assert np.mean(np.degrees(np.arcsin(d[:, 2])) < 30.0) == pytest.approx(0.5, abs=0.015)


@pytest.mark.parametrize("min_deg,max_deg", [(0.0, 60.0), (20.0, 45.0), (5.0, 10.0)])
def test_local_samples_respect_the_view_change_bounds(min_deg, max_deg):
    rng = np.random.default_rng(2)
    current = views.sample_global(HEMI, 1, rng)[0]
    poses = views.sample_local(HEMI, current, 300, rng, min_angle_deg=min_deg, max_angle_deg=max_deg)
    assert poses.shape == (300, 4, 4)
    _check_views(poses, HEMI)
    ang = np.degrees(views.angular_distance(views.view_direction(poses, HEMI), views.view_direction(current, HEMI)))
    assert np.all(ang >= min_deg - 1e-9) and np.all(ang <= max_deg + 1e-9)
    # The bounds are used, not a narrower range.
    assert ang.max() > max_deg - 0.1 * (max_deg - min_deg)


def test_local_samples_from_a_camera_off_the_sphere_use_its_direction():
    rng = np.random.default_rng(3)
    direction = np.array([0.0, 0.0, 1.0])
    current = views.view_pose(Hemisphere(HEMI.center, 0.9, 0.0), direction)  # farther out, straight above
    poses = views.sample_local(HEMI, current, 100, rng, max_angle_deg=30.0)
    ang = np.degrees(views.angular_distance(views.view_direction(poses, HEMI), direction))
    assert np.all(ang <= 30.0 + 1e-9)
    _check_views(poses, HEMI)


def test_same_seed_same_samples_and_different_seed_different_samples():
    a = views.sample_global(HEMI, 20, np.random.default_rng(7))
    b = views.sample_global(HEMI, 20, np.random.default_rng(7))
    c = views.sample_global(HEMI, 20, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    la = views.sample_local(HEMI, a[0], 50, np.random.default_rng(9))
    lb = views.sample_local(HEMI, b[0], 50, np.random.default_rng(9))
    np.testing.assert_array_equal(la, lb)


def test_angular_distance_of_directions_and_poses():
    a, b = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    assert views.angular_distance(a, b) == pytest.approx(math.pi / 2)
    assert views.angular_distance(a, a) == pytest.approx(0.0, abs=1e-12)
    # Small angles stay accurate (arccos would lose them).
    tiny = 1e-7
    assert views.angular_distance(a, np.array([math.cos(tiny), math.sin(tiny), 0.0])) == pytest.approx(tiny, rel=1e-6)
    hemi = Hemisphere((0.0, 0.0, 0.0), 1.0, 0.0)
    Ta, Tb = views.view_pose(hemi, a), views.view_pose(hemi, [1.0, 0.0, 1.0])
    assert views.angular_distance(Ta, Tb) == pytest.approx(math.pi / 4)
    # Broadcasting: one against many.
    d = np.array([a, b, -a])
    np.testing.assert_allclose(views.angular_distance(d, a), [0.0, math.pi / 2, math.pi], atol=1e-12)


def test_view_pose_roll_turns_about_the_optical_axis():
    hemi = Hemisphere((0.1, 0.2, 0.3), 0.5, 0.0)
    d = np.array([0.3, -0.4, 0.5])
    T0, T1 = views.view_pose(hemi, d), views.view_pose(hemi, d, roll=0.7)
    np.testing.assert_allclose(T0[:3, 2], T1[:3, 2], atol=1e-12)
    np.testing.assert_allclose(T0[:3, 3], T1[:3, 3], atol=1e-12)
    assert math.acos(np.clip(T0[:3, 0] @ T1[:3, 0], -1, 1)) == pytest.approx(0.7)


def test_straight_down_view_is_well_defined():
    hemi = Hemisphere((0.0, 0.0, 0.0), 1.0, 0.0, 90.0)
    T = views.view_pose(hemi, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)


def test_impossible_bounds_and_bad_hemispheres_are_clear_errors():
    hemi = Hemisphere((0.0, 0.0, 0.0), 1.0, 60.0, 90.0)
    below = views.view_pose(Hemisphere((0.0, 0.0, 0.0), 1.0, -90.0), [1.0, 0.0, -1.0])  # 45° below the horizon
    with pytest.raises(NoViewsError, match="widen"):
        views.sample_local(hemi, below, 5, np.random.default_rng(0), max_angle_deg=20.0, max_draws=5000)
    with pytest.raises(ValueError, match="radius"):
        Hemisphere((0.0, 0.0, 0.0), -1.0, 10.0)
    with pytest.raises(ValueError, match="elevation"):
        Hemisphere((0.0, 0.0, 0.0), 1.0, 50.0, 40.0)
    with pytest.raises(ValueError, match="max_angle_deg"):
        views.sample_local(HEMI, views.sample_global(HEMI, 1, np.random.default_rng(0))[0], 3,
                           np.random.default_rng(0), min_angle_deg=50.0, max_angle_deg=40.0)


def test_sampled_poses_equal_look_at():
    from arm_nbv.camera import look_at

    hemi = Hemisphere((0.2, -0.1, 0.3), 0.5, 0.0, 90.0)
    poses = views.sample_global(hemi, 50, np.random.default_rng(12))
    for T in poses:
        np.testing.assert_allclose(T, look_at(T[:3, 3], hemi.center), atol=1e-12)
    top = views._poses(hemi, np.array([[0.0, 0.0, 1.0]]))[0]
    np.testing.assert_allclose(top, views.view_pose(hemi, [0.0, 0.0, 1.0]), atol=1e-12)
