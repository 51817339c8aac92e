"""In-plane rotation: a rolled patch must match a render from the rolled camera, pose included."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from tripose.augment.inplane import InplaneJitter, rotate_patches
from tripose.data.samples import PatchSpec
from tripose.data.sets import render_patches
from tripose.data.toy import toy_mesh
from tripose.geometry.camera import look_at_rotation
from tripose.geometry.quaternion import (
    matrix_to_quaternion,
    quaternion_angle,
    rotate_pose,
)


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _views(renderer, Rs):
    patch = PatchSpec(size=64, cube=0.25, render_scale=1)
    a = render_patches(renderer, [toy_mesh(3)], [np.stack(Rs)], [np.full(len(Rs), 0.6)], patch, "t")
    return torch.from_numpy(a["rgb"]).float() / 255, torch.from_numpy(a["depth"]).float(), torch.from_numpy(a["mask"]), torch.from_numpy(a["q"])


def _iou(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a & b).sum() / (a | b).sum())


@pytest.mark.parametrize("deg", [20.0, -35.0])
def test_rotated_patch_matches_rolled_camera(renderer, deg):
    R = look_at_rotation(np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]), 0.2)
    a = math.radians(deg)
    rgb, depth, mask, q = _views(renderer, [R, _rz(a) @ R, _rz(-a) @ R])
    angle = torch.tensor([a])
    rgb_r, depth_r, mask_r, _ = rotate_patches(rgb[:1], depth[:1], mask[:1], angle)
    # The image: the rolled camera's render, not the opposite roll's.
    assert _iou(mask_r[0], mask[1]) > 0.85
    assert _iou(mask_r[0], mask[1]) > _iou(mask_r[0], mask[2]) + 0.1
    both = mask_r[0, 0] & mask[1, 0]
    assert (depth_r[0, 0][both] - depth[1, 0][both]).abs().median() < 0.01
    assert (rgb_r[0][:, both] - rgb[1][:, both]).abs().median() < 0.05
    # Outside the object: far depth, nothing invented.
    assert torch.all(depth_r[0][~mask_r[0]] == 1.0)
    # The pose: rotate_pose(q) is the rolled camera's quaternion.
    q_r = rotate_pose(q[:1], angle)
    assert float(quaternion_angle(q_r, q[1:2])) < 1e-5
    assert float(quaternion_angle(q_r, torch.from_numpy(matrix_to_quaternion(_rz(a) @ R)[None]).float())) < 1e-5


def test_normals_turn_with_the_image():
    # A field of normals pointing right (+x) becomes one pointing at angle a in the image plane.
    n = torch.zeros(1, 3, 16, 16)
    n[:, 0] = 1.0
    rgb, depth, mask = torch.zeros(1, 3, 16, 16), torch.full((1, 1, 16, 16), 0.5), torch.ones(1, 1, 16, 16, dtype=torch.bool)
    a = math.radians(30)
    _, _, m, nr = rotate_patches(rgb, depth, mask, torch.tensor([a]), normals=n)
    centre = nr[0, :, 8, 8]
    assert torch.allclose(centre, torch.tensor([math.cos(a), math.sin(a), 0.0]), atol=1e-5)
    assert bool(m[0, 0, 8, 8]) and not bool(m[0, 0, 0, 0])  # corners come from outside


def test_zero_angle_is_identity():
    g = torch.Generator().manual_seed(0)
    rgb = torch.rand(2, 3, 8, 8, generator=g)
    depth = torch.rand(2, 1, 8, 8, generator=g)
    mask = depth < 0.5
    r, d, m, _ = rotate_patches(rgb, depth, mask, torch.zeros(2))
    assert torch.allclose(r, rgb, atol=1e-5) and torch.allclose(d, depth, rtol=0, atol=3e-7) and torch.equal(m, mask)


def test_jitter_range_and_off():
    g = torch.Generator().manual_seed(0)
    a = InplaneJitter(7.5)(1000, g)
    assert a.abs().max() <= math.radians(7.5) and a.abs().max() > math.radians(7.0)
    assert InplaneJitter(0.0)(10, g) is None
    with pytest.raises(ValueError, match="augment.inplane_deg"):
        InplaneJitter(-1)
