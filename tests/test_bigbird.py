"""data=bigbird: a fixture in BigBIRD's published layout (h5py), rendered at known turntable
poses; the adapter must recover those poses and cut crops that match on-axis renders."""
from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from tests.conftest import check_figures
from tripose.data.bigbird import BigBirdObjects, reproject_depth
from tripose.data.samples import PatchSpec
from tripose.data.sets import render_patches
from tripose.geometry.camera import ray_to_axis_rotation
from tripose.geometry.quaternion import matrix_to_quaternion, quaternion_to_matrix

from .bigbird_fixture import (
    IR_FROM_RGB,
    K_DEPTH,
    K_RGB,
    camera_from_table,
    write_bigbird,
)
from .conftest import run_tiny

CUBE, SIZE = 0.3, 64


@pytest.fixture(scope="module")
def bigbird(tmp_path_factory):
    root = tmp_path_factory.mktemp("bigbird")
    return root, write_bigbird(root)


def test_recovers_turntable_poses(bigbird):
    root, _ = bigbird
    src = BigBirdObjects(root, cameras=(1, 5), angle_step=9)
    assert src.names == ["toy_a", "toy_b"]
    for c in (1, 5):
        for a in (0, 9, 27):
            R, t = src.pose("toy_a", c, a)
            T = camera_from_table(c, a)
            np.testing.assert_allclose(R, T[:3, :3], atol=1e-9)
            np.testing.assert_allclose(t, T[:3, 3], atol=1e-9)


def test_crops_match_on_axis_renders(bigbird):
    from tripose.render.renderer import Renderer

    root, info = bigbird
    src = BigBirdObjects(root, cameras=(1, 5), angle_step=9)
    a = src.real_samples(CUBE, SIZE)
    assert len(a["obj"]) == 2 * 2 * 4 and a["has_depth"].all()
    meshes = src.meshes()
    r = Renderer(2 * SIZE, 2 * SIZE)
    for i in range(len(a["obj"])):
        name = src.names[a["obj"][i]]
        c, ang = int(a["scene"][i]), int(a["frame"][i])
        T = camera_from_table(c, ang)
        centre = T[:3, :3] @ src.centre(name) + T[:3, 3]
        np.testing.assert_allclose(a["q"][i], matrix_to_quaternion(ray_to_axis_rotation(centre) @ T[:3, :3]), atol=1e-6)
        R = quaternion_to_matrix(a["q"][i].astype(np.float64))
        ref = render_patches(r, [meshes[a["obj"][i]]], [R[None]], [np.array([np.linalg.norm(centre)])], PatchSpec(SIZE, CUBE, 2), "ref")
        m, rm = a["mask"][i, 0], ref["mask"][0, 0]
        iou = (m & rm).sum() / (m | rm).sum()
        assert iou > 0.85, (i, iou)
        # Depth from the offset half-resolution sensor, reprojected: within 1.5 cm on the object.
        both = m & rm & (a["depth"][i, 0] < 1)
        dz = np.abs(a["depth"][i, 0].astype(np.float32) - ref["depth"][0, 0].astype(np.float32))[both] * CUBE
        assert both.sum() > 50 and np.median(dz) < 0.015, (i, np.median(dz))
    r.close()


def test_reproject_depth_plane():
    depth = np.full((120, 160), 1.0, np.float32)
    out = reproject_depth(depth, K_DEPTH, np.linalg.inv(IR_FROM_RGB), K_RGB, (240, 320))
    valid = out > 0
    # A fronto-parallel plane stays at 1 m after a sideways shift; the half-resolution points
    # cover a quarter of the colour pixels.
    assert 0.15 < valid.mean() < 0.3
    np.testing.assert_allclose(out[valid], 1.0, atol=1e-6)


@pytest.mark.parametrize(
    "breakage, error, match",
    [
        ("no_root", FileNotFoundError, "data.root: BigBIRD root not found"),
        ("no_calibration", FileNotFoundError, "calibration.h5"),
        ("no_key", KeyError, "NP1_rgb_K"),
        ("no_pose", FileNotFoundError, "NP5_0_pose.h5"),
        ("no_mesh", FileNotFoundError, "no mesh for BigBIRD object toy_a"),
        ("no_mask", FileNotFoundError, "BigBIRD mask missing.*NP1_0_mask.pbm"),
        ("bad_step", ValueError, "data.angle_step"),
    ],
)
def test_bad_bigbird_folders(bigbird, tmp_path, breakage, error, match):
    root = tmp_path / "bb"
    shutil.copytree(bigbird[0], root)
    d = root / "toy_a"
    kwargs = {"objects": ["toy_a"], "cameras": (1, 5), "angle_step": 9}
    if breakage == "no_root":
        root = tmp_path / "nowhere"
    elif breakage == "no_calibration":
        (d / "calibration.h5").unlink()
    elif breakage == "no_key":
        with h5py.File(d / "calibration.h5", "a") as f:
            del f["NP1_rgb_K"]
    elif breakage == "no_pose":
        (d / "poses" / "NP5_0_pose.h5").unlink()
    elif breakage == "no_mesh":
        shutil.rmtree(d / "meshes")
    elif breakage == "no_mask":
        (d / "masks" / "NP1_0_mask.pbm").unlink()
    elif breakage == "bad_step":
        kwargs["angle_step"] = 4
    with pytest.raises(error, match=match):
        BigBirdObjects(root, **kwargs).real_samples(CUBE, SIZE)


def test_tiny_training_on_bigbird(bigbird, tmp_path):
    m = run_tiny(["data=bigbird", f"data.root={bigbird[0]}", "data.cameras=[1,5]", "patch.channels=[rgb,depth,normals]"], tmp_path)
    # 2 objects x 2 cameras x 4 angles = 16 real crops; half are the test set.
    assert m["test/n"] == 8 and m["test/obj_toy_a/n"] == 4
    check_figures(m)


def test_box_crops_match_box_cut_renders(bigbird, tmp_path):
    """data.crop=box on BigBIRD: the window comes from the box of the object's mask, and the crop's
    mask matches the box-cut render of the pose it stores; without masks it is refused."""
    from tripose.render.renderer import Renderer

    root, _ = bigbird
    src = BigBirdObjects(root, cameras=(1, 5), angle_step=9)
    a = src.real_samples(CUBE, SIZE, crop="box", box_scale=1.2)
    meshes = src.meshes()
    spec = PatchSpec(SIZE, CUBE, 2, crop="box", box_scale=1.2)
    with Renderer(2 * SIZE, 2 * SIZE) as r:
        for i in range(0, len(a["obj"]), 3):
            R = quaternion_to_matrix(a["q"][i].astype(np.float64))
            d = float(np.linalg.norm(a["centre"][i]))
            ref = render_patches(r, [meshes[a["obj"][i]]], [R[None]], [np.array([d])], spec, "ref")
            m, rm = a["mask"][i, 0], ref["mask"][0, 0]
            assert (m & rm).sum() / (m | rm).sum() > 0.85, i
    bare = tmp_path / "bare"
    shutil.copytree(root, bare)
    for masks in bare.glob("*/masks"):
        shutil.rmtree(masks)
    with pytest.warns(UserWarning, match="no masks folder"), pytest.raises(ValueError, match="data.crop=box needs the object's box"):
        BigBirdObjects(bare, cameras=(1,), angle_step=9).real_samples(CUBE, SIZE, crop="box")
