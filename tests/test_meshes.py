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


def test_wrong_units_warn(tmp_path):
    with pytest.warns(UserWarning, match="wrong units"):
        MeshObjects(_folder(tmp_path), units=1.0).meshes()  # millimetre values read as metres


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


def test_tiny_training_on_mesh_folder(tmp_path):
    m = run_tiny(["data=meshes", f"data.root={_folder(tmp_path)}", "data.units=0.001", "data.test_per_object=5"], tmp_path)
    assert m["test/n"] == 10 and m["test/obj_part1/n"] == 5
