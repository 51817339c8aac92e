"""Pose pictures (tripose.analysis.overlay) on real trimesh meshes, and tripose-predict's draw=."""
from __future__ import annotations

import os

import cv2
import numpy as np
import pytest
import trimesh

from tripose.analysis.overlay import (
    CAPTION_H,
    GT_COLOUR,
    PRED_COLOUR,
    colours,
    crop_around,
    crop_intrinsics,
    draw_pose,
    gallery,
    pose_gallery,
    save_image,
    silhouette,
)

K = np.array([[572.0, 0, 320], [0, 573.0, 240], [0, 0, 1]])
T = np.array([0.0, 0.0, 0.7])
SHAPE = (480, 640)


def _sphere(r: float = 0.05) -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=4, radius=r)


def _box(side: float = 0.1) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(side, side, side))


def _rot(deg_x: float, deg_y: float) -> np.ndarray:
    return trimesh.transformations.euler_matrix(np.radians(deg_x), np.radians(deg_y), 0)[:3, :3]


def _gray(shape=SHAPE) -> np.ndarray:
    return np.full((*shape, 3), 90, np.uint8)


def test_a_spheres_silhouette_is_its_projected_disc():
    r = 0.05
    m = _sphere(r)
    mask = silhouette(m.vertices, m.faces, K, np.eye(3), T, SHAPE)
    # The cone of rays tangent to a sphere meets the image in a disc of radius f r / sqrt(z^2 - r^2).
    disc = np.pi * K[0, 0] * K[1, 1] * r**2 / (T[2] ** 2 - r**2)
    assert mask.sum() == pytest.approx(disc, rel=0.02)
    ys, xs = np.nonzero(mask)
    assert xs.mean() == pytest.approx(320, abs=0.2) and ys.mean() == pytest.approx(240, abs=0.2)
    # Front and back overlap everywhere, at any rotation: no holes (an even-odd fill leaves them).
    turned = silhouette(m.vertices, m.faces, K, _rot(30, 50), T, SHAPE)
    filled = turned.copy()
    cv2.floodFill(filled.view(np.uint8), None, (0, 0), 1)
    assert filled.all()
    assert turned.sum() == pytest.approx(disc, rel=0.02)


def test_a_boxs_silhouette_is_its_near_face():
    # Seen head on, a cube's silhouette is its near face, projected at z - side / 2: 12 large faces.
    m = _box(0.1)
    mask = silhouette(m.vertices, m.faces, K, np.eye(3), T, SHAPE)
    near = K[0, 0] * K[1, 1] * 0.1**2 / (T[2] - 0.05) ** 2
    assert mask.sum() == pytest.approx(near, rel=0.03)


def test_the_silhouette_moves_with_t():
    # Head on, a cube's silhouette is its near face (the far one stays inside it after a small
    # move): a sideways move shifts it by f dx / z_near pixels exactly.
    m, z_near = _box(0.1), T[2] - 0.05
    dx, dy = 10 * z_near / K[0, 0], -7 * z_near / K[1, 1]  # 10 px right, 7 px up
    a = silhouette(m.vertices, m.faces, K, np.eye(3), T, SHAPE)
    b = silhouette(m.vertices, m.faces, K, np.eye(3), T + [dx, dy, 0], SHAPE)
    assert b.sum() == a.sum() and (np.roll(a, (-7, 10), axis=(0, 1)) == b).all()


def test_faces_behind_the_camera_are_skipped():
    m = _box(0.1)
    assert not silhouette(m.vertices, m.faces, K, np.eye(3), -T, SHAPE).any()
    # A rod from just behind the camera to 0.2 m: each side face has a corner behind, so only
    # the far cap (2 cm square at z = 0.199) projects.
    rod = trimesh.creation.box(extents=(0.02, 0.02, 0.2))
    cap = silhouette(rod.vertices, rod.faces, K, np.eye(3), np.array([0, 0, 0.099]), SHAPE)
    assert cap.sum() == pytest.approx(K[0, 0] * K[1, 1] * 0.02**2 / 0.199**2, rel=0.05)


def test_silhouette_of_a_fine_mesh_at_640x480_is_quick():
    import time

    m = trimesh.creation.icosphere(subdivisions=6, radius=0.1)  # 82k faces
    R = _rot(10, 20)
    silhouette(m.vertices, m.faces, K, R, T, SHAPE)
    t0 = time.perf_counter()
    silhouette(m.vertices, m.faces, K, R, T, SHAPE)
    assert time.perf_counter() - t0 < 0.5  # about 20 ms on an idle core; generous for a busy machine


def _contour_band(mask: np.ndarray, width: int) -> np.ndarray:
    """Pixels within ``width`` of the mask's outline."""
    ring = mask ^ cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return cv2.dilate(ring.astype(np.uint8), np.ones((2 * width + 1, 2 * width + 1), np.uint8)).astype(bool)


