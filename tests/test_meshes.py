"""data=meshes: a folder of the user's own models; units, colours and missing textures."""
from __future__ import annotations

import warnings

import numpy as np
import pytest
import trimesh

from tripose.data.meshes import MeshObjects
from tripose.data.toy import toy_mesh

from .conftest import SHARED_DATA, run_tiny


def _folder(tmp_path):
    d = tmp_path / "models"
    d.mkdir()
    for i, ext in enumerate(("ply", "glb")):
        m = toy_mesh(i, seed=7)
        m.apply_scale(1000.0)  # millimetres
        m.apply_translation([30.0, -10.0, 5.0])  # not centred
        m.export(d / f"part{i}.{ext}")
    (d / "notes.txt").write_text("not a mesh")
    return d


def test_folder_of_meshes_in_millimetres(tmp_path):
    src = MeshObjects(_folder(tmp_path), units=0.001)
    assert src.names == ["part0", "part1"]
    for m, i in zip(src.meshes(), range(2)):
        lo, hi = m.bounds
        np.testing.assert_allclose((lo + hi) / 2, 0, atol=1e-6)
        ref = toy_mesh(i, seed=7)
        np.testing.assert_allclose(np.max(hi - lo), np.max(ref.extents), rtol=1e-4)
        assert len(np.unique(m.visual.vertex_colors[:, :3], axis=0)) > 1  # colours survived the files


def test_wrong_units_stop_unless_the_user_insists(tmp_path):
    folder = _folder(tmp_path)
    # Millimetre values read as metres: a useless model, so the run stops and names the fix.
    with pytest.raises(ValueError, match=r"part0.ply is 1\d\d m across with data.units=1.0: is it in "
                                         r"millimetres\? give data.units=0.001; data.units_check=false"):
        MeshObjects(folder, units=1.0).meshes()
    with pytest.warns(UserWarning, match="m across with data.units=1.0: is it in millimetres"):
        meshes = MeshObjects(folder, units=1.0, units_check=False).meshes()
    assert np.max(meshes[0].extents) > 100  # trained as it is, as asked
    # Centimetres read as millimetres: too small, and the hint finds the scale that fits.
    with pytest.raises(ValueError, match=r"0.0\d+ m across with data.units=1e-05: is it in millimetres"):
        MeshObjects(folder, units=1e-5).meshes()


def test_bad_mesh_folders(tmp_path):
    with pytest.raises(FileNotFoundError, match="data.root: mesh folder not found"):
        MeshObjects(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no mesh file"):
        MeshObjects(tmp_path / "empty")
    with pytest.raises(ValueError, match="data.units"):
        MeshObjects(_folder(tmp_path), units=0)
    two = tmp_path / "two"
    two.mkdir()
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(two / "004.obj")
    trimesh.creation.box(extents=(0.1, 0.1, 0.1)).export(two / "004.glb")
    with pytest.raises(ValueError, match=r"004.glb and 004.obj in .* are one object in two formats"):
        MeshObjects(two)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "broken.ply").write_text("ply\nformat ascii 1.0\nelement vertex 3\n")
    with pytest.raises(ValueError, match="broken.ply"):
        MeshObjects(bad).meshes()
    flat = tmp_path / "flat"
    flat.mkdir()
    trimesh.Trimesh(vertices=np.zeros((3, 3)), faces=np.zeros((0, 3), int)).export(flat / "nofaces.ply")
    with pytest.raises(ValueError, match="nofaces.ply"):
        MeshObjects(flat).meshes()


@pytest.mark.skipif(not (SHARED_DATA / "meshes").is_dir(), reason="../shared/data/meshes not present")
def test_shared_textured_and_untextured_meshes(tmp_path):
    import shutil

    d = tmp_path / "m"
    d.mkdir()
    for f in ("hope/hope_000002.ply", "hope/hope_000002.png", "ycbv/obj_000001.ply"):
        shutil.copy(SHARED_DATA / "meshes" / f, d / f.split("/")[-1])
    src = MeshObjects(d, units=0.001)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        hope, ycb = src.meshes()
    msgs = [str(x.message) for x in w]
    assert any("obj_000001.ply" in m and "texture missing" in m for m in msgs), msgs
    assert not any("hope_000002" in m for m in msgs), msgs  # its texture is there
    assert isinstance(hope.visual, trimesh.visual.TextureVisuals)
    assert (ycb.visual.vertex_colors[:, :3] == 180).all()


