"""data=linemod (any BOP dataset): real crops at GT poses, the off-axis correction, the split,
and bad datasets. A tiny BOP dataset is rendered by the tests; ../shared/data/lmo when present."""
from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from tripose.data.bop import BopObjects
from tripose.data.real_split import split_real
from tripose.data.samples import PatchSpec
from tripose.data.sets import render_patches
from tripose.geometry.camera import ray_to_axis_rotation
from tripose.geometry.quaternion import (
    matrix_to_quaternion,
    quaternion_angle_np,
    quaternion_to_matrix,
)

from .bop_fixture import write_bop
from .conftest import SHARED_DATA, run_tiny

CUBE, SIZE = 0.3, 64


@pytest.fixture(scope="module")
def bop(tmp_path_factory):
    root = tmp_path_factory.mktemp("bop")
    info = write_bop(root, num_objects=2, frames=6)
    return root, info


def _copy(bop, tmp_path) -> Path:
    dst = tmp_path / "bop"
    shutil.copytree(bop[0], dst)
    return dst


def test_ray_to_axis_rotation():
    c = np.array([0.3, -0.2, 0.8])
    Rc = ray_to_axis_rotation(c)
    np.testing.assert_allclose(Rc @ c, [0, 0, np.linalg.norm(c)], atol=1e-12)
    np.testing.assert_allclose(Rc @ Rc.T, np.eye(3), atol=1e-12)
    # Minimal: the rotation axis is perpendicular to the optical axis (no roll about z).
    w, v = np.linalg.eig(Rc)
    axis = np.real(v[:, np.argmin(np.abs(w - 1))])
    assert abs(axis[2]) < 1e-9
    np.testing.assert_allclose(ray_to_axis_rotation(np.array([0, 0, 2.0])), np.eye(3))


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_real_crops_match_on_axis_renders(bop, renderer):
    """A crop of an off-axis object equals the on-axis render of the corrected pose."""
    root, info = bop
    src = BopObjects(root, min_visib=0.5)
    a = src.real_samples(CUBE, SIZE)
    assert len(a["obj"]) == 6 and a["has_depth"].all()
    meshes = src.meshes()
    # Model origin offset: the source centres each mesh on its box centre.
    for m in meshes:
        lo, hi = m.bounds
        np.testing.assert_allclose((lo + hi) / 2, 0, atol=1e-6)
    from tripose.render.renderer import Renderer

    r = Renderer(SIZE * 2, SIZE * 2)
    ious, ious_raw, off = [], [], []
    for i, (f, obj_id, R, t) in enumerate(info["gt"]):
        assert a["frame"][i] == f and src.obj_ids[a["obj"][i]] == obj_id
        c = R @ src.centre(obj_id) + t
        Rc = ray_to_axis_rotation(c)
        off.append(np.degrees(np.arccos(c[2] / np.linalg.norm(c))))
        np.testing.assert_allclose(a["q"][i], matrix_to_quaternion(Rc @ R), atol=1e-6)
        crop = a["depth"][i, 0].astype(np.float32) < 1.0
        spec = PatchSpec(SIZE, CUBE, 2)
        d = float(np.linalg.norm(c))
        ref = render_patches(r, [meshes[a["obj"][i]]], [(Rc @ R)[None]], [np.array([d])], spec, "ref")
        raw = render_patches(r, [meshes[a["obj"][i]]], [R[None]], [np.array([d])], spec, "raw")
        # Same criterion on both sides (depth inside the cube), so edge effects cancel.
        ious.append(_iou(crop, ref["depth"][0, 0] < 1.0))
        ious_raw.append(_iou(crop, raw["depth"][0, 0] < 1.0))
        both = crop & (ref["depth"][0, 0] < 1.0)
        # Depth re-measured along the turned axis: within 1 cm of the on-axis render's.
        dz = np.abs(a["depth"][i, 0].astype(np.float32) - ref["depth"][0, 0].astype(np.float32))[both] * CUBE
        assert np.median(dz) < 0.01
    r.close()
    assert min(off) > 10  # the fixture really is off-axis
    assert min(ious) > 0.9, ious
    assert np.mean(ious) > np.mean(ious_raw) + 0.03, (ious, ious_raw)


