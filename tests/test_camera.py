"""Pinhole camera conventions: OpenCV axes, look-at, rays and projection agree."""

import math

import numpy as np
import pytest

from arm_nbv.camera import Intrinsics, invert_pose, look_at, project, rays, rotation_about_z


def test_from_fov_matches_the_field_of_view():
    K = Intrinsics.from_fov(200, 100, 60.0)
    assert K.fy == pytest.approx(50.0 / math.tan(math.radians(30.0)))
    assert K.fx == K.fy and (K.cx, K.cy) == (100.0, 50.0)
    assert K.fov_y_deg == pytest.approx(60.0)
    with pytest.raises(ValueError, match="field of view"):
        Intrinsics.from_fov(10, 10, 180.0)


def test_scaled_keeps_the_field_of_view():
    K = Intrinsics.from_fov(200, 200, 50.0).scaled(60, 60)
    assert (K.width, K.height) == (60, 60)
    assert K.fov_y_deg == pytest.approx(50.0)
    assert K.cx == pytest.approx(30.0)


@pytest.mark.parametrize("roll", [0.0, 0.4, -2.0])
def test_look_at_points_the_optical_axis_at_the_target(roll):
    eye, target = np.array([0.3, -0.2, 0.9]), np.array([0.5, 0.1, 0.0])
    T = look_at(eye, target, roll=roll)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], (target - eye) / np.linalg.norm(target - eye), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], eye)
    if roll == 0.0:
        # Image up (−y) has a positive world-z component, image x is horizontal.
        assert -R[2, 1] > 0 and abs(R[2, 0]) < 1e-12


def test_roll_rotates_about_the_optical_axis():
    eye, target = np.array([1.0, 0.0, 0.5]), np.zeros(3)
    T0, T1 = look_at(eye, target), look_at(eye, target, roll=0.3)
    np.testing.assert_allclose(T1[:3, :3], T0[:3, :3] @ rotation_about_z(0.3), atol=1e-12)
    # Positive roll turns image x towards image y.
    assert T1[:3, 0] @ T0[:3, 1] > 0


def test_look_at_straight_down_is_orthonormal():
    T = look_at([0.0, 0.0, 1.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0])
    with pytest.raises(ValueError):
        look_at([1.0, 1.0, 1.0], [1.0, 1.0, 1.0])


def test_rays_and_project_are_inverse():
    K = Intrinsics.from_fov(32, 24, 55.0)
    T = look_at([0.4, -0.3, 0.6], [0.0, 0.0, 0.0], roll=0.2)
    origins, dirs = rays(T, K)
    assert dirs.shape == (24, 32, 3)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0)
    depth = 0.7
    pts = (origins + depth * dirs).reshape(-1, 3)
    uv, z = project(pts, T, K)
    u, v = np.meshgrid(np.arange(32) + 0.5, np.arange(24) + 0.5)
    np.testing.assert_allclose(uv, np.stack([u.ravel(), v.ravel()], -1), atol=1e-9)
    assert np.all(z > 0)
    # The centre pixel's ray is the optical axis (OpenCV: z forward).
    uv_c, _ = project((T[:3, 3] + T[:3, 2])[None], T, K)
    np.testing.assert_allclose(uv_c[0], [K.cx, K.cy], atol=1e-9)
    # x right, y down: a point to the camera's +x lands right of centre, +y below.
    uv_r, _ = project((T[:3, 3] + T[:3, 2] + 0.1 * T[:3, 0])[None], T, K)
    uv_d, _ = project((T[:3, 3] + T[:3, 2] + 0.1 * T[:3, 1])[None], T, K)
    assert uv_r[0, 0] > K.cx and uv_d[0, 1] > K.cy


def test_invert_pose_of_one_and_of_a_stack():
    T = look_at([0.1, 0.2, 0.3], [1.0, -1.0, 0.0], roll=1.0)
    np.testing.assert_allclose(invert_pose(T) @ T, np.eye(4), atol=1e-12)
    stack = np.stack([T, np.eye(4), look_at([0, 1, 0], [0, 0, 0])])
    inv = invert_pose(stack)
    np.testing.assert_allclose(inv @ stack, np.broadcast_to(np.eye(4), (3, 4, 4)), atol=1e-12)


def test_as_intrinsics_takes_intrinsics_their_dict_or_with_the_image_size_a_camera_matrix():
    from arm_nbv.camera import as_intrinsics

    k = Intrinsics(64, 48, 50.0, 51.0, 32.5, 24.0)
    assert as_intrinsics(k) is k
    assert as_intrinsics(k.to_dict()) == k
    assert as_intrinsics(k.K, 64, 48) == k
    with pytest.raises(TypeError, match="got ndarray"):
        as_intrinsics(k.K)  # a matrix needs the image size
    with pytest.raises(TypeError, match="3×3 pinhole matrix"):
        as_intrinsics(np.eye(3) * [1, 1, 0], 64, 48)  # the last row is not (0, 0, 1)
    with pytest.raises(TypeError, match="exactly the keys width, height, fx, fy, cx, cy; got width, f"):
        as_intrinsics({"width": 64, "f": 50.0})
