"""Figures a reader can trust: the fixed tune/report split of the real test crops, the stricter
frames protocol, the 95% intervals, and detector-like boxes."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tripose.data.box_jitter import jitter_box
from tripose.data.bop import BopObjects
from tripose.data.tune_split import crop_roles, frame_positions, frame_role, role_masks
from tripose.metrics.intervals import bootstrap_mean, rate_intervals, wilson
from tripose.run.config import ConfigError, validate

from .bop_fixture import write_bop
from .conftest import TINY_REAL, compose


@pytest.fixture(scope="module")
def bop_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("bop")
    write_bop(root, num_objects=2, frames=8)
    return root


def test_frames_alternate_by_their_position_in_the_scene():
    frames = [(2, 17), (2, 3), (2, 36), (1, 5), (2, 39), (1, 9)]
    pos = frame_positions(frames)
    assert pos == {(2, 3): 0, (2, 17): 1, (2, 36): 2, (2, 39): 3, (1, 5): 0, (1, 9): 1}
    roles = crop_roles(np.array([2, 2, 2, 2, 1, 1]), np.array([3, 17, 36, 39, 5, 9]), pos)
    assert roles.tolist() == ["tune", "report", "tune", "report", "tune", "report"]
    strict = crop_roles(np.array([2, 2, 2, 2]), np.array([3, 17, 36, 39]), pos, "frames")
    assert strict.tolist() == ["tune", "report", "train", "train"]
    # The strict protocol's tune and report frames lie inside the paper protocol's.
    for p in range(40):
        if frame_role(p, "frames") != "train":
            assert frame_role(p, "frames") == frame_role(p, "poses")
    masks = role_masks(roles)
    assert masks["tune"].tolist() == [True, False, True, False, True, False]
    assert not (masks["tune"] & masks["report"]).any() and (masks["tune"] | masks["report"]).all()
    with pytest.raises(ValueError, match="scene 2 frame 4: the frame is not among"):
        crop_roles(np.array([2]), np.array([4]), pos)
    with pytest.raises(ValueError, match="data.real_split must be one of"):
        frame_role(0, "random")


def test_wilson_intervals_against_published_values():
    # Wilson (1927) as tabulated by Newcombe (1998), method 3: 81/263 -> 0.2553 .. 0.3662.
    lo, hi = wilson(81, 263)
    assert lo == pytest.approx(0.2553, abs=1e-4) and hi == pytest.approx(0.3662, abs=1e-4)
    # 0 of 10 and 10 of 10 stay within [0, 1] and are not empty.
    assert wilson(0, 10)[0] == 0.0 and wilson(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)
    assert wilson(10, 10)[1] == pytest.approx(1.0) and wilson(10, 10)[0] == pytest.approx(0.7225, abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="outside"):
        wilson(11, 10)


def test_rate_intervals_count_what_each_rate_counts():
    m = {"report/n": 100.0, "report/classification": 0.8, "report/acc_20": 0.5, "report/acc_20_all": 0.4,
         "report/mean_angle_err": 12.0, "report/obj_ape/classification": 1.0, "report/obj_ape/n": 3.0}
    ci = rate_intervals(m)
    assert ci["report/n_classified"] == 80.0
    assert ci["report/classification_ci95"] == pytest.approx(list(wilson(80, 100)))
    assert ci["report/acc_20_ci95"] == pytest.approx(list(wilson(40, 80)))  # of the 80 recognised
    assert ci["report/acc_20_all_ci95"] == pytest.approx(list(wilson(40, 100)))
    assert "report/mean_angle_err_ci95" not in ci and not any("obj_ape" in k for k in ci)


def test_the_bootstrap_resamples_whole_frames():
    # Two frames: one of 9 hits, one of a single miss. Resampling targets would give a narrow
    # interval near 0.9; resampling frames gives the means of {A, A}, {A, B}, {B, B}: 1, 0.9, 0.
    v = [1.0] * 9 + [0.0]
    g = [0] * 9 + [1]
    lo, hi = bootstrap_mean(v, g, n_boot=4000, seed=3)
    assert lo == 0.0 and hi == 1.0
    assert bootstrap_mean(v, g, n_boot=500, seed=3) == bootstrap_mean(v, g, n_boot=500, seed=3)
    assert all(math.isnan(x) for x in bootstrap_mean([], []))


def test_box_jitter_is_seeded_per_instance_and_within_its_bounds():
    box = [100.0, 50.0, 40.0, 80.0]
    assert jitter_box(box, 0.0, 0, 1, 2, 0) == box
    j = jitter_box(box, 0.2, 0, 1, 2, 0)
    assert j == jitter_box(box, 0.2, 0, 1, 2, 0) and j != jitter_box(box, 0.2, 0, 1, 3, 0)
    for k in range(200):
        x, y, w, h = jitter_box(box, 0.2, 7, 1, 2, k)
        assert 0.8 * 40 <= w <= 1.2 * 40 and 0.8 * 80 <= h <= 1.2 * 80
        assert abs(x + w / 2 - 120) <= 0.1 * 40 + 1e-9 and abs(y + h / 2 - 90) <= 0.1 * 80 + 1e-9
    with pytest.raises(ValueError, match=r"data.box_jitter must be in \[0, 0.5\)"):
        jitter_box(box, 0.5, 0, 1, 2, 0)


def test_a_bop_source_jitters_its_boxes_and_the_crops_follow(bop_root, tmp_path):
    plain, shaken = BopObjects(bop_root, min_visib=0.5), BopObjects(bop_root, min_visib=0.5, box_jitter=0.2, box_seed=4)
    assert shaken.instance_box(1, 0, 0) != plain.instance_box(1, 0, 0)
    assert shaken.instance_box(1, 0, 0) == jitter_box(plain.instance_box(1, 0, 0), 0.2, 4, 1, 0, 0)
    from tripose.data.samples import PatchSpec
    from tripose.data.sets import build_real

    a, _ = build_real(plain, PatchSpec(size=32, cube=0.25, crop="box"), str(tmp_path))
    b, hit = build_real(shaken, PatchSpec(size=32, cube=0.25, crop="box"), str(tmp_path))
    assert not hit  # its own cache entry, not the plain boxes' crops
    assert np.array_equal(a["frame"], b["frame"]) and np.array_equal(a["inst"], b["inst"])
    assert not np.array_equal(a["rgb"], b["rgb"])  # other windows: other crops of the same instances
    assert not np.allclose(a["aspect"], b["aspect"])  # and other box shapes for the gate


def test_real_test_sets_have_tune_and_report_halves(bop_root, tmp_path):
    from tripose.run.builders import build_datamodule

    base = ["data=linemod", f"data.root={bop_root}", "data.min_visib=0.5", f"paths.cache_dir={tmp_path / 'cache'}", *TINY_REAL]
    dm = build_datamodule(compose(base))
    dm.setup("fit")
    info, sub = dm.real_test_info, dm.test_subsets
    assert set(sub) == {"tune", "report"} and int(sub["tune"].sum() + sub["report"].sum()) == len(dm.sets["test"])
    # The fixture's frames 0..7 are tune at even positions: frames 0, 2, 4, 6.
    assert sorted(set(info["frame"][sub["tune"].numpy()].tolist())) <= [0, 2, 4, 6]
    assert set(info["frame"][sub["report"].numpy()].tolist()) <= {1, 3, 5, 7}
    # data.real_split=frames: the crops of frames 2, 3, 6, 7 train; no test crop shares their frames.
    strict = build_datamodule(compose([*base, "data.real_split=frames"]))
    strict.setup("fit")
    tested = set(strict.real_test_info["frame"].tolist())
    assert tested == {0, 1, 4, 5}
    trained = strict.sets["train"]
    assert int(trained.real.sum()) == 4


def test_jittered_boxes_test_the_same_instances(bop_root, tmp_path):
    """Box crops' poses include the turn onto the box centre's ray, so the paper's split must rank
    the unjittered crops: a jittered evaluation tests the same instances, in other windows."""
    from tripose.run.builders import build_datamodule

    base = ["data=linemod", f"data.root={bop_root}", "data.min_visib=0.5", "data.crop=box",
            f"paths.cache_dir={tmp_path / 'cache'}", *TINY_REAL]
    sets = []
    for j in ("0.0", "0.3"):
        dm = build_datamodule(compose([*base, f"data.box_jitter={j}"]))
        dm.setup("test")
        sets.append((dm.real_test_info, dm.sets["test"]))
    (a, ta), (b, tb) = sets
    for k in ("scene", "frame", "inst", "role"):
        assert np.array_equal(a[k], b[k]), k
    assert not np.array_equal(ta.rgb.numpy(), tb.rgb.numpy())
    # The split ranks the plain crops' poses, not the jittered ones (which moved with their rays).
    from tripose.data.samples import SampleSet
    from tripose.data.sets import build_real

    plain, _ = build_real(BopObjects(bop_root, min_visib=0.5), dm.patch, str(tmp_path / "cache"))
    shaken, _ = build_real(dm.objects, dm.patch, str(tmp_path / "cache"))
    ranked = dm._split_poses(SampleSet.from_arrays(shaken, real=True), shaken)
    assert np.array_equal(ranked.numpy(), plain["q"]) and not np.allclose(shaken["q"], plain["q"])


@pytest.mark.parametrize("override, message", [
    ("data.box_jitter=0.5", r"data.box_jitter must be a number in \[0, 0.5\)"),
    ("data.box_jitter=-0.1", r"data.box_jitter must be a number in \[0, 0.5\)"),
    ("data.box_jitter=much", r"data.box_jitter must be a number"),
    ("data.real_split=random", r"data.real_split must be one of \['poses', 'frames'\]"),
])
def test_bad_real_protocol_keys_name_the_key(bop_root, override, message):
    cfg = compose(["data=linemod", f"data.root={bop_root}", override])
    with pytest.raises(ConfigError, match=message):
        validate(cfg)


def test_frames_protocol_needs_real_frames_and_the_paper_protocol(bop_root):
    with pytest.raises(ConfigError, match="data.real_split=frames splits real frames, but data=toy has none"):
        validate(compose(["+data.real_split=frames"]))
    with pytest.raises(ConfigError, match="data.real_split=frames trains on half of the test frames, which data.protocol=bop"):
        validate(compose(["data=bop", f"data.root={bop_root}", "data.real_split=frames"]))


def test_the_box_gate_on_centre_crops_of_real_frames_is_refused(bop_root):
    cfg = compose(["data=linemod", f"data.root={bop_root}", "data.crop=centre", "retrieval.aspect_tol=0.26"])
    with pytest.raises(ConfigError, match="data.crop=centre cuts real crops around the GT centre and has no box"):
        validate(cfg)
    validate(compose(["data=linemod", f"data.root={bop_root}", "data.crop=box", "retrieval.aspect_tol=0.26"]))
    validate(compose(["data.crop=centre", "retrieval.aspect_tol=0.26"]))  # rendered test views: no oracle


def test_subset_on_a_run_without_real_crops_is_refused(tmp_path):
    from tripose.evaluate import evaluate

    cfg = compose(["data.num_objects=2"])
    with pytest.raises(ConfigError, match="subset=report: the tune and report crops are parts of a real test set"):
        evaluate(cfg, tmp_path / "none.ckpt", tmp_path, subset="report")
    with pytest.raises(ConfigError, match=r"subset must be one of \['tune', 'report'\]"):
        evaluate(cfg, tmp_path / "none.ckpt", tmp_path, subset="all")


def test_targets_files_give_their_inst_count(bop_root, tmp_path):
    import shutil

    root = tmp_path / "t"
    shutil.copytree(bop_root, root)
    (root / "targets.json").write_text(json.dumps([{"scene_id": 1, "im_id": 0, "obj_id": 1, "inst_count": 2}]))
    src = BopObjects(root, targets="targets.json")
    assert src.target_count(1, 0, 1) == 2 and src.target_count(1, 1, 1) is None
    (root / "bad.json").write_text(json.dumps([{"scene_id": 1, "im_id": 0, "obj_id": 1, "inst_count": 0}]))
    with pytest.raises(ValueError, match="bad.json: entry 0 is not"):
        BopObjects(root, targets="bad.json")
    inst = src.frame_instances(1, 0)
    assert len(inst) == 1 and inst[0][0] == 1 and 0 <= inst[0][3] <= 1