def test_draw_pose_draws_the_outline_in_its_colour_and_nothing_else():
    m, R = _box(0.1), _rot(20, 35)
    img = _gray()
    out = draw_pose(img, K, m.vertices, m.faces, R, T, color=(255, 0, 255), axes=False)
    assert out.shape == img.shape and out.dtype == np.uint8 and (img == 90).all()  # a copy
    mask = silhouette(m.vertices, m.faces, K, R, T, SHAPE)
    changed = (out != img).any(axis=2)
    ring = _contour_band(mask, 0)
    assert changed[ring].mean() > 0.95
    assert not changed[~_contour_band(mask, 3)].any()
    assert (out[ring] == (255, 0, 255)).all(axis=1).mean() > 0.5  # anti-aliased lines blend at their edges


def test_draw_pose_draws_the_axes_and_the_label():
    m = _box(0.1)
    img = _gray()
    plain = draw_pose(img, K, m.vertices, m.faces, np.eye(3), T, axes=False)
    out = draw_pose(img, K, m.vertices, m.faces, np.eye(3), T, axis_length=0.05, label="cat")
    # x right (red), y down (green) from the projected origin (320, 240), 0.05 m = 41 px long.
    assert tuple(out[240, 340]) == (255, 0, 0) and tuple(out[260, 320]) == (0, 255, 0)
    assert tuple(out[240, 370]) == (90, 90, 90)  # the axis ends at 41 px
    # The label sits just above the outline's top-left corner (the near face: 88 px from 276, 196).
    x0, y0 = int(320 - 44), int(240 - 44)
    above = (out[y0 - 20: y0 - 2, x0: x0 + 40] != plain[y0 - 20: y0 - 2, x0: x0 + 40]).any(axis=2)
    assert above.sum() > 20


def test_nothing_is_drawn_for_an_object_out_of_sight():
    m = _sphere()
    img = _gray()
    for t in (-T, np.array([5.0, 0, 0.7]), np.array([0, -0.45, 0.7])):  # behind; right of, above the image
        out = draw_pose(img, K, m.vertices, m.faces, np.eye(3), t, label="gone")
        assert out is not img and (out == img).all()


def test_an_outline_cut_by_the_border_draws_no_line_along_it():
    m = _sphere()
    img = _gray()
    # The disc (radius 41 px) centred on the left border: its right half is in, its arc drawn ...
    out = draw_pose(img, K, m.vertices, m.faces, np.eye(3), np.array([-0.39, 0, 0.7]), axes=False)
    assert (out[200:280, 35:45] != img[200:280, 35:45]).any()
    assert (out[210:270, :3] == img[210:270, :3]).all()  # ... but no line down the border between


def test_crop_around_pads_with_black_and_resizes():
    img = np.random.default_rng(0).integers(0, 255, (*SHAPE, 3), dtype=np.uint8)
    # margin 0.3 of a 50 px box on each side: an 80 px square centred on the box.
    assert (crop_around(img, [100, 100, 50, 50], size=80) == img[85:165, 85:165]).all()
    corner = crop_around(img, [0, 0, 20, 40], margin=0.5, size=80)  # an 80 px square from (-30, -20)
    assert corner.shape == (80, 80, 3)
    assert (corner[:20] == 0).all() and (corner[:, :30] == 0).all() and (corner[20:, 30:] == img[:60, :50]).all()
    assert crop_around(img, [300, 200, 100, 60], size=160).shape == (160, 160, 3)
    with pytest.raises(ValueError, match="positive width"):
        crop_around(img, [0, 0, 0, 10])


@pytest.mark.parametrize("size", [160, 60])
def test_crop_intrinsics_draw_where_crop_around_puts_the_image(size):
    m, R = _sphere(), _rot(0, 0)
    box = [250, 170, 140, 140]
    full = silhouette(m.vertices, m.faces, K, R, T, SHAPE).astype(np.uint8) * 255
    cropped = crop_around(np.repeat(full[..., None], 3, axis=2), box, size=size)[..., 0] > 127
    drawn = silhouette(m.vertices, m.faces, crop_intrinsics(K, box, size=size), R, T, (size, size))
    assert np.count_nonzero(cropped ^ drawn) <= 0.03 * drawn.sum()


