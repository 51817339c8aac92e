"""The gradient verification (retrieval.verify=edges): its similarity on made edges, and on real
rendered templates rolled off the grid and pasted on clutter."""
from __future__ import annotations

import math

import pytest
import torch

from tests.conftest import TINY_REAL, compose
from tripose.augment.inplane import rotate_patches
from tripose.geometry.quaternion import quaternion_angle, rotate_pose
from tripose.retrieval.match import Matches
from tripose.retrieval.verify import (
    MIN_GRADIENT,
    N_BINS,
    QUERY_MIN_GRADIENT,
    SHARPNESS,
    EdgeTemplates,
    colour_gradients,
    gradient_features,
    response_maps,
    verify,
)
from tripose.run.config import ConfigError, validate


def _step(size: int = 16, vertical: bool = True, channel: int = 0) -> torch.Tensor:
    """(1, 3, S, S): one channel steps from 0 to 1 halfway across (vertical) or down."""
    img = torch.zeros(1, 3, size, size)
    if vertical:
        img[0, channel, :, size // 2:] = 1.0
    else:
        img[0, channel, size // 2:, :] = 1.0
    return img


def test_gradients_take_the_strongest_channel_and_ignore_the_edges_polarity():
    mag, theta = colour_gradients(_step(channel=1))
    # A unit step: the two columns beside it see half a unit per pixel (Sobel, normalised).
    assert mag[0, 5, 7].item() == pytest.approx(0.5) and mag[0, 5, 8].item() == pytest.approx(0.5)
    assert mag[0, 5, 2].item() == 0.0
    assert theta[0, 5, 7].item() == pytest.approx(0.0, abs=1e-6)  # the gradient points along x
    dark_to_bright, bright_to_dark = colour_gradients(_step(vertical=False))[1], colour_gradients(1 - _step(vertical=False))[1]
    assert dark_to_bright[0, 7, 5].item() == pytest.approx(math.pi / 2, abs=1e-6)
    assert bright_to_dark[0, 7, 5].item() == pytest.approx(math.pi / 2, abs=1e-6)  # mod 180 deg
    # A weaker step in another channel does not take over.
    both = _step(channel=0) + 0.3 * _step(vertical=False, channel=2)
    m2, t2 = colour_gradients(both)
    assert m2[0, 7, 7].item() == pytest.approx(0.5, abs=0.02) and t2[0, 7, 7].item() == pytest.approx(0.0, abs=0.1)


def test_a_feature_a_pixel_off_still_counts_within_the_spread():
    img = _step()
    size = img.shape[-1]
    pos, valid = gradient_features(img, torch.ones(1, 1, size, size, dtype=torch.bool), n_features=8)
    assert valid.any() and (pos[valid] // (size * size) == 0).all()  # bin 0: vertical edges
    shifted = torch.roll(img, 1, dims=-1)
    shifted[..., 0] = 0
    t = EdgeTemplates(torch.zeros(1), pos[None], valid[None], shift=0)  # the spread alone
    own, _ = t.scores(response_maps(img, spread=1), torch.zeros(1, 1, dtype=torch.long))
    off1, _ = t.scores(response_maps(shifted, spread=1), torch.zeros(1, 1, dtype=torch.long))
    off3, _ = t.scores(response_maps(shifted, spread=3), torch.zeros(1, 1, dtype=torch.long))
    # A feature's bin centre is half a bin from an axis-aligned edge: cos(half a bin), sharpened, is the top.
    top = math.cos(math.pi / N_BINS / 2) ** SHARPNESS
    assert own.item() == pytest.approx(top) and off3.item() == pytest.approx(top)
    assert off1.item() < 0.75 * top  # only the features on the column the shift still covers
    # An edge at 90 degrees to the features scores (sin of a bin's half-width), sharpened, at most.
    across = response_maps(_step(vertical=False), spread=3)
    score, _ = t.scores(across, torch.zeros(1, 1, dtype=torch.long))
    assert score.item() <= math.sin(math.pi / N_BINS / 2) ** SHARPNESS + 1e-6
    with pytest.raises(ValueError, match="verify_spread"):
        response_maps(img, spread=2)


def test_the_whole_template_may_move_by_the_shift():
    """All of a template's features moving together (a detection box a pixel or two off) count at
    the best offset within ``shift``; the spread alone forgives one pixel, not two."""
    img = torch.zeros(1, 3, 24, 24)
    img[0, 0, 6:18, 6:18] = 1.0  # a square: edges in two orientations
    pos, valid = gradient_features(img, torch.ones(1, 1, 24, 24, dtype=torch.bool), n_features=16)
    moved = torch.roll(img, (2, -2), dims=(-2, -1))
    cand = torch.zeros(1, 1, dtype=torch.long)
    own = EdgeTemplates(torch.zeros(1), pos[None], valid[None], shift=0).scores(response_maps(img), cand)[0]
    fixed = EdgeTemplates(torch.zeros(1), pos[None], valid[None], shift=0).scores(response_maps(moved), cand)[0]
    free = EdgeTemplates(torch.zeros(1), pos[None], valid[None], shift=1).scores(response_maps(moved), cand)[0]
    assert free.item() == pytest.approx(own.item()) and fixed.item() < 0.5 * own.item()
    with pytest.raises(ValueError, match="retrieval.verify_shift"):
        EdgeTemplates.from_patches(img.to(torch.uint8), torch.ones(1, 1, 24, 24, dtype=torch.bool), shift=-1)


def test_a_photos_weaker_edge_still_responds():
    """A query's gradient counts from QUERY_MIN_GRADIENT, under the templates' MIN_GRADIENT: a
    photo's edge is about 0.6 as strong as the render's."""
    assert QUERY_MIN_GRADIENT < MIN_GRADIENT
    for height, counts in ((2.2 * QUERY_MIN_GRADIENT, True), (1.8 * QUERY_MIN_GRADIENT, False)):
        r = response_maps(height * _step(), spread=1).reshape(N_BINS, 16, 16)
        # A step of height h: the two columns beside it see h / 2 per pixel.
        assert bool(r[0, 5, 7] > 0.5) is counts, (height, r[0, 5, 7])


@pytest.fixture(scope="module")
def templates(tmp_path_factory):
    """Real rendered templates of two toy objects (64 px, 15-degree in-plane steps)."""
    from tripose.run.builders import build_datamodule

    cache = tmp_path_factory.mktemp("verify")
    cfg = compose(["data.num_objects=2", *TINY_REAL, "patch.size=64", "views.inplane=true", "patch.channels=[rgb]",
                   f"paths.cache_dir={cache}"])
    dm = build_datamodule(cfg)
    dm.setup("test")
    return dm.sets["db"]


def test_verification_finds_the_template_and_roll_of_a_rolled_render_on_clutter(templates):
    """A template's render rolled by 10 degrees (between the grid's 15-degree in-plane steps),
    on coloured clutter: among the candidates given in a shuffled order, the verification answers
    that template rolled by +10 degrees, which is the query's exact pose."""
    db = templates
    g = torch.Generator().manual_seed(0)
    picks = torch.randperm(len(db), generator=g)[:12]
    angle = torch.full((len(picks),), math.radians(10.0))
    rgb, _, mask, _ = rotate_patches(db.rgb[picks], torch.ones(len(picks), 1, 64, 64), db.object_mask()[picks], angle)
    clutter = torch.rand(len(picks), 3, 8, 8, generator=g).repeat_interleave(8, 2).repeat_interleave(8, 3)
    query = torch.where(mask, rgb, clutter)
    truth = rotate_pose(db.q[picks], angle)
    edges = EdgeTemplates.from_patches(db.rgb, db.object_mask(), (-10.0, -5.0, 5.0, 10.0))
    assert torch.allclose(edges.rolls, torch.deg2rad(torch.tensor([-10.0, -5.0, 0.0, 5.0, 10.0])))
    # Candidates: every template of the query's object, in a random order, descriptor distances made up.
    cand = torch.stack([torch.nonzero(db.obj == db.obj[p])[:, 0][torch.randperm(int((db.obj == db.obj[p]).sum()),
                                                                                generator=g)] for p in picks])
    m = Matches(obj=db.obj[cand[:, 0]], q=db.q[cand[:, 0]], distance=torch.zeros(len(picks)), neighbours=cand,
                distances=torch.rand(cand.shape, generator=g))
    v = verify(m, db.obj, db.q, edges, response_maps(query))
    err = torch.rad2deg(quaternion_angle(v.q, truth))
    assert (v.best == picks).float().mean() >= 0.9 and (err < 1.0).float().mean() >= 0.9, (v.best, picks, err)
    # Where it answers with the query's own template, at the roll the query was given.
    own = v.best == picks
    assert ((v.roll[own] - math.radians(10.0)).abs() < 1e-6).float().mean() >= 0.9, v.roll
    # The neighbours come back re-ordered, the answer's first, each with its own distance.
    assert (v.neighbours[:, 0] == v.best).all()
    for i in range(len(picks)):
        assert v.distances[i, 0] == m.distances[i][m.neighbours[i] == v.best[i]][0]
    # Missing candidates (-1, as the box-shape gate leaves) never answer.
    holes = torch.where(torch.arange(cand.shape[1]) < 3, cand, torch.full_like(cand, -1))
    vh = verify(Matches(m.obj, m.q, m.distance, holes, m.distances), db.obj, db.q, edges, response_maps(query))
    assert (vh.best[:, None] == holes[:, :3]).any(1).all()


def test_template_features_stay_on_the_silhouette(templates):
    db = templates
    pos, valid = gradient_features(db.rgb[:20].float() / 255, db.object_mask()[:20])
    size = db.rgb.shape[-1]
    pix = pos % (size * size)
    near = torch.nn.functional.max_pool2d(db.object_mask()[:20].float(), 3, 1, 1).reshape(20, -1) > 0
    assert valid.sum(1).min() >= 16  # a rendered object has edges
    assert near.gather(1, pix)[valid].all()
    mag, _ = colour_gradients(db.rgb[:20].float() / 255)
    assert (mag.reshape(20, -1).gather(1, pix)[valid] > MIN_GRADIENT).all()


@pytest.mark.parametrize("overrides, message", [
    (["retrieval.verify=lines"], r"retrieval.verify must be null or edges, got 'lines'"),
    (["retrieval.verify=edges", "retrieval.verify_k=0"], r"retrieval.verify_k must be an integer >= 1"),
    (["retrieval.verify=edges", "retrieval.verify_rolls=[200]"], r"retrieval.verify_rolls must list rolls"),
    (["retrieval.verify=edges", "retrieval.verify_shift=9"], r"retrieval.verify_shift must be an integer 0..4"),
    (["retrieval.verify=edges", "retrieval.k=5", "retrieval.refine=true"], r"set retrieval.refine off"),
    (["retrieval.verify=edges", "retrieval.inplane_tta=[-7.5,7.5]"], r"set retrieval.inplane_tta off"),
])
def test_verification_settings_are_checked(overrides, message):
    with pytest.raises(ConfigError, match=message):
        validate(compose(overrides))


def test_the_settings_refuse_to_verify_without_the_queries_colour():
    from tripose.retrieval.index import Index
    from tripose.retrieval.match import RetrievalSettings

    s = RetrievalSettings(verify="edges", verify_k=3)
    idx = Index(torch.randn(10, 4), "torch")
    with pytest.raises(ValueError, match="needs the templates' edge features"):
        s.match(idx, torch.zeros(10, dtype=torch.long), torch.tensor([[1.0, 0, 0, 0]]).repeat(10, 1), torch.randn(2, 4))


def test_the_template_features_are_cached_by_their_pixels(templates, tmp_path, monkeypatch):
    """A second start reads the features instead of cutting them; other pixels or rolls miss."""
    from tripose.data import edge_cache
    from tripose.retrieval import verify as verify_module

    db = templates
    rgb, mask = db.rgb[:40], db.object_mask()[:40]
    first = edge_cache.cached_edge_templates(rgb, mask, (-5.0, 5.0), 1, str(tmp_path))
    plain = EdgeTemplates.from_patches(rgb, mask, (-5.0, 5.0))
    assert torch.equal(first.positions, plain.positions) and torch.equal(first.valid, plain.valid)
    assert torch.equal(first.rolls, plain.rolls) and len(list(tmp_path.glob("edges-*.npz"))) == 1
    calls = []
    real = verify_module.EdgeTemplates.from_patches
    monkeypatch.setattr(verify_module.EdgeTemplates, "from_patches",
                        classmethod(lambda cls, *a, **k: calls.append(1) or real(*a, **k)))
    again = edge_cache.cached_edge_templates(rgb, mask, (-5.0, 5.0), 2, str(tmp_path))
    assert not calls and torch.equal(again.positions, plain.positions) and again.shift == 2
    edge_cache.cached_edge_templates(rgb, mask, (-10.0,), 1, str(tmp_path))
    other = rgb.clone()
    other[0, 0, 0, 0] ^= 1
    edge_cache.cached_edge_templates(other, mask, (-5.0, 5.0), 1, str(tmp_path))
    assert len(calls) == 2 and len(list(tmp_path.glob("edges-*.npz"))) == 3


def test_window_max_is_max_pooling_at_stride_one():
    """The separable window maximum (10x faster on CPU) gives max pooling's exact values,
    borders included, for negative values too."""
    from tripose.retrieval.verify import window_max

    x = torch.randn(2, 3, 9, 13, generator=torch.Generator().manual_seed(0))
    for size in (1, 3, 5, 7):
        assert torch.equal(window_max(x, size), torch.nn.functional.max_pool2d(x, size, 1, size // 2)), size
    assert torch.equal(window_max(x[0, 0], 3), torch.nn.functional.max_pool2d(x[0, :1], 3, 1, 1)[0])
