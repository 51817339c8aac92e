from __future__ import annotations

import numpy as np
import pytest
import torch

from tripose.augment.clutter import RealClutter
from tripose.data.cache import cache_key, load_or_build
from tripose.data.samples import EvalSpec, PatchSpec, ViewSpec
from tripose.data.sets import build_sets
from tripose.data.toy import ToyObjects, toy_mesh
from tripose.data.triplets import TripletSampler, nearest_templates
from tripose.geometry.quaternion import quaternion_angle, rotate_pose


def test_toy_objects_deterministic_sized_distinct():
    a, b = toy_mesh(3, seed=7), toy_mesh(3, seed=7)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    meshes = ToyObjects(6, seed=0).meshes()
    sizes = [m.extents.max() for m in meshes]
    assert all(0.1 - 1e-6 <= s <= 0.25 + 1e-6 for s in sizes)
    assert len({round(float(m.volume), 8) for m in meshes}) == 6
    for m in meshes:
        np.testing.assert_allclose(m.bounds.mean(axis=0), 0, atol=1e-9)  # centred on the cube centre
        assert len(np.unique(m.visual.face_colors[:, :3], axis=0)) >= 3  # coloured parts


def test_toy_objects_not_symmetric_under_rotations():
    # Render-free check: no 90/180 degree rotation about an axis maps the vertex cloud onto itself.
    from scipy.spatial import cKDTree

    m = toy_mesh(0, seed=0)
    v = np.asarray(m.vertices)
    tree = cKDTree(v)
    for axis in np.eye(3):
        for ang in (np.pi / 2, np.pi):
            import trimesh

            R = trimesh.transformations.rotation_matrix(ang, axis)[:3, :3]
            d, _ = tree.query(v @ R.T)
            assert d.mean() > 0.005


