"""Crop modes (tripose.data.crop): box crops of real views against box-cut templates, on and off
the optical axis, the stored geometry the Predictor relies on, and the bad inputs."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from tripose.data.bop import BopObjects
from tripose.data.crop import box_window, cut_box, cut_centre, mask_box, resolve_crop
from tripose.data.realcrop import RealCrops
from tripose.data.samples import PatchSpec
from tripose.data.sets import render_patches
from tripose.data.toy import ToyObjects
from tripose.geometry.camera import LINEMOD_K
from tripose.geometry.quaternion import quaternion_angle_np, quaternion_to_matrix

from .bop_fixture import write_bop
from .conftest import compose

SIZE, CUBE = 64, 0.3


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_mask_box_uses_bop_convention():
    m = np.zeros((10, 12), bool)
    m[2:5, 3:9] = True
    assert mask_box(m) == [3.0, 2.0, 6.0, 3.0]
    assert mask_box(np.zeros((4, 4), bool)) is None


def test_resolve_crop():
    assert resolve_crop("auto", needs_depth=False) == "box"
    assert resolve_crop("auto", needs_depth=True) == "centre"
    assert resolve_crop("centre", needs_depth=False) == "centre"
    with pytest.raises(ValueError, match=r"data.crop must be one of \['auto', 'centre', 'box'\], got 'tight'"):
        resolve_crop("tight", needs_depth=False)


def test_box_window_centres_the_box_ray_and_measures_the_turned_box():
    box = [400.0, 100.0, 81.0, 61.0]
    point, Rc, half = box_window(LINEMOD_K, box, 0.8, 1.2)
    np.testing.assert_allclose(Rc @ point, [0, 0, 0.8], atol=1e-12)
    # The box centre's pixel lies on the ray.
    uv = LINEMOD_K @ point
    np.testing.assert_allclose(uv[:2] / uv[2], [440.0, 130.0], atol=1e-9)
    # Off axis, the turned box is a little smaller than the raw one, never larger.
    assert 0.9 * 1.2 * 81 / 2 < half <= 1.2 * 81 / 2


@pytest.fixture(scope="module")
def frames():
    """A 640x480 view of a toy object on the optical axis and one ~17 degrees off it."""
    from tripose.render.renderer import Renderer

    mesh = ToyObjects(2, seed=0).meshes()[1]
    R = quaternion_to_matrix(np.array([0.9, 0.2, -0.3, 0.25]) / np.linalg.norm([0.9, 0.2, -0.3, 0.25]))
    out = []
    with Renderer(640, 480) as r:
        r.set_mesh(mesh)
        for X in (np.array([0.0, 0.0, 0.7]), np.array([0.2, -0.08, 0.7])):
            out.append((r.render(LINEMOD_K, R, X), R, X))
    return mesh, out


@pytest.mark.parametrize("which", ["on-axis", "off-axis"])
def test_box_crop_matches_the_box_cut_template_of_its_pose(frames, which):
    """A box crop of a real view equals the box-cut render of the pose it stores, and that pose
    is within a few degrees of the centre crop's (the box centre's ray is near the centre's)."""
    from tripose.render.renderer import Renderer

    mesh, views = frames
    view, R, X = views[0 if which == "on-axis" else 1]
    crops = RealCrops(CUBE, SIZE, crop="box", box_scale=1.2)
    crops.add(view, R, X, 0, 0, 0, box=mask_box(view.mask))
    centre = RealCrops(CUBE, SIZE)
    centre.add(view, R, X, 0, 0, 0)
    a, c = crops.arrays(), centre.arrays()
    q_box = a["q"][0]
    # The two poses differ by the turn between the box centre's ray and the object centre's: a
    # few degrees, as the silhouette's box is not centred on the centre's projection.
    box = mask_box(view.mask)
    ray = np.linalg.inv(LINEMOD_K) @ np.array([box[0] + (box[2] - 1) / 2, box[1] + (box[3] - 1) / 2, 1.0])
    rays = np.degrees(np.arccos(ray @ X / np.linalg.norm(ray) / np.linalg.norm(X)))
    drift = np.degrees(quaternion_angle_np(q_box, c["q"][0]))
    assert rays < 5.0 and abs(drift - rays) < 0.5, (drift, rays)
    spec = PatchSpec(SIZE, CUBE, 2, crop="box", box_scale=1.2)
    with Renderer(SIZE * 2, SIZE * 2) as r:
        ref = render_patches(r, [mesh], [quaternion_to_matrix(q_box.astype(np.float64))[None]],
                             [np.array([np.linalg.norm(X)])], spec, "ref")
    # The real view's crop has no object mask (all ones inside the photo): compare what is not black.
    crop_obj = a["rgb"][0].max(axis=0) > 0
    ref_obj = ref["mask"][0, 0]
    iou = _iou(crop_obj, ref_obj)
    assert iou > 0.9, iou
    # The template's stored pose is the one it was asked for (its own box is centred already).
    assert np.degrees(quaternion_angle_np(ref["q"][0], q_box)) < 3.0
    # Same scale: the silhouettes' larger sides agree within 2 px of 64.
    side = lambda m: max(mask_box(m)[2:])  # noqa: E731
    assert abs(side(crop_obj) - side(ref_obj)) <= 2


