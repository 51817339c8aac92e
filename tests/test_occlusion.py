"""Occluders over rendered anchors (tripose.augment.occlusion): the covered share stays within its
bounds, photos are left alone, the draws replay from the seed, and training batches get them."""
from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from tripose.augment.occlusion import Occlusion, scale_shift_grid

S = 32


def _disc_batch(n: int, radius: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    yy, xx = torch.meshgrid(torch.arange(S), torch.arange(S), indexing="ij")
    disc = ((yy - S / 2 + 0.5) ** 2 + (xx - S / 2 + 0.5) ** 2) < radius**2
    mask = disc.expand(n, 1, S, S).clone()
    rgb = torch.where(mask, torch.tensor(0.8), torch.tensor(0.1)).expand(n, 3, S, S).clone()
    depth = torch.where(mask, torch.tensor(0.5), torch.tensor(1.0)).expand(n, 1, S, S).clone()
    return rgb, depth, mask


def _shapes(n: int = 6):
    rgb, depth, mask = _disc_batch(n, 10.0)
    return (rgb * 255).to(torch.uint8), depth.half(), mask


@pytest.mark.parametrize("max_fraction", [0.1, 0.3])
def test_covered_share_never_exceeds_its_bound(max_fraction):
    rgb, depth, mask = _disc_batch(200, 11.0)
    occ = Occlusion(p=1.0, max_fraction=max_fraction, min_fraction=0.02, scale=(0.4, 1.2), offset=(0.0, 1.2),
                    tries=6, seed=1)
    out_rgb, out_depth, out_mask, frac = occ(rgb, depth, mask, torch.ones(200, dtype=torch.bool), *_shapes())
    pasted = frac > 0
    assert pasted.float().mean() > 0.5  # most anchors found a placement within the bounds
    assert frac.max() <= max_fraction + 1e-6 and frac[pasted].min() >= 0.02 - 1e-6
    # The returned share is what was covered: the object pixels that lost their mask.
    lost = (mask & ~out_mask).flatten(1).sum(1) / mask.flatten(1).sum(1)
    torch.testing.assert_close(lost, frac)
    # Occluders sit in front: covered pixels are nearer than the object was.
    covered = mask & ~out_mask
    assert (out_depth[covered] < depth[covered]).all()
    assert (out_rgb[:, :, 0][~pasted] == rgb[:, :, 0][~pasted]).all()


def test_photos_are_left_alone_and_draws_replay():
    rgb, depth, mask = _disc_batch(50, 11.0)
    eligible = torch.arange(50) % 2 == 0
    a = Occlusion(p=1.0, seed=3)(rgb, depth, mask, eligible, *_shapes())
    b = Occlusion(p=1.0, seed=3)(rgb, depth, mask, eligible, *_shapes())
    c = Occlusion(p=1.0, seed=4)(rgb, depth, mask, eligible, *_shapes())
    assert (a[3][~eligible] == 0).all() and (a[0][~eligible] == rgb[~eligible]).all()
    for x, y in zip(a, b):
        assert torch.equal(x, y)
    assert not torch.equal(a[3], c[3])


def test_placement_grid_is_affine_grids():
    """The occluders' grid, built per axis, holds the values F.affine_grid gives for the same
    scale-and-shift maps (the batched product it replaces)."""
    g = torch.Generator().manual_seed(0)
    a = torch.empty(300).uniform_(0.8, 2.0, generator=g)
    tx, ty = torch.randn(300, generator=g), torch.randn(300, generator=g)
    theta = torch.zeros(300, 2, 3)
    theta[:, 0, 0] = theta[:, 1, 1] = a
    theta[:, 0, 2], theta[:, 1, 2] = tx, ty
    for size in (S, 64, 17):
        ref = F.affine_grid(theta, [300, 1, size, size], align_corners=False)
        torch.testing.assert_close(scale_shift_grid(a, tx, ty, size), ref, rtol=0, atol=1e-6)


def test_clutter_paints_the_occluders():
    rgb, depth, mask = _disc_batch(40, 11.0)
    clutter = torch.full((3, 3, S, S), 17, dtype=torch.uint8)
    out, _, out_mask, frac = Occlusion(p=1.0, p_clutter=1.0, seed=0)(rgb, depth, mask, torch.ones(40, dtype=torch.bool),
                                                                    *_shapes(), clutter)
    covered = (mask & ~out_mask).expand(-1, 3, -1, -1)
    assert frac.max() > 0 and torch.allclose(out[covered], torch.tensor(17 / 255))


@pytest.mark.parametrize("kw, match", [
    ({"p": 1.5}, r"augment.occlusion.p must be in \[0, 1\]"),
    ({"max_fraction": 0.1, "min_fraction": 0.2}, "min_fraction <= max_fraction"),
    ({"scale": (0.0, 1.0)}, "augment.occlusion.scale"),
    ({"tries": 0}, "augment.occlusion.tries"),
])
def test_bad_occlusion_settings_name_the_key(kw, match):
    with pytest.raises(ValueError, match=match):
        Occlusion(**kw)


def test_training_batches_get_occluders(tmp_path):
    from tests.conftest import compose
    from tripose.run.builders import build_datamodule

    cfg = compose(["views.db_level=0", "views.train_level=1", "patch.size=32", "data.num_objects=2",
                   "augment.occlusion.p=1.0", "noise=none", "augment.inplane_deg=0", f"paths.cache_dir={tmp_path}"])
    dm = build_datamodule(cfg)
    dm.setup()
    ds = dm.train_dataloader().dataset
    assert ds.occlusion is not None
    _, raw = ds.make_batch(return_raw=True)
    # On black backgrounds without noise, an occluder shows as colour outside the object's own silhouette.
    cfg_off = compose(["views.db_level=0", "views.train_level=1", "patch.size=32", "data.num_objects=2",
                       "noise=none", "augment.inplane_deg=0", f"paths.cache_dir={tmp_path}"])
    dm_off = build_datamodule(cfg_off)
    dm_off.setup()
    ds_off = dm_off.train_dataloader().dataset
    assert ds_off.occlusion is None
    _, raw_off = ds_off.make_batch(return_raw=True)
    changed = (raw["rgb_anchor"] - raw_off["rgb_anchor"]).abs().flatten(1).amax(1) > 0
    assert changed.float().mean() > 0.3