def test_real_crops_silhouettes_are_the_objects_pixels(bop):
    """Each real crop's silhouette, rendered at its GT pose, covers the object's pixels in the
    crop (the fixture's frames show the object alone on black) and nothing else, in both crop
    modes; the photo's mask stays the whole inside of the photo."""
    root, _ = bop
    src = BopObjects(root, min_visib=0.5)
    for crop in ("centre", "box"):
        a = src.real_samples(CUBE, SIZE, crop)
        sil, mask = a["silhouette"][:, 0], a["mask"][:, 0]
        assert sil.shape == mask.shape and sil.dtype == bool
        assert mask.mean() > 0.95 and not (sil & ~mask).any()
        lit = a["rgb"].max(axis=1) > 0  # the object's pixels: the frames' background is black
        # Within a pixel of each other (the photo's edges are anti-aliased, the silhouette is not).
        grow = lambda m: cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0  # noqa: E731
        for i in range(len(sil)):
            assert (sil[i] & grow(lit[i])).sum() >= 0.97 * sil[i].sum(), (crop, i)
            assert (lit[i] & grow(sil[i])).sum() >= 0.97 * lit[i].sum(), (crop, i)
            assert _iou(sil[i], lit[i]) > 0.7
        assert 0.05 < sil.mean() < 0.6


