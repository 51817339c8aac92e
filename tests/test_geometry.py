from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tripose.geometry.camera import (
    crop_intrinsics,
    inplane_rotation,
    look_at_rotation,
    project,
)
from tripose.geometry.quaternion import (
    matrix_to_quaternion,
    quaternion_angle,
    quaternion_angle_np,
    quaternion_to_matrix,
)
from tripose.geometry.sampling import (
    hemisphere_viewpoints,
    icosphere_vertices,
    inplane_angles,
    random_hemisphere_viewpoints,
)


def test_icosphere_counts():
    assert len(icosphere_vertices(2)) == 162
    assert len(icosphere_vertices(3)) == 642
    np.testing.assert_allclose(np.linalg.norm(icosphere_vertices(3), axis=1), 1.0)


def test_upper_hemisphere_keeps_z_nonnegative():
    for level in (2, 3):
        v = hemisphere_viewpoints(level)
        assert (v[:, 2] >= -1e-9).all()
        # about half of the sphere plus the equator
        assert len(icosphere_vertices(level)) / 2 <= len(v) < len(icosphere_vertices(level)) * 0.6


def test_inplane_angles():
    a = np.rad2deg(inplane_angles(45, 15))
    np.testing.assert_allclose(a, [-45, -30, -15, 0, 15, 30, 45])
    with pytest.raises(ValueError):
        inplane_angles(45, 0)


def test_theta_sign_free_and_known_angles():
    q = torch.tensor([0.3, -0.5, 0.1, 0.8])
    q = q / q.norm()
    assert quaternion_angle(q, -q).item() == pytest.approx(0.0, abs=1e-3)
    ident = torch.tensor([1.0, 0, 0, 0])
    rz90 = torch.tensor([math.cos(math.pi / 4), 0, 0, math.sin(math.pi / 4)])
    assert quaternion_angle(ident, rz90).item() == pytest.approx(math.pi / 2, abs=1e-5)
    rx180 = torch.tensor([0.0, 1, 0, 0])
    assert quaternion_angle(ident, rx180).item() == pytest.approx(math.pi, abs=1e-3)


def test_matrix_quaternion_round_trip():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = quaternion_to_matrix(q)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    q2 = matrix_to_quaternion(R)
    assert quaternion_angle_np(q, q2).max() < 1e-6
    # theta equals the angle of the relative rotation
    rel = np.swapaxes(R[:-1], 1, 2) @ R[1:]
    ang = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    np.testing.assert_allclose(quaternion_angle_np(q[:-1], q[1:]), ang, atol=1e-6)


@pytest.mark.parametrize("v", [(1, 0, 0), (0.3, -0.4, 0.8), (0, 0, 1), (0, 0.001, 1)])
def test_look_at_points_camera_at_object(v):
    v = np.array(v, float) / np.linalg.norm(v)
    R = look_at_rotation(v, 0.3)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # The camera sits on v: the object origin is straight ahead, the viewpoint direction is backwards.
    np.testing.assert_allclose(R @ v, [0, 0, -1], atol=1e-9)


def test_look_at_up_is_image_up():
    R = look_at_rotation(np.array([1.0, 0, 0]))
    # Object +z (up) must map to image -y (up on screen, OpenCV y points down).
    up_cam = R @ np.array([0, 0, 1.0])
    assert up_cam[1] < -0.99


def test_inplane_rolls_about_optical_axis():
    v = np.array([0.2, 0.5, 0.8])
    v /= np.linalg.norm(v)
    R0, R1 = look_at_rotation(v, 0.0), look_at_rotation(v, np.deg2rad(30))
    np.testing.assert_allclose(R1, inplane_rotation(np.deg2rad(30)) @ R0)
    q0, q1 = matrix_to_quaternion(R0), matrix_to_quaternion(R1)
    assert np.rad2deg(quaternion_angle_np(q0, q1)) == pytest.approx(30.0, abs=1e-6)


def test_crop_intrinsics_matches_crop_of_projection():
    K = np.array([[572.4, 0, 325.3], [0, 573.6, 242.0], [0, 0, 1]])
    pts = np.array([[0.05, -0.02, 0.7], [-0.03, 0.04, 0.65]])
    center, half, size = np.array([330.0, 240.0]), 100.0, 64
    Kc = crop_intrinsics(K, center, half, size)
    full, crop = project(K, pts), project(Kc, pts)
    s = size / (2 * half)
    np.testing.assert_allclose(crop, (full - (center - half)) * s - 0.5, atol=1e-9)


def test_random_hemisphere():
    v = random_hemisphere_viewpoints(500, np.random.default_rng(0))
    assert (v[:, 2] >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1)
