"""Scene crops (scenes=cluttered): layouts, real pyrender scenes, their crops and their anchors."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from tripose.data.samples import PatchSpec, ViewSpec
from tripose.data.scene_layout import SceneSpec, draw_layout, footprint
from tripose.data.toy import toy_mesh
from tripose.geometry.camera import look_at_rotation
from tripose.geometry.quaternion import quaternion_angle

PATCH = PatchSpec(size=32, cube=0.4, render_scale=2, crop="box", box_scale=1.2)


def _bank(n: int = 3):
    meshes = [toy_mesh(i, seed=1) for i in range(n)]
    for m in meshes:
        m.apply_translation(-m.bounds.mean(0))
    return meshes


def test_layouts_replay_stand_on_the_ground_and_never_overlap():
    meshes = _bank(4)
    fps = [footprint(m.vertices) for m in meshes] + [(0.03, -0.02), (0.05, -0.04)]
    spec = SceneSpec(per_object=1, neighbours=(2, 3), distractors=(1, 2), procedural_textures=2)
    R = look_at_rotation(np.array([0.3, 0.2, 0.9]))
    a = [draw_layout(1, R, fps, 4, 2, spec, np.random.default_rng(5)) for _ in range(2)]
    assert np.array_equal(a[0].items, a[1].items) and np.allclose(a[0].poses, a[1].poses)
    assert np.allclose(a[0].light, a[1].light)
    rng = np.random.default_rng(0)
    for _ in range(50):
        lay = draw_layout(1, R, fps, 4, 2, spec, rng)
        assert 1 not in lay.items.tolist()  # never the anchor itself
        n_obj = int((lay.items < 4).sum())
        assert n_obj <= 3 and len(lay.items) - n_obj <= 2
        z_ground = lay.ground_pose[2, 3]
        assert z_ground == pytest.approx(fps[1][1])
        centres = []
        for i, T in zip(lay.items, lay.poses):
            r, zmin = fps[i]
            assert T[2, 3] + zmin == pytest.approx(z_ground)  # its lowest point on the ground
            d = np.hypot(*T[:2, 3])
            assert (fps[1][0] + r) * spec.gap[0] - 1e-9 <= d <= (fps[1][0] + r) * spec.gap[1] + 1e-9
            centres.append((T[0, 3], T[1, 3], r))
        for j, (x, y, r) in enumerate(centres):
            for x2, y2, r2 in centres[j + 1:]:
                assert np.hypot(x - x2, y - y2) >= r + r2 - 1e-9


@pytest.mark.parametrize("kw, match", [
    ({"per_object": -1}, "scenes.per_object"),
    ({"neighbours": (3, 2)}, "scenes.neighbours"),
    ({"gap": (0.5, 1.0)}, "scenes.gap"),
    ({"min_visib": 1.5}, "scenes.min_visib"),
    ({"tries": 0}, "scenes.tries"),
    ({"procedural_textures": 0}, "scenes: give ground textures"),
])
def test_bad_scene_settings_name_the_key(kw, match):
    with pytest.raises(ValueError, match=match):
        SceneSpec(**kw)


def test_scene_crops_are_cut_like_real_crops(tmp_path):
    """Real pyrender scenes: the anchor is visible to at least min_visib, its silhouette lies in
    the covered pixels and fills the window as a box crop does, and the pose is the view's turned
    onto the box centre's ray. Without neighbours, the silhouette is the plain render's."""
    from tripose.data.scene_set import build_scenes
    from tripose.data.sets import render_patches
    from tripose.render.renderer import Renderer

    meshes = _bank(3)
    views = ViewSpec(distance=0.8)
    spec = SceneSpec(per_object=4, neighbours=(2, 2), distractors=(1, 1), procedural_textures=2, min_visib=0.7, seed=2)
    a, hit = build_scenes(meshes, {"toy": 3}, views, PATCH, spec, str(tmp_path))
    assert not hit and len(a["obj"]) == 12 and a["obj"].tolist() == [0] * 4 + [1] * 4 + [2] * 4
    assert (a["visib"] >= 0.7).all() and a["silhouette"].any(axis=(1, 2, 3)).all()
    assert (a["silhouette"] <= a["mask"]).all()
    assert a["mask"].mean() > 0.9  # the ground covers nearly every pixel
    for k in range(12):  # the visible box fills 1 / box_scale of the window along its larger side
        ys, xs = np.nonzero(a["silhouette"][k, 0])
        side = max(xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
        assert abs(side - 32 / 1.2) <= 2.5
        w, h = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1
        assert abs(a["aspect"][k] - np.log(w / h)) < 0.2
    again, hit = build_scenes(meshes, {"toy": 3}, views, PATCH, spec, str(tmp_path))
    assert hit and all(np.array_equal(a[k], again[k]) for k in a)
    # Two render processes, one object each at a time: the same crops, byte for byte.
    two, hit = build_scenes(meshes, {"toy": 3}, views, PATCH, spec, str(tmp_path / "two"), workers=2)
    assert not hit and all(np.array_equal(a[k], two[k]) for k in a)

    # No neighbour at all: the anchor alone on its ground, cut at the pose the crop records.
    alone = SceneSpec(per_object=3, neighbours=(0, 0), distractors=(0, 0), procedural_textures=1, seed=4)
    b, _ = build_scenes(meshes[:1], {"toy": 1}, views, PATCH, alone, str(tmp_path))
    assert np.allclose(b["visib"], 1.0)
    from tripose.data.sets import random_rotations

    rng = np.random.default_rng([alone.seed, 3])  # the poses build_scenes drew
    Rs = random_rotations(alone.per_object, views.inplane_max, rng)
    ds = views.distance * (1 + rng.uniform(-0.1, 0.1, alone.per_object))
    r = Renderer(64, 64)
    try:
        plain = render_patches(r, meshes[:1], [Rs], [ds], PATCH, "plain")
    finally:
        r.close()
    angles = quaternion_angle(torch.from_numpy(b["q"]), torch.from_numpy(plain["q"]))
    assert angles.max() < np.radians(0.5)
    inter = (b["silhouette"] & plain["mask"]).sum((1, 2, 3))
    union = (b["silhouette"] | plain["mask"]).sum((1, 2, 3))
    assert (inter / union).min() > 0.9


def test_scene_anchors_keep_their_surroundings(tmp_path):
    """With every anchor a scene crop, no occluder touches them (and without noise nothing fills
    their uncovered pixels): the batch's anchors are stored crops; with scenes.p=0.5 about half
    of the anchors are scene crops."""
    from tests.conftest import compose
    from tripose.run.builders import build_datamodule

    base = ["views.db_level=0", "views.train_level=1", "patch.size=32", "data.num_objects=2", "patch.channels=[rgb]",
            "augment.occlusion.p=1.0", "augment.inplane_deg=0", "noise=none", f"paths.cache_dir={tmp_path}", "scenes=cluttered",
            "scenes.per_object=3", "scenes.textures=null", "scenes.procedural_textures=2"]
    dm = build_datamodule(compose([*base, "scenes.p=1.0"]))
    dm.setup()
    tr = dm.sets["train"]
    assert int(tr.scene.sum()) == 6 and not tr.real.any()
    ds = dm.train_dataloader().dataset
    assert ds.occlusion is not None
    _, raw = ds.make_batch(return_raw=True)
    stored = tr.rgb[tr.scene].float() / 255
    got = raw["rgb_anchor"]
    assert len(got) == dm.sampling.batch_size
    dist = (got[:, None] - stored[None]).abs().flatten(2).amax(2).min(1).values
    assert (dist < 1e-6).all()
    dm2 = build_datamodule(compose([*base, "scenes.p=0.5"]))
    dm2.setup()
    s = dm2.train_dataloader().dataset.sampler
    idx = torch.cat([s.sample(100).anchor for _ in range(20)])
    share = dm2.sets["train"].scene[idx].float().mean()
    assert 0.45 < share < 0.55


@pytest.mark.parametrize("overrides, match", [
    (["scenes=cluttered", "scenes.p=0", "patch.channels=[rgb]"], r"scenes.p \(the share"),
    (["scenes=cluttered", "scenes.p=0.9", "data=linemod", "data.root=/x", "data.p_real=0.3", "patch.channels=[rgb]"],
     r"\(0, 0.7\]"),
    (["scenes=cluttered", "scenes.per_object=-2"], "scenes.per_object must be an integer"),
])
def test_bad_scene_config_names_the_key(overrides, match):
    from tests.conftest import compose
    from tripose.run.config import ConfigError, validate

    with pytest.raises(ConfigError, match=match):
        validate(compose(overrides))


def test_centre_scene_crops_frame_the_cube(tmp_path):
    """With depth channels (data.crop=centre) the scene crops are cut as the rendered sets are: the
    cube around the object's centre on the axis, the pose unturned, depth normalised in the cube."""
    from tripose.data.scene_set import build_scenes

    patch = PatchSpec(size=32, cube=0.4, render_scale=2, crop="centre")
    spec = SceneSpec(per_object=3, neighbours=(1, 2), distractors=(0, 1), procedural_textures=1, seed=1)
    a, _ = build_scenes(_bank(2), {"toy": 2}, ViewSpec(distance=0.8), patch, spec, str(tmp_path))
    assert np.allclose(a["centre"][:, :2], 0, atol=1e-6) and (a["centre"][:, 2] > 0.7).all()
    assert np.allclose(a["focal"], 32 * a["centre"][:, 2] / 0.4, rtol=1e-5)
    assert (a["silhouette"] <= a["mask"]).all() and a["silhouette"].any(axis=(1, 2, 3)).all()
    inside = a["depth"][a["silhouette"]].astype(np.float32)
    # The object lies within the cube (a few edge pixels average in a neighbour nearer than its front face).
    assert np.mean((inside > 0) & (inside < 1)) > 0.95