def test_split_nearest_to_templates():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(40, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    obj = torch.tensor([0] * 20 + [1] * 20)
    db_q = rng.normal(size=(10, 4))
    db_q /= np.linalg.norm(db_q, axis=1, keepdims=True)
    db_obj = torch.tensor([0] * 5 + [1] * 5)
    q_t, db_t = torch.from_numpy(q).float(), torch.from_numpy(db_q).float()
    tr, te = split_real(obj, q_t, db_obj, db_t, 0.5, seed=0)
    assert len(tr) == 20 and len(te) == 20 and set(tr.tolist()).isdisjoint(te.tolist())
    assert sorted(tr.tolist() + te.tolist()) == list(range(40))
    for o in (0, 1):
        assert int((obj[tr] == o).sum()) == 10
        # Every training sample of the object is at least as near to a template as every test one.
        near = lambda idx: np.array([quaternion_angle_np(q[i], db_q[(db_obj == o).numpy()]).min() for i in idx])  # noqa: E731
        assert near(tr[obj[tr] == o]).max() <= near(te[obj[te] == o]).min() + 1e-6
    tr0, te0 = split_real(obj, q_t, db_obj, db_t, 0.0)
    assert len(tr0) == 0 and len(te0) == 40
    assert torch.equal(split_real(obj, q_t, db_obj, db_t, 0.5, seed=0)[0], tr)


def _datamodule(root, tmp_path, channels=("rgb",), fraction=0.5, p_real=0.5):
    from tripose.augment.photometric import Photometric
    from tripose.data.datamodule import TriposeDataModule
    from tripose.data.patches import InputFormat
    from tripose.data.samples import EvalSpec, ViewSpec
    from tripose.data.triplets import SamplingSpec

    return TriposeDataModule(
        BopObjects(root, min_visib=0.5), ViewSpec(db_level=0, train_level=0, inplane=False, distance=0.8),
        PatchSpec(32, CUBE, 1), EvalSpec(per_object=2), EvalSpec(per_object=2), InputFormat(tuple(channels), "fixed", CUBE),
        background=None, color=Photometric(seed=0), cache_dir=str(tmp_path / "cache"),
        sampling=SamplingSpec(batch_size=16, steps_per_epoch=1, real_train_fraction=fraction, p_real=p_real),
    )


def test_datamodule_real_split_and_batches(bop, tmp_path):
    dm = _datamodule(bop[0], tmp_path)
    dm.setup()
    tr, te = dm.sets["train"], dm.sets["test"]
    # 3 crops per object: round(1.5) = 2 train, 1 test each.
    assert int(tr.real.sum()) == 4 and len(te) == 2 and bool(te.real.all())
    assert int((~tr.real).sum()) > 0  # the rendered training views are still there
    batch = next(iter(dm.train_dataloader()))
    assert batch["x"].shape == (48, 3, 32, 32) and torch.isfinite(batch["x"]).all()
    # fraction 0: every real crop is a test sample, none trains.
    dm0 = _datamodule(bop[0], tmp_path, fraction=0.0)
    dm0.setup()
    assert int(dm0.sets["train"].real.sum()) == 0 and len(dm0.sets["test"]) == 6


def test_depth_channels_on_colour_only_frames(bop, tmp_path):
    root = _copy(bop, tmp_path)
    (root / "test" / "000001" / "depth" / "000001.png").unlink()
    with pytest.raises(ValueError, match=r"patch.channels=\['rgb', 'depth'\] need depth.*000001.png"):
        _datamodule(root, tmp_path, channels=("rgb", "depth")).setup()
    _datamodule(root, tmp_path, channels=("rgb",)).setup()  # colour only is fine


def test_all_zero_depth_crop_refused_for_depth_channels(bop, tmp_path):
    import cv2

    root = _copy(bop, tmp_path)
    p = root / "test" / "000001" / "depth" / "000002.png"
    cv2.imwrite(str(p), np.zeros((480, 640), np.uint16))
    with pytest.raises(ValueError, match="need depth.*000002.png"):
        _datamodule(root, tmp_path, channels=("depth",)).setup()


def test_centre_near_border_pads(bop, tmp_path):
    root = _copy(bop, tmp_path)
    gt_path = root / "test" / "000001" / "scene_gt.json"
    gt = json.loads(gt_path.read_text())
    t = np.array(gt["0"][0]["cam_t_m2c"])
    gt["0"][0]["cam_t_m2c"] = [t[2] * 0.6, t[1], t[2]]  # centre projects outside the 640 px width
    gt_path.write_text(json.dumps(gt))
    a = BopObjects(root).real_samples(CUBE, SIZE)
    assert not a["mask"][0].all() and a["mask"][0].any()  # padded where the window leaves the image
    assert (a["rgb"][0][:, ~a["mask"][0, 0]] == 0).all()


@pytest.mark.parametrize(
    "breakage, error, match",
    [
        ("no_models", FileNotFoundError, "no models folder"),
        ("no_info", FileNotFoundError, "models info not found.*models_info.json"),
        ("bad_info", ValueError, "models_info.json is not valid JSON"),
        ("no_scene_gt", FileNotFoundError, "scene GT not found.*scene_gt.json"),
        ("empty_scene_gt", ValueError, "scene_gt.json is empty"),
        ("no_root", FileNotFoundError, "data.root: BOP dataset root not found"),
        ("unknown_obj", ValueError, "data.obj_ids: object 7"),
        ("visib", ValueError, "data.min_visib=0.99"),
        ("corrupt_ply", ValueError, r"obj_000001.ply"),
        ("depth_size", ValueError, "depth image .*000000.png is 20x10"),
        ("behind", ValueError, "behind the camera"),
    ],
)
def test_bad_bop_datasets(bop, tmp_path, breakage, error, match):
    import cv2

    root = _copy(bop, tmp_path)
    scene = root / "test" / "000001"
    kwargs = {}
    if breakage == "no_models":
        shutil.rmtree(root / "models")
    elif breakage == "no_info":
        (root / "models" / "models_info.json").unlink()
    elif breakage == "bad_info":
        (root / "models" / "models_info.json").write_text("{not json")
    elif breakage == "no_scene_gt":
        (scene / "scene_gt.json").unlink()
    elif breakage == "empty_scene_gt":
        (scene / "scene_gt.json").write_text("{}")
    elif breakage == "no_root":
        root = tmp_path / "nowhere"
    elif breakage == "unknown_obj":
        kwargs["obj_ids"] = [7]
    elif breakage == "visib":
        kwargs["min_visib"] = 0.99
        info = json.loads((scene / "scene_gt_info.json").read_text())
        for f in info.values():
            for i in f:
                i["visib_fract"] = 0.5
        (scene / "scene_gt_info.json").write_text(json.dumps(info))
    elif breakage == "corrupt_ply":
        p = root / "models" / "obj_000001.ply"
        p.write_bytes(p.read_bytes()[:300])
    elif breakage == "depth_size":
        cv2.imwrite(str(scene / "depth" / "000000.png"), np.zeros((10, 20), np.uint16))
    elif breakage == "behind":
        gt = json.loads((scene / "scene_gt.json").read_text())
        gt["0"][0]["cam_t_m2c"] = [0.0, 0.0, -500.0]
        (scene / "scene_gt.json").write_text(json.dumps(gt))
    with pytest.raises(error, match=match):
        src = BopObjects(root, **kwargs)
        src.meshes()
        src.real_samples(CUBE, SIZE)


def test_mesh_without_colour_or_texture_warns(tmp_path):
    import trimesh

    from tripose.render.mesh import load_mesh

    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    path = tmp_path / "plain.ply"
    box.export(path)
    with pytest.warns(UserWarning, match="plain.ply.*no colours"):
        m = load_mesh(path)
    assert (m.visual.vertex_colors[:, :3] == 180).all()


@pytest.mark.skipif(not (SHARED_DATA / "lmo").is_dir(), reason="../shared/data/lmo not present")
def test_shared_lmo_frames():
    src = BopObjects(SHARED_DATA / "lmo", min_visib=0.7, names={1: "ape", 8: "driller"})
    assert src.obj_ids == [1, 5, 6, 8, 9, 10, 11, 12] and src.names[0] == "ape" and src.names[3] == "driller"
    assert len(src.instances()) == 515  # DESIGN.md's yardstick count
    sym = src.symmetries()
    assert len(sym[5]) > 1 and len(sym[0]) == 1  # eggbox (10) is symmetric, ape is not
    for R in sym[5]:
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the scans have colours: no fallback warning
        meshes = src.meshes()
    assert all(0.05 < float(np.linalg.norm(m.extents)) < 0.35 for m in meshes)
    a = src.real_samples(0.25, 32)
    assert a["rgb"].shape == (515, 3, 32, 32) and int(a["has_depth"].sum()) >= 1
    q = a["q"].astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1, atol=1e-5)
    assert np.isfinite(quaternion_to_matrix(q)).all()