def test_box_crop_geometry_gives_back_the_centre(frames):
    """What the Predictor does with a match: the template's patch-frame centre, its depth scaled
    by the focal ratio, turned back by Rc, lands on the real centre."""
    from tripose.render.renderer import Renderer

    mesh, views = frames
    view, R, X = views[1]
    q = cut_box(view, mask_box(view.mask), float(np.linalg.norm(X)), CUBE, SIZE, 1.2, centre=X)
    np.testing.assert_allclose(q.Rc.T @ q.centre, X, atol=1e-9)
    spec = PatchSpec(SIZE, CUBE, 2, crop="box", box_scale=1.2)
    # The template at the query's distance gives the centre to 1 cm; at another distance, to the
    # perspective error of taking the box size as inversely proportional to depth (a few %).
    for d, tol in ((float(np.linalg.norm(X)), 0.01), (0.5, 0.05 * 0.7)):
        with Renderer(SIZE * 2, SIZE * 2) as r:
            ref = render_patches(r, [mesh], [(q.Rc @ R)[None]], [np.array([d])], spec, "ref")
        c_t, f_t = ref["centre"][0].astype(np.float64), float(ref["focal"][0])
        X_hat = q.Rc.T @ np.array([c_t[0], c_t[1], c_t[2] * q.focal / f_t])
        assert np.linalg.norm(X_hat - X) < tol, (d, X_hat, X)


def test_centre_crop_records_its_camera():
    """An on-axis centre crop: focal S z / cube, the centre on the axis."""
    from tripose.data.view import View

    v = View(rgb=np.zeros((480, 640, 3), np.uint8), depth=np.zeros((480, 640), np.float32),
             mask=np.ones((480, 640), bool), K=LINEMOD_K, R=np.eye(3), t=np.zeros(3))
    c = cut_centre(v, np.array([0.0, 0.0, 0.8]), CUBE, SIZE)
    assert c.focal == pytest.approx(SIZE * 0.8 / CUBE)
    np.testing.assert_allclose(c.centre, [0, 0, 0.8])


@pytest.fixture(scope="module")
def bop(tmp_path_factory):
    root = tmp_path_factory.mktemp("bopcrop")
    info = write_bop(root, num_objects=2, frames=4)
    return root, info


def test_bop_box_crops_store_the_box_ray_pose(bop):
    root, info = bop
    src = BopObjects(root)
    a = src.real_samples(CUBE, SIZE, crop="box", box_scale=1.2)
    c = src.real_samples(CUBE, SIZE)
    assert len(a["obj"]) == 4 and a["centre"].shape == (4, 3) and a["focal"].shape == (4,)
    for i in range(4):
        # Box and centre rays of the fixture's objects are a few degrees apart, never more.
        assert np.degrees(quaternion_angle_np(a["q"][i], c["q"][i])) < 6.0
        # The object is centred and fills about 1 / box_scale of the patch.
        box = mask_box(a["rgb"][i].max(axis=0) > 0)
        assert abs(box[0] + box[2] / 2 - SIZE / 2) <= 2 and abs(box[1] + box[3] / 2 - SIZE / 2) <= 2
        assert abs(max(box[2:]) - SIZE / 1.2) <= 2


def test_bop_box_crop_without_a_box_names_file_and_frame(bop, tmp_path):
    dst = tmp_path / "bop"
    shutil.copytree(bop[0], dst)
    info_path = dst / "test" / "000001" / "scene_gt_info.json"
    info = json.loads(info_path.read_text())
    del info["2"][0]["bbox_visib"], info["2"][0]["bbox_obj"]
    info_path.write_text(json.dumps(info))
    src = BopObjects(dst)
    src.real_samples(CUBE, SIZE)  # centre crops need no box
    with pytest.raises(ValueError, match=r"scene_gt_info.json: frame 2, instance 0 has no bbox_visib/bbox_obj box"):
        src.real_samples(CUBE, SIZE, crop="box")


def test_unknown_crop_is_refused_with_the_choices():
    from tripose.run.config import ConfigError, validate

    with pytest.raises(ConfigError, match=r"data.crop must be one of \['auto', 'centre', 'box'\], got 'tight'"):
        validate(compose(["data.crop=tight"]))
    with pytest.raises(ConfigError, match="patch.box_scale must be >= 1"):
        validate(compose(["patch.box_scale=0.8"]))
    with pytest.raises(ValueError, match="data.crop must be one of"):
        PatchSpec(crop="tight")


def test_a_run_keeps_its_crop_mode_on_other_data(tmp_path):
    """compose_run pins data.crop to the run's own (centre for runs from before the key), even
    when another data group replaces the saved data subtree; an explicit data.crop wins."""
    from omegaconf import OmegaConf

    from tripose.run.folders import compose_run

    old = compose(["patch.channels=[rgb]"], output_dir=tmp_path)
    OmegaConf.set_struct(old, False)
    del old.data["crop"]  # a run trained before data.crop existed
    (tmp_path / ".hydra").mkdir()
    OmegaConf.save(old, tmp_path / ".hydra" / "config.yaml")
    (tmp_path / ".hydra" / "overrides.yaml").write_text("- patch.channels=[rgb]\n")
    assert compose_run(tmp_path).data.crop == "centre"
    assert compose_run(tmp_path, ["data=meshes", "data.root=/nowhere"]).data.crop == "centre"
    assert compose_run(tmp_path, ["data.crop=box"]).data.crop == "box"
    new = compose(["patch.channels=[rgb]", "data.crop=box"], output_dir=tmp_path)
    OmegaConf.save(new, tmp_path / ".hydra" / "config.yaml")
    assert compose_run(tmp_path, ["data=meshes", "data.root=/nowhere"]).data.crop == "box"