def test_the_sampler_draws_three_pools():
    """Real crops with p_real, scene crops with p_scene, renders on black the rest; with p_real
    None the photos are drawn uniformly among the renders, as without scenes."""
    from tripose.data.triplets import TripletSampler

    n, m = 600, 60
    g = torch.Generator().manual_seed(0)
    obj, q = torch.arange(n) % 3, torch.nn.functional.normalize(torch.randn(n, 4, generator=g), dim=1)
    db_obj, db_q = torch.arange(m) % 3, torch.nn.functional.normalize(torch.randn(m, 4, generator=g), dim=1)
    real, scene = torch.zeros(n, dtype=torch.bool), torch.zeros(n, dtype=torch.bool)
    real[:60], scene[60:120] = True, True
    s = TripletSampler(obj, q, db_obj, db_q, seed=1, real=real, p_real=0.3, scene=scene, p_scene=0.5)
    a = torch.cat([s.sample(500).anchor for _ in range(8)])
    assert abs(real[a].float().mean() - 0.3) < 0.03 and abs(scene[a].float().mean() - 0.5) < 0.03
    u = TripletSampler(obj, q, db_obj, db_q, seed=1, real=real, p_real=None, scene=scene, p_scene=0.5)
    a = torch.cat([u.sample(500).anchor for _ in range(8)])
    assert abs(scene[a].float().mean() - 0.5) < 0.03
    assert abs(real[a].float().mean() - 0.5 * 60 / 540) < 0.02  # uniform over the 540 others
    with pytest.raises(ValueError, match=r"scenes.p must be in \[0, 1 - data.p_real\]"):
        TripletSampler(obj, q, db_obj, db_q, real=real, p_real=0.6, scene=scene, p_scene=0.5)