@pytest.fixture(scope="module")
def tiny_sets(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    args = dict(
        meshes=ToyObjects(2, seed=0).meshes(), objects_key=ToyObjects(2, seed=0).key(),
        views=ViewSpec(db_level=1, train_level=1, inplane_step=45.0), patch=PatchSpec(size=32, render_scale=2),
        val=EvalSpec(per_object=3, seed=5), test=EvalSpec(per_object=4, seed=6), cache_dir=str(cache),
    )
    sets, hits = build_sets(**args)
    return sets, hits, args, cache


def test_sets_shapes_counts_and_ranges(tiny_sets):
    sets, hits, args, _ = tiny_sets
    assert not any(hits.values())
    n_views = 25  # icosphere level 1 has 42 vertices, 25 with z >= 0
    assert len(sets["db"]) == 2 * n_views * 3  # 3 in-plane angles at step 45
    assert len(sets["test"]) == 8 and len(sets["val"]) == 6
    for s in sets.values():
        assert s.rgb.dtype == torch.uint8 and s.rgb.shape[1:] == (3, 32, 32)
        assert 0 <= float(s.depth.min()) and float(s.depth.max()) <= 1
        torch.testing.assert_close(s.q.norm(dim=1), torch.ones(len(s)), atol=1e-5, rtol=0)
        assert s.mask.float().mean() > 0.02  # objects are visible
    # test views have a non-black background; templates are black but for anti-aliased edges
    bg_db = sets["db"].rgb.permute(0, 2, 3, 1)[~sets["db"].mask[:, 0]]
    bg_test = sets["test"].rgb.permute(0, 2, 3, 1)[~sets["test"].mask[:, 0]]
    assert bg_db.float().mean() < 3 and bg_test.float().mean() > 20


def test_second_prepare_hits_cache(tiny_sets):
    sets, _, args, cache = tiny_sets
    again, hits = build_sets(**args)
    assert all(hits.values())
    for k in sets:
        torch.testing.assert_close(again[k].rgb, sets[k].rgb)
    assert not list(cache.glob("*.tmp"))
    # A value that shapes a set changes its key.
    _, hits2 = build_sets(**{**args, "test": EvalSpec(per_object=5, seed=6)})
    assert hits2["db"] and hits2["train"] and not hits2["test"]


def test_cache_atomic_on_failure(tmp_path):
    def broken():
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        load_or_build(tmp_path, "x", {"a": 1}, broken)
    assert list(tmp_path.iterdir()) == []
    arrays, hit = load_or_build(tmp_path, "x", {"a": 1}, lambda: {"v": np.arange(3)})
    assert not hit
    arrays, hit = load_or_build(tmp_path, "x", {"a": 1}, broken)
    assert hit and arrays["v"].tolist() == [0, 1, 2]
    assert cache_key({"a": 1, "b": 2}) == cache_key({"b": 2, "a": 1}) != cache_key({"a": 1, "b": 3})


def test_triplets_puller_nearest_pusher_rules(tiny_sets):
    sets = tiny_sets[0]
    tr, db = sets["train"], sets["db"]
    near = nearest_templates(tr.obj, tr.q, db.obj, db.q)[:, 0]
    assert (db.obj[near] == tr.obj).all()
    i = 5
    same = (db.obj == tr.obj[i]).nonzero().squeeze(1)
    best = quaternion_angle(tr.q[i], db.q[same]).min()
    assert quaternion_angle(tr.q[i], db.q[near[i]]) == pytest.approx(float(best), abs=1e-6)

    s = TripletSampler(tr.obj, tr.q, db.obj, db.q, p_same_object=1.0, seed=3)
    a, p, k, *_ = s.sample(500)
    assert (db.obj[k] == tr.obj[a]).all() and (k != p).all()
    s0 = TripletSampler(tr.obj, tr.q, db.obj, db.q, p_same_object=0.0, seed=3)
    a, p, k, *_ = s0.sample(500)
    assert (db.obj[k] != tr.obj[a]).all()
    # seeded
    x = TripletSampler(tr.obj, tr.q, db.obj, db.q, seed=11).sample(64)
    y = TripletSampler(tr.obj, tr.q, db.obj, db.q, seed=11).sample(64)
    for u, v in zip(x, y):
        assert torch.equal(u, v)
    # Rolled anchors: the puller is the template nearest to the rolled pose, never the pusher.
    angle = torch.linspace(-0.6, 0.6, 200)
    t = TripletSampler(tr.obj, tr.q, db.obj, db.q, p_same_object=1.0, seed=5).sample(200, angle)
    assert torch.allclose(t.q_anchor, rotate_pose(tr.q[t.anchor], angle))
    for i in range(0, 200, 17):
        same = (db.obj == tr.obj[t.anchor[i]]).nonzero().squeeze(1)
        best = quaternion_angle(t.q_anchor[i], db.q[same]).min()
        assert quaternion_angle(t.q_anchor[i], db.q[t.puller[i]]) == pytest.approx(float(best), abs=1e-6)
    assert (db.obj[t.puller] == tr.obj[t.anchor]).all() and (t.pusher != t.puller).all()
    assert (t.puller != s.puller[t.anchor]).any()  # some rolls do move the puller


def test_near_pose_pushers_come_from_the_near_k_pool(tiny_sets):
    """data.near_k: with p_near=1, every same-object pusher is one of the near_k templates nearest
    the anchor's pose after the puller (never the puller); with p_near=0 the pushers spread over
    the object's templates as without a pool."""
    sets, *_ = tiny_sets
    tr, db = sets["train"], sets["db"]
    k = 3
    near = nearest_templates(tr.obj, tr.q, db.obj, db.q, k=k + 1)  # puller first, then the pool
    t = TripletSampler(tr.obj, tr.q, db.obj, db.q, p_same_object=1.0, near_k=k, p_near=1.0, seed=2).sample(400)
    pool = near[t.anchor, 1:]
    assert ((t.pusher[:, None] == pool).any(dim=1)).all() and (t.pusher != t.puller).all()
    # The pool is near in pose: its pushers are closer to the anchor than uniform ones on average.
    u = TripletSampler(tr.obj, tr.q, db.obj, db.q, p_same_object=1.0, near_k=k, p_near=0.0, seed=2).sample(400)
    ang = lambda s: float(quaternion_angle(tr.q[s.anchor], db.q[s.pusher]).mean())  # noqa: E731
    assert ang(t) < 0.5 * ang(u)
    assert not ((u.pusher[:, None] == near[u.anchor, 1:]).any(dim=1)).all()
    with pytest.raises(ValueError, match="data.near_k"):
        TripletSampler(tr.obj, tr.q, db.obj, db.q, near_k=-1)




def test_p_real_sets_the_share_of_real_anchors(tiny_sets):
    sets = tiny_sets[0]
    db, tr = sets["db"], sets["train"]
    real = torch.zeros(len(tr.obj), dtype=torch.bool)
    real[:5] = True  # a handful of "photos" among the renders
    uniform = TripletSampler(tr.obj, tr.q, db.obj, db.q, seed=0, real=real).sample(4000).anchor
    assert real[uniform].float().mean() < 0.1
    a = TripletSampler(tr.obj, tr.q, db.obj, db.q, seed=0, real=real, p_real=0.5).sample(4000).anchor
    assert abs(real[a].float().mean() - 0.5) < 0.03
    assert set(a[real[a]].tolist()) == set(range(5))
    with pytest.raises(ValueError, match="data.p_real"):
        TripletSampler(tr.obj, tr.q, db.obj, db.q, real=real, p_real=1.5)


def test_real_crop_surroundings_behind_rendered_anchors():
    from tripose.data.datamodule import TripletBatches
    from tripose.data.patches import InputFormat
    from tripose.data.samples import SampleSet

    s, n_syn, n_real = 16, 6, 2
    rgb = torch.zeros(n_syn + n_real, 3, s, s, dtype=torch.uint8)
    rgb[n_syn:] = 200  # "photos": bright everywhere
    mask = torch.zeros(n_syn + n_real, 1, s, s, dtype=torch.bool)
    mask[:, :, 6:10, 6:10] = True
    q = torch.tensor([[1.0, 0, 0, 0]]).repeat(n_syn + n_real, 1)
    real = torch.tensor([False] * n_syn + [True] * n_real)
    train = SampleSet(rgb, torch.ones(n_syn + n_real, 1, s, s).half(), mask, torch.zeros(n_syn + n_real, dtype=torch.long), q, real)
    db = SampleSet(rgb[:2], torch.ones(2, 1, s, s).half(), mask[:2], torch.zeros(2, dtype=torch.long), q[:2])
    sampler = TripletSampler(train.obj, train.q, db.obj, db.q, seed=0, real=real, p_real=0.0)
    fmt = InputFormat(("rgb",), "fixed", 0.3)
    for p, lit in ((0.0, 0.0), (1.0, 1.0)):
        clutter = RealClutter(train.rgb[real], train.depth[real], p)
        ds = TripletBatches(train, db, sampler, None, fmt, batch=8, steps=1, clutter=clutter)
        _, raw = ds.make_batch(return_raw=True)
        a = raw["rgb_anchor"]
        outside = ~mask[0, 0]
        assert float((a[:, :, outside] > 0.5).float().mean()) == lit  # the photo's clutter, or black
        assert float(a[:, :, ~outside].max()) == 0.0  # the rendered object itself is untouched
    rgb0 = train.rgb.clone()
    TripletBatches(train, db, sampler, None, fmt, batch=8, steps=1)
    assert train.rgb.is_contiguous() and torch.equal(train.rgb, rgb0)  # the caller's set is left as it was


def test_real_clutter_is_a_rolled_and_mirrored_photo():
    """Each cluttered patch's background is one real crop rolled by its drawn (dy, dx) and, if
    drawn, mirrored left-right (torch.roll and flip, the definition); the object stays."""
    s, n = 16, 40
    g = torch.Generator().manual_seed(0)
    crops = torch.randint(256, (5, 3, s, s), generator=g, dtype=torch.uint8)
    crop_depth = torch.rand(5, 1, s, s, generator=g).half()
    rgb, depth = torch.rand(n, 3, s, s, generator=g), torch.rand(n, 1, s, s, generator=g)
    mask = torch.zeros(n, 1, s, s, dtype=torch.bool)
    mask[:, :, 5:9, 6:11] = True
    rendered = torch.arange(n) % 3 != 0
    clutter = RealClutter(crops, crop_depth, 0.7)
    state = torch.Generator().manual_seed(7).get_state()
    g.set_state(state)
    out_rgb, out_depth = clutter(rgb, depth, mask, rendered, g)
    g.set_state(state)  # replay the draws, in RealClutter's order
    use = rendered & (torch.rand(n, generator=g) < 0.7)
    rows = use.nonzero().squeeze(1)
    src = torch.randint(5, (len(rows),), generator=g)
    shifts = s // 2 + torch.randint(-(s // 4), s // 4 + 1, (len(rows), 2), generator=g)
    flips = torch.rand(len(rows), generator=g) < 0.5
    assert 0 < len(rows) < n and flips.any() and (~flips).any()
    for r, j, (dy, dx), flip in zip(rows.tolist(), src.tolist(), shifts.tolist(), flips.tolist()):
        bg_rgb = torch.roll(crops[j].float() / 255, (dy, dx), dims=(1, 2))
        bg_depth = torch.roll(crop_depth[j].float(), (dy, dx), dims=(1, 2))
        if flip:
            bg_rgb, bg_depth = bg_rgb.flip(-1), bg_depth.flip(-1)
        torch.testing.assert_close(out_rgb[r], torch.where(mask[r], rgb[r], bg_rgb), rtol=0, atol=0)
        torch.testing.assert_close(out_depth[r], torch.where(mask[r], depth[r], bg_depth), rtol=0, atol=0)
    untouched = ~use
    assert torch.equal(out_rgb[untouched], rgb[untouched]) and torch.equal(out_depth[untouched], depth[untouched])


def test_real_anchors_surroundings_swapped_within_their_silhouette():
    """data.p_real_swap: a real anchor with a silhouette keeps the photo's pixels inside it and
    gets the background fill (here real clutter of the other photo) outside it, in the share p of
    real anchors; p=0 and a set without silhouettes leave the photos whole, drawing nothing."""
    from tripose.data.datamodule import TripletBatches
    from tripose.data.patches import InputFormat
    from tripose.data.samples import SampleSet

    s, n = 16, 2
    rgb = torch.randint(256, (n, 3, s, s), generator=torch.Generator().manual_seed(0), dtype=torch.uint8)  # "photos"
    sil = torch.zeros(n, 1, s, s, dtype=torch.bool)
    sil[:, :, 5:11, 4:12] = True
    q = torch.tensor([[1.0, 0, 0, 0]]).repeat(n, 1)
    obj = torch.zeros(n, dtype=torch.long)
    real = torch.ones(n, dtype=torch.bool)
    whole = torch.ones(n, 1, s, s, dtype=torch.bool)
    train = SampleSet(rgb, torch.ones(n, 1, s, s).half(), whole, obj, q, real, silhouette=sil)
    db = SampleSet(rgb[:1], torch.ones(1, 1, s, s).half(), whole[:1], obj[:1], q[:1])
    fmt = InputFormat(("rgb",), "fixed", 0.3)

    def anchors(p_swap, train=train, batch=400):
        sampler = TripletSampler(train.obj, train.q, db.obj, db.q, seed=0)
        clutter = RealClutter(train.rgb, train.depth, 1.0)
        ds = TripletBatches(train, db, sampler, None, fmt, batch=batch, steps=1, clutter=clutter, p_real_swap=p_swap)
        state = sampler.generator.get_state()
        _, raw = ds.make_batch(return_raw=True)
        sampler.generator.set_state(state)
        a_idx = sampler.sample(batch).anchor
        return raw["rgb_anchor"], a_idx

    inside, outside = sil[0, 0], ~sil[0, 0]
    for p in (0.0, 1.0, 0.5):
        a, idx = anchors(p)
        photo = rgb[idx].float() / 255
        assert torch.equal(a[:, :, inside], photo[:, :, inside])  # the object's pixels are the photo's
        swapped = (a[:, :, outside] != photo[:, :, outside]).flatten(1).any(1)  # noise photos: a shifted one differs
        assert abs(float(swapped.float().mean()) - p) < 0.06, p
    no_sil = SampleSet(rgb, torch.ones(n, 1, s, s).half(), whole, obj, q, real)
    a, idx = anchors(1.0, train=no_sil)
    assert torch.equal(a, rgb[idx].float() / 255)


@pytest.mark.parametrize("channels", [("rgb", "depth"), ("rgb", "depth", "normals")])
def test_bfloat16_batches_are_the_float32_batches_rounded(tiny_sets, channels):
    """Under a bf16 trainer the batches come in bfloat16 (the network's input as autocast would
    make it); the same draws as float32 batches, to bfloat16's rounding."""
    import copy

    from tripose.augment.inplane import InplaneJitter
    from tripose.augment.noises import FractalNoise
    from tripose.data.datamodule import TripletBatches
    from tripose.data.patches import InputFormat
    from tripose.run.builders import input_dtype

    sets = tiny_sets[0]
    fmt = InputFormat(channels, "fixed", 0.4)
    x = {}
    for dt in (torch.float32, torch.bfloat16):
        tr, db = copy.copy(sets["train"]), sets["db"]  # TripletBatches re-lays the colour out
        sampler = TripletSampler(tr.obj, tr.q, db.obj, db.q, seed=0)
        ds = TripletBatches(tr, db, sampler, FractalNoise(seed=1), fmt, batch=16, steps=1,
                            inplane=InplaneJitter(7.5), input_dtype=dt)
        x[dt] = ds.make_batch()["x"]
        assert x[dt].dtype == dt and x[dt].is_contiguous()
    a, b = x[torch.float32], x[torch.bfloat16].float()
    assert torch.allclose(b, a, rtol=2**-7, atol=1e-6)  # within a bfloat16 ulp, pullers and pushers included
    assert input_dtype("bf16-mixed") == torch.bfloat16 and input_dtype("32-true") == torch.float32
    assert input_dtype(32) == torch.float32 and input_dtype("16-mixed") == torch.float32


def test_nearest_template_to_a_rolled_pose_is_the_brute_force_one():
    """The sampler's per-object padded table gives the same template as an angle search over S_db."""
    g = torch.Generator().manual_seed(0)
    db_obj = torch.tensor([2] * 7 + [0] * 13 + [1] * 4)[torch.randperm(24, generator=g)]  # uneven, shuffled
    db_q = torch.nn.functional.normalize(torch.randn(24, 4, generator=g), dim=1)
    tr_obj = torch.randint(3, (50,), generator=g)
    tr_q = torch.nn.functional.normalize(torch.randn(50, 4, generator=g), dim=1)
    sampler = TripletSampler(tr_obj, tr_q, db_obj, db_q, seed=0)
    q = torch.nn.functional.normalize(torch.randn(50, 4, generator=g), dim=1)
    got = sampler.nearest(tr_obj, q)
    ang = quaternion_angle(q[:, None], db_q[None])
    ang[db_obj[None] != tr_obj[:, None]] = float("inf")
    assert torch.equal(got, ang.argmin(dim=1)) and torch.equal(db_obj[got], tr_obj)