def test_tiny_training_on_mesh_folder(tmp_path, caplog):
    import logging

    with caplog.at_level(logging.INFO):
        m = run_tiny(["data=meshes", f"data.root={_folder(tmp_path)}", "data.units=0.001", "data.test_per_object=5"],
                     tmp_path)
    assert m["test/n"] == 10 and m["test/obj_part1/n"] == 5
    # A model file's frame says nothing of which side is up: data=meshes covers every side, and says so.
    assert "views: the whole view sphere of each object (model frame, z up in the image), 12 template viewpoints" \
        in caplog.text


def test_the_upper_view_range_says_what_it_leaves_out(tmp_path, caplog):
    import logging

    with caplog.at_level(logging.INFO):
        run_tiny(["data=meshes", f"data.root={_folder(tmp_path)}", "data.units=0.001", "data.test_per_object=2",
                  "views.hemisphere=upper", "data.up_axis=y"], tmp_path)
    assert "views: the upper half of each object's view sphere: seen from its model frame's +y side" in caplog.text
    assert "a view from the other side is not recognised (views.hemisphere=full covers it" in caplog.text


def _viewpoints(Rs: np.ndarray) -> np.ndarray:
    """(N, 3) unit vectors from the object to the camera, model frame, of views at (R, [0, 0, d])."""
    return -Rs[:, 2, :]  # the camera centre -R^T t, over d


@pytest.mark.parametrize("up_axis", ["z", "y", "-y", "x", "-z"])
def test_the_upper_view_range_turns_with_the_up_axis(up_axis):
    from tripose.data.sets import grid_rotations, random_rotations
    from tripose.geometry.sampling import UP_AXES

    u = np.array(UP_AXES[up_axis], float)
    for Rs in (grid_rotations(2, True, 45, 15, "upper", up_axis),
               random_rotations(500, 45, np.random.default_rng(0), "upper", up_axis)):
        assert (_viewpoints(Rs) @ u >= -1e-9).all()  # every view on the up axis' side
        assert (_viewpoints(Rs) @ u > 0.9).any()  # and some from right above
    grid = grid_rotations(2, False, 45, 15, "upper", up_axis)
    side = np.abs(_viewpoints(grid) @ u) < 0.9  # not the top views, where "up" is undefined
    assert ((grid @ u)[side, 1] < 0).all()  # the up axis points up in the image (y down) without a roll


def test_the_full_view_range_sees_every_side():
    from tripose.data.sets import grid_rotations, random_rotations

    grid = grid_rotations(2, False, 45, 15, "full", "y")
    assert len(grid) == 162 and len(grid_rotations(2, False, 45, 15)) == 89
    rand = random_rotations(2000, 45, np.random.default_rng(0), "full")
    for v in (_viewpoints(grid), _viewpoints(rand)):
        assert (v[:, 2] < -0.9).any() and (v[:, 2] > 0.9).any()  # from below and from above
    assert abs(_viewpoints(rand).mean(0)).max() < 0.05  # uniform: no side favoured


def test_a_y_up_model_with_its_up_axis_renders_the_z_up_templates(renderer):
    """The same object, in a z-up and in a y-up file: with data.up_axis=y the y-up file's views
    show exactly what the z-up file's show, each rotation in its own file's frame."""
    from tripose.data.sets import grid_rotations
    from tripose.geometry.camera import LINEMOD_K
    from tripose.geometry.sampling import up_rotation

    U = up_rotation("y")
    z_up = toy_mesh(1, seed=3)
    y_up = z_up.copy()
    y_up.apply_transform(np.block([[U, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))
    pick = slice(0, None, 17)
    Rz, Ry = grid_rotations(1, True, 45, 45, "upper", "z")[pick], grid_rotations(1, True, 45, 45, "upper", "y")[pick]
    np.testing.assert_allclose(Ry, Rz @ U.T, atol=1e-12)
    K = LINEMOD_K.copy()
    K[:2, 2] = 32  # a 64x64 camera on the object
    t = np.array([0.0, 0.0, 0.6])
    for a, b in zip(Rz, Ry):
        renderer.set_mesh(z_up)
        va = renderer.render(K, a, t)
        renderer.set_mesh(y_up)
        vb = renderer.render(K, b, t)
        assert va.mask.sum() > 50
        assert (va.mask == vb.mask).mean() > 0.995
        np.testing.assert_allclose(va.depth, vb.depth, atol=1e-4)


def test_bad_view_ranges_name_the_key():
    from tripose.data.samples import ViewSpec

    with pytest.raises(ValueError, match=r"views.hemisphere must be one of \['upper', 'full'\]"):
        ViewSpec(hemisphere="lower")
    with pytest.raises(ValueError, match=r"data.up_axis must be one of \['z', '-z', 'y', '-y', 'x', '-x'\]"):
        ViewSpec(up_axis="Y")