def test_scene_renderer_uploads_each_mesh_once_and_renders_as_fresh(monkeypatch):
    """Layouts that drop and bring back neighbours and grounds upload every mesh and texture to
    GL once (pyrender would free and re-upload them), and a layout rendered after others gives
    the pixels of a fresh renderer's first render."""
    from dataclasses import replace

    import pyrender

    from tripose.data.scene_set import procedural_texture
    from tripose.render.scene import SceneRenderer

    uploads: list[int] = []
    add = pyrender.primitive.Primitive._add_to_context
    monkeypatch.setattr(pyrender.primitive.Primitive, "_add_to_context", lambda p: (uploads.append(id(p)), add(p))[1])
    meshes = _bank(3)
    rng = np.random.default_rng(0)
    textures = [procedural_texture(rng, 64) for _ in range(2)]
    spec = SceneSpec(per_object=1, neighbours=(2, 2), distractors=(0, 0), procedural_textures=2, seed=3)
    fps = [footprint(m.vertices) for m in meshes]
    R = look_at_rotation(np.array([0.3, -0.5, 0.8]))
    t = np.array([0.0, 0.0, 0.8])
    K = np.array([[300.0, 0, 32], [0, 300.0, 32], [0, 0, 1]])
    crowd = draw_layout(0, R, fps, 3, 2, spec, rng)
    alone = replace(crowd.without_neighbours(), ground=1 - crowd.ground)

    def shot(r, layout):
        r.set_layout(0, layout)
        view, vis = r.render(K, R, t, R)
        return view.rgb.copy(), view.depth.copy(), vis, r.anchor_pixels(K, R, t)

    first = SceneRenderer(64, meshes, textures)
    want = shot(first, crowd)
    r = SceneRenderer(64, meshes, textures)
    uploads.clear()
    shots = [shot(r, layout) for layout in (alone, crowd, alone, crowd)]
    assert len(uploads) == len(set(uploads)) == 3 + 2  # the bank and both grounds, once each
    assert len(crowd.items) == 2 and not np.array_equal(shots[0][0], shots[1][0])
    for got in (shots[1], shots[3]):
        assert all(np.array_equal(a, b) for a, b in zip(got, want))
