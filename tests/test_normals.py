"""Normals from depth: a known plane, missing depth, channel stacking, and in-plane rotation."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh

from tripose.augment.inplane import rotate_patches
from tripose.data.normals import normals_from_depth
from tripose.data.patches import InputFormat
from tripose.data.samples import PatchSpec
from tripose.data.sets import render_patches
from tripose.geometry.camera import look_at_rotation


def _plane(size: int, cube: float, a: float, b: float) -> torch.Tensor:
    """Normalised depth of the plane z = 1 + a X + b Y seen by the nominal 1 m camera; (1, 1, S, S)."""
    f, c = size / cube, (size - 1) / 2
    v, u = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    z = 1 / (1 - a * (u - c) / f - b * (v - c) / f)
    return torch.from_numpy(((z - 1) / cube + 0.5)[None, None]).float()


def _angle_deg(n1: torch.Tensor, n2: torch.Tensor) -> torch.Tensor:
    return torch.rad2deg(torch.acos((n1 * n2).sum(0).clamp(-1, 1)))


@pytest.mark.parametrize("a,b", [(0.0, 0.0), (0.5, 0.0), (-0.3, 0.6)])
def test_plane_normals(a, b):
    n = normals_from_depth(_plane(64, 0.4, a, b), 0.4)[0]
    want = torch.tensor([a, b, -1.0]) / math.sqrt(a * a + b * b + 1)
    inner = n[:, 8:-8, 8:-8].reshape(3, -1)
    err = _angle_deg(inner, want[:, None])
    assert err.max() < 2.0, err.max()
    assert torch.allclose(inner.norm(dim=0), torch.ones(inner.shape[1]), atol=1e-3)


def test_missing_depth_gives_zero_normals():
    d = _plane(32, 0.4, 0.2, 0.0)
    d[..., :, :12] = 1.0  # far / missing
    n = normals_from_depth(d, 0.4)
    assert torch.all(n[..., :12] == 0)
    assert torch.all(n[..., 6:-6, 18:-6].norm(dim=1) > 0.99)  # LINEMOD leaves a border unset
    with pytest.raises(ValueError, match=r"\(B, 1, S, S\)"):
        normals_from_depth(torch.zeros(2, 3, 8, 8), 0.4)


@pytest.mark.parametrize("channels,planes", [(("depth",), 1), (("normals",), 3), (("depth", "normals"), 4), (("rgb", "depth", "normals"), 7)])
def test_channel_sets(channels, planes):
    rgb, depth = torch.rand(2, 3, 32, 32), _plane(32, 0.4, 0.3, 0.1).expand(2, 1, 32, 32)
    x = InputFormat(channels)(rgb, depth)
    assert x.shape == (2, planes, 32, 32)
    if channels[-1] == "normals":
        assert torch.allclose(x[:, -3:], normals_from_depth(depth, 0.4))
    with pytest.raises(ValueError, match="patch.rgb_norm"):
        InputFormat(channels, rgb_norm="imagenet")


def test_rotated_normals_match_rolled_camera(renderer):
    # Normals of a rendered patch, rolled with the patch, against the normals of the rolled render.
    # A box: flat faces, so nearest-neighbour resampling of depth does not change its normals.
    box = trimesh.creation.box(extents=(0.15, 0.10, 0.08))
    patch = PatchSpec(size=64, cube=0.25, render_scale=1)
    R = look_at_rotation(np.array([0.2, 0.6, 0.77]) / np.linalg.norm([0.2, 0.6, 0.77]), -0.3)
    a = math.radians(30)
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    arr = render_patches(renderer, [box], [np.stack([R, Rz @ R])], [np.full(2, 0.6)], patch, "n")
    rgb = torch.from_numpy(arr["rgb"]).float() / 255
    depth, mask = torch.from_numpy(arr["depth"]).float(), torch.from_numpy(arr["mask"])
    n = normals_from_depth(depth, patch.cube)
    _, _, mask_r, n_r = rotate_patches(rgb[:1], depth[:1], mask[:1], torch.tensor([a]), normals=n[:1])
    # Compare away from silhouettes, where both normals come from the surface itself.
    inner = torch.nn.functional.max_pool2d((~(mask_r[0] & mask[1])).float()[None], 9, 1, 4)[0, 0] == 0
    assert inner.sum() > 200
    err = _angle_deg(n_r[0][:, inner], n[1][:, inner])
    assert err.median() < 5.0, err.median()
    # Without rotating the vectors (only the image), the error is clearly larger.
    n_img = rotate_patches(rgb[:1], depth[:1], mask[:1], torch.tensor([a]), normals=n[:1])[3][0]
    c, s = math.cos(-a), math.sin(-a)
    unrot = torch.stack([c * n_img[0] - s * n_img[1], s * n_img[0] + c * n_img[1], n_img[2]])
    assert _angle_deg(unrot[:, inner], n[1][:, inner]).median() > err.median() + 5
