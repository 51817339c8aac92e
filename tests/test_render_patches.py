from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from tripose.data.patches import (
    check_channels,
    extract,
    normalize_depth,
    standardize_rgb,
    to_input,
)
from tripose.geometry.camera import look_at_rotation
from tripose.render.renderer import View


def _cube(side=0.1):
    m = trimesh.creation.box(extents=(side, side, side))
    m.visual.face_colors = [200, 60, 40, 255]
    return m


def test_rendered_cube_depth_and_mask(renderer):
    # A 10 cm cube seen face-on from 1 m: the front face is at 0.95 m and covers f * 0.1 / 0.95 px.
    f = 200.0
    K = np.array([[f, 0, 31.5], [0, f, 31.5], [0, 0, 1]])
    renderer.set_mesh(_cube())
    R = look_at_rotation(np.array([1.0, 0, 0]))
    v = renderer.render(K, R, np.array([0, 0, 1.0]))
    assert v.depth[32, 32] == pytest.approx(0.95, abs=2e-3)
    side_px = f * 0.1 / 0.95
    assert v.mask.sum() == pytest.approx(side_px**2, rel=0.08)
    assert v.rgb[~v.mask].max() == 0 and v.depth[~v.mask].max() == 0
    assert v.rgb[32, 32].sum() > 0


def test_meshes_switched_back_are_not_uploaded_again(renderer, monkeypatch):
    """Objects alternating (a real frame's instances) are converted and uploaded once each while
    MAX_RESIDENT of them fit, render the pixels they did the first time, and their depth-only
    silhouette is the colour render's mask; the least recent one beyond the cap is let go."""
    import pyrender

    import tripose.render.renderer as rr
    from tripose.data.toy import toy_mesh

    converted: list[int] = []
    convert = pyrender.Mesh.from_trimesh
    monkeypatch.setattr(pyrender.Mesh, "from_trimesh", staticmethod(lambda m, **kw: (converted.append(id(m)), convert(m, **kw))[1]))
    uploads: list[int] = []
    add = pyrender.primitive.Primitive._add_to_context
    monkeypatch.setattr(pyrender.primitive.Primitive, "_add_to_context", lambda p: (uploads.append(id(p)), add(p))[1])
    meshes = [toy_mesh(i, seed=1) for i in range(3)]
    K = np.array([[120.0, 0, 31.5], [0, 120.0, 31.5], [0, 0, 1]])
    R, t = look_at_rotation(np.array([0.4, -0.3, 0.9])), np.array([0.0, 0.0, 0.5])
    first = {}
    for o in [0, 1, 2, 0, 2, 1, 0]:
        renderer.set_mesh(meshes[o])
        v = renderer.render(K, R, t)
        if o in first:
            assert np.array_equal(v.rgb, first[o].rgb) and np.array_equal(v.depth, first[o].depth)
        first.setdefault(o, v)
        assert np.array_equal(renderer.silhouette(K, R, t), v.mask) and v.mask.sum() > 50
    assert sorted(converted) == sorted(id(m) for m in meshes) and len(uploads) == len(set(uploads)) == 3
    monkeypatch.setattr(rr, "MAX_RESIDENT", 2)
    renderer.set_mesh(meshes[1])  # 0 and 1 stay; 2, the least recent, goes
    renderer.set_mesh(meshes[2])
    assert np.array_equal(renderer.render(K, R, t).rgb, first[2].rgb)
    assert converted.count(id(meshes[2])) == 2 and converted.count(id(meshes[1])) == 1 and len(uploads) == 4


def test_render_off_centre_projection(renderer):
    # A cube translated to the side lands where the OpenCV projection says.
    f = 150.0
    K = np.array([[f, 0, 31.5], [0, f, 31.5], [0, 0, 1]])
    renderer.set_mesh(_cube(0.04))
    t = np.array([0.1, -0.05, 1.0])
    v = renderer.render(K, np.eye(3), t)
    ys, xs = np.nonzero(v.mask)
    u, w = f * t[0] / t[2] + 31.5, f * t[1] / t[2] + 31.5
    assert xs.mean() == pytest.approx(u, abs=1.0)
    assert ys.mean() == pytest.approx(w, abs=1.0)


def test_extract_window_and_depth_range():
    # A synthetic view: a plane at 0.6 m (the object centre) over a 200 px window.
    H = W = 200
    K = np.array([[250.0, 0, 99.5], [0, 250.0, 99.5], [0, 0, 1]])
    depth = np.full((H, W), 0.6, np.float32)
    depth[:, :50] = 0  # missing
    depth[:, 150:] = 2.0  # far beyond the cube
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[..., 1] = 255
    view = View(rgb=rgb, depth=depth, mask=depth > 0, K=K, R=np.eye(3), t=np.zeros(3))
    p = extract(view, np.array([0, 0, 0.6]), cube=0.4, size=64)
    assert p.rgb.shape == (3, 64, 64) and p.depth.shape == (1, 64, 64) and p.mask.shape == (1, 64, 64)
    assert 0 <= p.rgb.min() and p.rgb.max() <= 1
    assert 0 <= p.depth.min() and p.depth.max() <= 1
    assert p.depth[0, 32, 32] == pytest.approx(0.5, abs=1e-3)  # centre of the cube
    assert p.depth[0, 32, 2] == 1.0  # missing -> far
    assert p.depth[0, 32, 62] == 1.0  # beyond the cube -> clipped


def test_normalize_depth():
    d = np.array([0.0, 0.4, 0.6, 0.8, 1.5])
    np.testing.assert_allclose(normalize_depth(d, 0.6, 0.4), [1.0, 0.0, 0.5, 1.0, 1.0], atol=1e-6)


def test_standardize_rgb_zero_mean_unit_variance():
    x = torch.rand(5, 3, 16, 16) * 0.3 + 0.2
    s = standardize_rgb(x)
    torch.testing.assert_close(s.mean(dim=(1, 2, 3)), torch.zeros(5), atol=1e-5, rtol=0)
    torch.testing.assert_close(s.std(dim=(1, 2, 3)), torch.ones(5), atol=3e-3, rtol=0)


def test_to_input_channel_order_and_errors():
    rgb, depth = torch.rand(2, 3, 8, 8), torch.rand(2, 1, 8, 8)
    x = to_input(rgb, depth, ["depth", "rgb"])
    assert x.shape == (2, 4, 8, 8)
    torch.testing.assert_close(x[:, :1], depth)
    assert check_channels(["rgb", "depth"]) == 4
    with pytest.raises(ValueError, match="patch.channels"):
        check_channels(["rgb", "infrared"])
    with pytest.raises(ValueError, match="patch.channels"):
        check_channels([])
