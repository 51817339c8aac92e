"""tripose.data.image_folder: the layouts of a folder of images, their cameras and depth, and the
errors of a folder that cannot be read."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from tripose.data.image_folder import ImageFolder

K = [[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]


def _image(path, value=100, shape=(48, 64)):
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.zeros((*shape, 3), np.uint8)
    img[..., 0], img[..., 1], img[..., 2] = value, value // 2, 255 - value  # not grey
    cv2.imwrite(str(path), img)


def _scene(folder, images=(0, 3), depth_scale=0.1, depth=True):
    cams = {}
    for i in images:
        _image(folder / "rgb" / f"{i:06d}.png", 10 * i)
        if depth:
            (folder / "depth").mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(folder / "depth" / f"{i:06d}.png"), np.full((48, 64), 5000 + i, np.uint16))
        cams[str(i)] = {"cam_K": [600.0 + i, 0, 320, 0, 600.0, 240, 0, 0, 1], "depth_scale": depth_scale}
    (folder / "scene_camera.json").write_text(json.dumps(cams))


def test_a_bop_split_gives_each_scenes_images_cameras_and_depth(tmp_path):
    _scene(tmp_path / "test" / "000002", images=(0, 3))
    _scene(tmp_path / "test" / "000005", images=(1,), depth=False)
    f = ImageFolder(tmp_path / "test")
    assert f.layout == "bop split" and len(f) == 3
    assert [(x.scene_id, x.image_id) for x in f.frames] == [(2, 0), (2, 3), (5, 1)]
    fr = f.frame(2, 3)
    assert fr.K[0, 0] == 603.0 and fr.depth is not None and f.frame(5, 1).depth is None
    rgb, depth = f.read(fr, lambda m: None)
    assert rgb.shape == (48, 64, 3) and rgb[0, 0].tolist() == [225, 15, 30]  # RGB order
    assert depth.dtype == np.float32 and depth[0, 0] == pytest.approx(5003 * 0.1 * 0.001)  # 0.1 mm units
    assert f.frame(2, 4) is None and f.frame(9, 0) is None
    # K= and depth_scale= replace the scene's; use_depth=False reads colour only.
    g = ImageFolder(tmp_path / "test", K=np.array(K), depth_scale=0.001, use_depth=False)
    assert g.frame(2, 3).K[0, 0] == 600.0 and g.frame(2, 3).depth is None


def test_one_bop_scene_folder_and_a_plain_folder(tmp_path):
    _scene(tmp_path / "000007")
    f = ImageFolder(tmp_path / "000007")
    assert f.layout == "bop scene" and [(x.scene_id, x.image_id) for x in f.frames] == [(7, 0), (7, 3)]
    plain = tmp_path / "photos"
    _image(plain / "frame_42.png")
    _image(plain / "shot.jpg")  # no number: numbered by its position
    (tmp_path / "d").mkdir()
    cv2.imwrite(str(tmp_path / "d" / "frame_42.png"), np.full((48, 64), 800, np.uint16))
    with pytest.raises(ValueError, match=r"holds plain image files: give their intrinsics, K="):
        ImageFolder(plain)
    p = ImageFolder(plain, K=np.array(K), depth_dir=tmp_path / "d")
    assert p.layout == "images" and [(x.scene_id, x.image_id) for x in p.frames] == [(None, 42), (None, 1)]
    # A plain folder's images are found by image id whatever the detections' scene.
    assert p.frame(3, 42).rgb.name == "frame_42.png"
    _, depth = p.read(p.frame(0, 42), lambda m: None)
    assert depth[0, 0] == pytest.approx(0.8)  # millimetres by default
    assert p.frame(0, 1).depth is None


def test_folders_that_cannot_be_read_say_why(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such folder"):
        ImageFolder(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no images found"):
        ImageFolder(tmp_path / "empty", K=np.array(K))
    _scene(tmp_path / "s" / "000001", images=(0,))
    (tmp_path / "s" / "000001" / "scene_camera.json").write_text(json.dumps({"5": {"cam_K": K}}))
    with pytest.raises(ValueError, match=r"scene_camera.json: no cam_K for image 0"):
        ImageFolder(tmp_path / "s")
    (tmp_path / "s" / "000001" / "scene_camera.json").write_text("{broken")
    with pytest.raises(ValueError, match="cannot be read as JSON"):
        ImageFolder(tmp_path / "s")
    dup = tmp_path / "dup"
    _image(dup / "a_1.png")
    _image(dup / "b_01.jpg")
    with pytest.raises(ValueError, match="have the same image id 1"):
        ImageFolder(dup, K=np.array(K))
    with pytest.raises(FileNotFoundError, match="depth=.*no such folder"):
        ImageFolder(dup, K=np.array(K), depth_dir=tmp_path / "nodepth")
    # A depth image of another size than its colour image.
    _scene(tmp_path / "t" / "000001", images=(0,))
    cv2.imwrite(str(tmp_path / "t" / "000001" / "depth" / "000000.png"), np.ones((10, 10), np.uint16))
    f = ImageFolder(tmp_path / "t")
    with pytest.raises(ValueError, match=r"depth image .* is 10x10, colour .* is 64x48"):
        f.read(f.frames[0], lambda m: None)