def test_gallery_lays_out_tiles_with_their_captions():
    tiles = [(np.full((50, 40, 3), 10 * i, np.uint8), f"tile {i}\nline two" if i % 2 else f"tile {i}") for i in range(5)]
    g = gallery(tiles, columns=3)
    assert g.shape == (2 * (50 + CAPTION_H), 3 * 40, 3) and g.dtype == np.uint8
    assert (g[50 + CAPTION_H: 100 + CAPTION_H, 40:80] == 40).all()  # tile 4: second row, second column
    strip = g[50: 50 + CAPTION_H, :40]
    assert (strip > 128).any() and (strip == 32).mean() > 0.5  # light text on the dark strip
    assert (g[50 + CAPTION_H:, 80:] == 0).all()  # the empty cell
    assert gallery(tiles[:2], columns=3).shape == (50 + CAPTION_H, 2 * 40, 3)
    with pytest.raises(ValueError, match="tile 1"):
        gallery([tiles[0], (np.zeros((20, 40, 3), np.uint8), "small")], columns=2)
    with pytest.raises(ValueError, match="at most 2"):
        gallery([(tiles[0][0], "a\nb\nc")], columns=1)


def test_save_image_writes_rgb_atomically_and_refuses_other_formats(tmp_path):
    red = np.zeros((12, 16, 3), np.uint8)
    red[..., 0] = 255
    path = save_image(red, tmp_path / "new" / "red.png")
    back = cv2.imread(str(path))
    assert (cv2.cvtColor(back, cv2.COLOR_BGR2RGB) == red).all() and tuple(back[0, 0]) == (0, 0, 255)
    assert save_image(red, tmp_path / "red.JPG").is_file()
    assert sorted(os.listdir(tmp_path / "new")) == ["red.png"]  # no temporary file left behind
    for bad in ("red.bmp", "notes.txt", "noext"):
        with pytest.raises(ValueError, match=f"{tmp_path / bad}.*png"):
            save_image(red, tmp_path / bad)
    with pytest.raises(ValueError, match="uint8"):
        save_image(red.astype(np.float32), tmp_path / "f.png")
    assert sorted(os.listdir(tmp_path)) == ["new", "red.JPG"]


def test_pose_gallery_writes_a_tile_per_entry(tmp_path):
    rgb = _gray()
    entries = []
    for i, m in enumerate([_box(0.1), _sphere(), _box(0.08)]):
        R = _rot(10 * i, 25)
        entries.append({"rgb": rgb, "K": K, "vertices": m.vertices, "faces": m.faces, "box": [260, 180, 120, 120],
                        "R_gt": R, "t_gt": T, "R_pred": _rot(10 * i + 15, 25), "t_pred": T + [0.01, 0, 0],
                        "caption": f"obj {i}\nerr {15} deg"})
    path = pose_gallery(entries, tmp_path / "g.png", title="gt green, prediction magenta", columns=2)
    g = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    assert g.shape == (28 + 2 * (160 + CAPTION_H), 2 * 160, 3)
    tile = g[28: 28 + 160, :160]
    assert (tile == GT_COLOUR).all(axis=2).sum() > 50 and (tile == PRED_COLOUR).all(axis=2).sum() > 50
    with pytest.raises(ValueError, match="lacks R_pred"):
        pose_gallery([{k: v for k, v in entries[0].items() if k != "R_pred"}], tmp_path / "h.png")


def test_colours_are_distinct_and_not_the_axes():
    c = colours(12)
    assert len(set(c)) == 12 and not {(255, 0, 0), (0, 255, 0), (0, 0, 255)} & set(c)


# --- tripose-predict draw= ---------------------------------------------------------------------
def _predict_args(tmp_path, draw: str) -> list[str]:
    return [f"run_dir={tmp_path / 'no_run'}", f"image={tmp_path / 'rgb.png'}", "K=[572,573,320,240]",
            "bbox=[[276,196,88,88],[100,100,60,60]]", f"draw={draw}"]


def test_predict_refuses_a_draw_file_type_before_anything_loads(tmp_path):
    from tripose.predict import main

    # Neither the run nor the image exists: the draw key is checked first.
    with pytest.raises(SystemExit, match=r"^tripose.predict: draw=.*out\.bmp: .*\.png"):
        main(_predict_args(tmp_path, str(tmp_path / "out.bmp")))


class _Answer:
    def __init__(self, d: dict) -> None:
        self.d = d

    def to_dict(self) -> dict:
        return self.d


def _fake_predictor(monkeypatch, meshes):
    """``Predictor.from_run`` replaced by one holding ``meshes`` whose answers are two fixed poses."""
    import tripose.predictor

    class Fake:
        def __init__(self):
            self.meshes, self.refined = meshes, False

        def predict(self, rgb, K, bbox=None, center=None, depth=None):
            assert self.meshes is not None, "predicted although draw= cannot be honoured"
            common = {"quaternion": [1, 0, 0, 0], "distance": 0.1, "alternatives": []}
            first = {"obj": 0, "name": "cube", "R": _rot(20, 35).tolist(), "t": T.tolist(), **common}
            second = {"obj": 1, "name": "ball", "R": np.eye(3).tolist(), "t": [-0.25, -0.15, 0.7], **common}
            return [_Answer({**first, "refined": True} if self.refined else first), _Answer(second)]

    fake = Fake()
    monkeypatch.setattr(tripose.predictor.Predictor, "from_run", classmethod(lambda cls, *a, **k: fake))
    return fake