def test_tiny_training_on_bop_fixture(bop, tmp_path):
    m = run_tiny(["data=linemod", f"data.root={bop[0]}", "data.min_visib=0.5", "patch.channels=[rgb,depth,normals]"], tmp_path)
    # data=linemod names ids 1, 2 after LineMOD (ape, benchvise).
    assert m["test/n"] == 2 and m["test/obj_ape/n"] == 1 and m["test/obj_benchvise/n"] == 1


def test_real_crops_carry_their_boxes_shape(bop):
    """Box crops keep the detection box's log(w/h) (bbox_visib, what the box-shape gate compares);
    centre crops the rendered silhouette's, close to the shape of its patch's silhouette."""
    root, _ = bop
    src = BopObjects(root, min_visib=0.5)
    a = src.real_samples(CUBE, SIZE, "box")
    want = []
    for s, f, k in zip(a["scene"], a["frame"], a["inst"]):
        x, y, w, h = src.instance_box(int(s), int(f), int(k))
        want.append(np.log(w / h))
    assert a["aspect"].dtype == np.float32 and np.allclose(a["aspect"], want, atol=1e-6)
    assert np.ptp(a["aspect"]) > 0.1  # the fixture's boxes are not all one shape
    c = src.real_samples(CUBE, SIZE, "centre")
    from tripose.retrieval.aspect import mask_log_aspect
    in_patch = mask_log_aspect(torch.from_numpy(c["silhouette"])).numpy()
    assert np.abs(c["aspect"] - in_patch).max() < 0.15