def test_predict_draws_each_detection(monkeypatch, tmp_path, capsys):
    from tripose.predict import main

    rgb = _gray()
    cv2.imwrite(str(tmp_path / "rgb.png"), rgb)
    fake = _fake_predictor(monkeypatch, [_box(0.1), _sphere()])
    res = main(_predict_args(tmp_path, str(tmp_path / "out" / "drawn.png")))
    assert [r["name"] for r in res] == ["cube", "ball"]
    assert f"drew 2 detection(s) on {tmp_path / 'out' / 'drawn.png'}" in capsys.readouterr().err
    drawn = cv2.cvtColor(cv2.imread(str(tmp_path / "out" / "drawn.png")), cv2.COLOR_BGR2RGB)
    first, second = colours(2)
    assert drawn.shape == rgb.shape and (drawn == first).all(axis=2).sum() > 100 and (drawn == second).all(axis=2).sum() > 100
    fake.refined = True  # " refined" lengthens the first label
    main(_predict_args(tmp_path, str(tmp_path / "refined.png")))
    assert (cv2.imread(str(tmp_path / "refined.png")) != cv2.imread(str(tmp_path / "out" / "drawn.png"))).any()


def test_predict_refuses_draw_without_meshes_before_predicting(monkeypatch, tmp_path):
    from tripose.predict import main

    cv2.imwrite(str(tmp_path / "rgb.png"), _gray())
    _fake_predictor(monkeypatch, None)
    with pytest.raises(SystemExit, match=r"^tripose.predict: draw=.*: this run's meshes are not available"):
        main(_predict_args(tmp_path, str(tmp_path / "drawn.png")))
    assert not (tmp_path / "drawn.png").exists()


@pytest.mark.slow
def test_predict_draws_a_real_runs_prediction(tmp_path, monkeypatch, capsys):
    """End to end: a tiny trained toy run, a rendered frame of one of its objects, draw=."""
    from tests.test_evaluate import TINY_TOY, train_cli
    from tripose.data.toy import ToyObjects
    from tripose.geometry.camera import LINEMOD_K
    from tripose.predict import main
    from tripose.predictor import Predictor
    from tripose.render.renderer import Renderer

    run = train_cli(tmp_path / "run", tmp_path / "cache", TINY_TOY)
    meshes = ToyObjects(2, seed=0).meshes()  # the toy run's objects, metres, the frame its poses use
    load = Predictor.from_run.__func__

    def from_run(cls, *a, **k):  # a Predictor that does not carry its meshes yet gets the toy run's
        p = load(cls, *a, **k)
        if getattr(p, "meshes", None) is None:
            p.meshes = meshes
        return p

    monkeypatch.setattr(Predictor, "from_run", classmethod(from_run))
    with Renderer(640, 480) as r:
        r.set_mesh(meshes[0])
        view = r.render(LINEMOD_K, _rot(20, 35), np.array([0.03, -0.02, 0.6]))
    ys, xs = np.nonzero(view.mask)
    bbox = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
    cv2.imwrite(str(tmp_path / "rgb.png"), cv2.cvtColor(view.rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp_path / "depth.png"), np.round(view.depth * 1000).astype(np.uint16))  # an RGB-D run
    Kf = LINEMOD_K
    res = main([f"run_dir={run}", f"image={tmp_path / 'rgb.png'}", f"depth={tmp_path / 'depth.png'}",
                f"K=[{Kf[0, 0]},{Kf[1, 1]},{Kf[0, 2]},{Kf[1, 2]}]", f"bbox={bbox}", f"draw={tmp_path / 'drawn.png'}"])
    assert "drew 1 detection(s)" in capsys.readouterr().err
    drawn = cv2.cvtColor(cv2.imread(str(tmp_path / "drawn.png")), cv2.COLOR_BGR2RGB)
    assert (drawn != view.rgb).any(axis=2).sum() > 50
    # What was drawn is the answer's pose, whatever its accuracy after seconds of training.
    mesh, (r,) = meshes[res[0]["obj"]], res
    expected = draw_pose(view.rgb, Kf, mesh.vertices, mesh.faces, np.array(r["R"]), np.array(r["t"]), colours(1)[0],
                         label=r["name"])
    assert np.count_nonzero((drawn != expected).any(axis=2)) < 20  # the JSON's pose is rounded to 1e-6
