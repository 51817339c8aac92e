"""Predictor round trips on rendered images of a real trained run, its CLI, and its bad inputs."""
from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch

from tests.conftest import ROOT
from tests.test_evaluate import TINY_TOY, train_cli
from tripose import Predictor
from tripose.geometry.camera import LINEMOD_K
from tripose.geometry.quaternion import (
    matrix_to_quaternion,
    quaternion_angle_np,
    quaternion_to_matrix,
)
from tripose.refine.colour import ColourImage
from tripose.render.renderer import Renderer


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("predictor")
    # In-plane templates 45 degrees apart, not 15: these tests are about the Predictor's geometry
    # (crop, off-axis correction, translation), and a network trained for seconds told a
    # template's render from its 15-degree in-plane neighbours only some of the time (the test
    # passed or failed with the batch seeds). 150 steps rather than TINY_TOY's 3; these settings
    # pass with seeds 0 to 3.
    trained = [*TINY_TOY, "views.inplane_step=45", "data.steps_per_epoch=50", "trainer.max_epochs=3"]
    rgbd = train_cli(base / "rgbd", base / "cache", trained)
    rgb = train_cli(base / "rgb", base / "cache", [*trained, "patch.channels=[rgb]"])
    return rgbd, rgb, base / "cache"


def _scene(p: Predictor, template: int, offset=(0.06, -0.04)):
    """A 640x480 image of the object of a template, at that template's rotation, off the optical axis."""
    from tripose.data.toy import ToyObjects

    obj = int(p.db.obj[template])
    R_on_axis = quaternion_to_matrix(p.db.q[template].double().numpy())
    X = np.array([offset[0], offset[1], 0.6])
    from tripose.geometry.camera import ray_to_axis_rotation

    R = ray_to_axis_rotation(X).T @ R_on_axis  # seen off-axis as the template sees it on-axis
    with Renderer(640, 480) as r:
        r.set_mesh(ToyObjects(2, seed=0).meshes()[obj])
        view = r.render(LINEMOD_K, R, X)
    ys, xs = np.nonzero(view.mask)
    bbox = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
    return view, bbox, obj, R, X


def _rolled_view(p: Predictor, template: int, degrees: float):
    """A 640x480 image of a template's object at its pose rolled in-plane by ``degrees``, off-axis."""
    from tripose.data.toy import ToyObjects
    from tripose.geometry.camera import ray_to_axis_rotation
    from tripose.geometry.quaternion import rotate_pose

    q = rotate_pose(p.db.q[template: template + 1].double(), torch.tensor([np.radians(degrees)], dtype=torch.float64))[0]
    X = np.array([0.05, -0.03, 0.6])
    R = ray_to_axis_rotation(X).T @ quaternion_to_matrix(q.numpy())
    with Renderer(640, 480) as r:
        r.set_mesh(ToyObjects(2, seed=0).meshes()[int(p.db.obj[template])])
        view = r.render(LINEMOD_K, R, X)
    ys, xs = np.nonzero(view.mask)
    bbox = [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1), int(ys.max() - ys.min() + 1)]
    return view, bbox, R, X


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.06, -0.04), (-0.12, 0.09)])
def test_box_translation_from_the_right_template_recovers_the_centre(runs, offset):
    """The box-only translation as a pure function, given the right template (a stub match, no
    network): an object rendered at a template's pose, on or off the optical axis, is put back
    at its true centre from its silhouette's box alone."""
    from tripose.data.crop import cut_box
    from tripose.geometry.camera import translation_from_template

    _, rgb, cache = runs
    p = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"])
    for template in (3, len(p.db) - 5):
        view, bbox, _, _, X = _scene(p, template, offset)
        cut = cut_box(view, bbox, 0.6, p.cube, p.size, p.box_scale)
        got = translation_from_template(cut.Rc, cut.focal, p.db.centre[template].double().numpy(), float(p.db.focal[template]))
        # Measured: 0.4-1.1% of the distance, and a direction 0.06 degrees off on the axis, up to
        # 0.6 degrees 14 degrees off it (the silhouette's box is not quite the on-axis template's
        # box there: perspective). Integer boxes of a ~50 px silhouette account for the rest.
        # Leaving out the virtual rotation Rc would put it the off-axis angle (14 degrees) off.
        assert np.linalg.norm(got - X) < 0.02 * np.linalg.norm(X), (got, X)
        off_ray = np.linalg.norm(np.cross(got / np.linalg.norm(got), X / np.linalg.norm(X)))
        assert off_ray < (0.004 if offset == (0.0, 0.0) else 0.02), (got, X)


@pytest.mark.parametrize("with_depth", [True, False])
def test_round_trip_recovers_object_rotation_and_translation(runs, with_depth):
    rgbd, rgb, cache = runs
    p = Predictor.from_run(rgbd if with_depth else rgb, overrides=[f"paths.cache_dir={cache}"])
    for template in (3, len(p.db) - 5):
        view, bbox, obj, R, X = _scene(p, template)
        out = p.predict(view.rgb, LINEMOD_K, bbox=bbox, depth=view.depth if with_depth else None)
        assert out.obj == obj and out.name == f"toy{obj}"
        err = np.degrees(quaternion_angle_np(np.array(out.quaternion), matrix_to_quaternion(R)))
        assert err < 10.0, err  # the template spacing at db_level 0 is far coarser
        assert np.allclose(np.array(out.R), quaternion_to_matrix(np.array(out.quaternion)), atol=1e-6)
        # Depth: the surface plus the template's offset; box only: the template's metric extent.
        assert np.linalg.norm(np.array(out.t) - X) < (0.01 if with_depth else 0.05), (out.t, X)
        assert out.distance >= 0 and len(out.alternatives) >= 1


def test_several_detections_at_once(runs):
    rgbd, _, cache = runs
    p = Predictor.from_run(rgbd, overrides=[f"paths.cache_dir={cache}"])
    view, bbox, obj, _, _ = _scene(p, 3)
    outs = p.predict(view.rgb, LINEMOD_K, bbox=[bbox, bbox], depth=view.depth)
    assert isinstance(outs, list) and len(outs) == 2 and outs[0].to_dict() == outs[1].to_dict()


def test_box_crops_match_a_frames_detections_in_one_batch(runs):
    """A colour run (box crops): a list of boxes gives, in one batch, what each box gives alone."""
    _, rgb, cache = runs
    p = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"])
    assert p.crop == "box"
    view, bbox, _, _, _ = _scene(p, 3)
    other = [bbox[0] + 3, bbox[1] - 2, bbox[2] - 4, bbox[3] + 2]
    outs = p.predict(view.rgb, LINEMOD_K, bbox=[bbox, other])
    for box, out in zip((bbox, other), outs):
        one = p.predict(view.rgb, LINEMOD_K, bbox=box)
        assert one.obj == out.obj and np.allclose(one.quaternion, out.quaternion, atol=1e-5)
        assert np.allclose(one.t, out.t, atol=1e-6) and abs(one.distance - out.distance) < 1e-4


def test_a_box_past_the_border_is_clipped_to_the_image(runs):
    """BOP's amodal boxes and detectors run past the image border: the part inside is the box."""
    rgbd, rgb, cache = runs
    q = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"])
    view, bbox, _, _, _ = _scene(q, 3)
    x, y, w, h = bbox
    past = [x, -20.0, w, y + h + 20.0]  # the top edge 20 px above the image, the rest as ``bbox``
    inside = [x, 0.0, w, y + h]
    a, b = q.predict(view.rgb, LINEMOD_K, bbox=past), q.predict(view.rgb, LINEMOD_K, bbox=inside)
    assert a.obj == b.obj and np.allclose(a.quaternion, b.quaternion) and np.allclose(a.t, b.t)
    assert Predictor._clip_box([-5, 465, 20, 20], 640, 480) == [0.0, 465.0, 15.0, 15.0]  # 56% inside


def test_an_ensemble_predictor_runs_every_network(runs):
    from tripose.run.folders import RunDirError

    rgbd, rgb, cache = runs
    one = Predictor.from_run(rgbd, overrides=[f"paths.cache_dir={cache}"])
    # The run twice over: descriptors twice as long, every distance doubled, the same answers.
    two = Predictor.from_run(rgbd, overrides=[f"paths.cache_dir={cache}"], ensemble=[rgbd])
    view, bbox, _, _, _ = _scene(one, 3)
    a, b = (p.predict(view.rgb, LINEMOD_K, bbox=bbox, depth=view.depth) for p in (one, two))
    assert a.obj == b.obj and b.distance == pytest.approx(2 * a.distance, rel=1e-4)
    np.testing.assert_allclose(a.R, b.R, atol=1e-6)
    np.testing.assert_allclose(a.t, b.t, atol=1e-6)
    with pytest.raises(RunDirError, match=r"ensemble member .*patch\.channels"):
        Predictor.from_run(rgbd, overrides=[f"paths.cache_dir={cache}"], ensemble=[rgb])


def test_the_predictor_matches_as_the_runs_test_did(runs):
    """from_run takes the run's retrieval group (here overridden as a run would be trained): k,
    refine, and the box-shape gate, which keeps every candidate within the tolerance of the
    detection box's shape, even against the nearest template's own patch."""
    from tripose.retrieval.aspect import box_log_aspect

    rgbd, rgb, cache = runs
    plain = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"])
    assert (plain.k, plain.refine, plain.aspect_tol) == (5, False, None)
    p = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}", "retrieval.k=7", "retrieval.refine=true",
                                           "retrieval.aspect_tol=0.1"])
    assert (p.k, p.refine, p.aspect_tol) == (7, True, 0.1)
    shapes = p.db_aspect
    wide = int(shapes.argmax())  # the widest template, shown as its own patch in the tallest one's box
    assert float(shapes.max() - shapes.min()) > 0.3
    x = p.fmt(p.db.rgb[wide: wide + 1].float() / 255, p.db.depth[wide: wide + 1].float())
    assert int(plain.match_inputs(x).neighbours[0, 0]) == wide
    tall = [[0.0, 0.0, float(torch.exp(shapes.min())) * 20, 20.0]]
    m = p.match_inputs(x, boxes=tall)
    got = m.neighbours[0][m.neighbours[0] >= 0]  # fewer than k templates have that shape: empty slots
    assert len(got) >= 1 and (shapes[got] - box_log_aspect(tall)).abs().max() <= 0.1
    assert int(m.neighbours[0, 0]) != wide
    # A box of the template's own shape leaves it the answer.
    own = [[0.0, 0.0, float(torch.exp(shapes[wide])) * 20, 20.0]]
    assert int(p.match_inputs(x, boxes=own).neighbours[0, 0]) == wide


def test_inplane_variants_recover_a_roll_between_templates(runs):
    """The object at a template's pose rolled by -15 deg (templates here are 45 deg apart
    in-plane): matched with +-15 deg variants, the rolled crop is the template itself, so the
    answer is that pose rolled back, translation included; without them it is 15 deg off (and its
    distance, from the wrong template's box scale, a few cm)."""
    _, rgb, cache = runs
    plain = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"])
    tta = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}", "retrieval.inplane_tta=[-15,15]",
                                             "retrieval.aspect_tol=0.3"])
    assert tta.inplane_tta == (-15.0, 15.0) and len(tta.db_aspect_rolled) == 2
    errors = {}
    for t in (3, 10):
        view, bbox, R, X = _rolled_view(plain, t, -15.0)
        for name, p in (("plain", plain), ("tta", tta)):
            out = p.predict(view.rgb, LINEMOD_K, bbox=bbox)
            assert out.obj == int(plain.db.obj[t])
            err = np.degrees(quaternion_angle_np(matrix_to_quaternion(np.asarray(out.R)), matrix_to_quaternion(R)))
            errors.setdefault(name, []).append(err)
            if name == "tta":  # the right pose gives the right box-to-distance scale too
                assert np.linalg.norm(np.asarray(out.t) - X) < 0.03, (out.t, X)
    assert max(errors["tta"]) < 6 and min(errors["plain"]) > 9, errors


def test_the_gradient_verification_recovers_a_roll_between_templates(runs):
    """The object at a template's pose rolled by -10 deg (templates 45 deg apart in-plane):
    verified with the template rolls +-5/+-10 deg, the answer is that template rolled back to
    within 6 deg (at these 32 px patches a 5-degree roll step is near what the edges resolve),
    where the plain match is 10 deg off; the alternatives are plain templates of the candidates."""
    _, rgb, cache = runs
    plain = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"])
    p = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}", "retrieval.verify=edges", "retrieval.verify_k=20"])
    assert p.verify == "edges" and p.verify_k == 20 and len(p.edges) == len(p.db)
    errors = {}
    for t in (3, 10):
        view, bbox, R, X = _rolled_view(p, t, -10.0)
        for name, pr in (("plain", plain), ("verify", p)):
            out = pr.predict(view.rgb, LINEMOD_K, bbox=bbox)
            assert out.obj == int(p.db.obj[t])
            err = np.degrees(quaternion_angle_np(matrix_to_quaternion(np.asarray(out.R)), matrix_to_quaternion(R)))
            errors.setdefault(name, []).append(err)
            # 32 px boxes quantise the distance: the plain match is 3.1-3.3 cm off here too.
            assert np.linalg.norm(np.asarray(out.t) - X) < 0.04, (name, out.t, X)
        assert len(out.alternatives) == p.k - 1
    assert max(errors["verify"]) < 6 and min(errors["plain"]) > 9, errors
    with pytest.raises(ValueError, match=r"needs box crops \(data.crop=box\), not centre"):
        Predictor.from_run(runs[0], overrides=[f"paths.cache_dir={cache}", "retrieval.verify=edges"])


def test_bad_inputs_name_the_problem(runs):
    rgbd, rgb, cache = runs
    p = Predictor.from_run(rgbd, overrides=[f"paths.cache_dir={cache}"])
    view, bbox, _, _, _ = _scene(p, 3)
    with pytest.raises(ValueError, match="no pixel inside the 640x480 image"):
        p.predict(view.rgb, LINEMOD_K, bbox=[650, 400, 80, 90], depth=view.depth)
    with pytest.raises(ValueError, match="positive width"):
        p.predict(view.rgb, LINEMOD_K, bbox=[10, 10, 0, 20], depth=view.depth)
    with pytest.raises(ValueError, match="positive width"):
        p.predict(view.rgb, LINEMOD_K, bbox=[10, 10, float("nan"), 20], depth=view.depth)
    with pytest.raises(ValueError, match="principal point"):
        p.predict(view.rgb[:200, :300], LINEMOD_K, bbox=[10, 10, 20, 20], depth=view.depth[:200, :300])
    with pytest.raises(ValueError, match="need a depth image"):
        p.predict(view.rgb, LINEMOD_K, bbox=bbox)
    with pytest.raises(ValueError, match="depth is"):
        p.predict(view.rgb, LINEMOD_K, bbox=bbox, depth=view.depth[:100])
    with pytest.raises(ValueError, match="bbox=.*or a center"):
        p.predict(view.rgb, LINEMOD_K, depth=view.depth)
    q = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"])
    assert q.crop == "box"  # colour only: data.crop=auto cuts on the box
    with pytest.raises(ValueError, match=r"box crops \(data.crop=box\): give bbox"):
        q.predict(view.rgb, LINEMOD_K, center=[320, 240])
    c = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}", "data.crop=centre"])
    with pytest.raises(ValueError, match="cannot estimate the distance"):
        c.predict(view.rgb, LINEMOD_K, center=[320, 240])


def _cli_frame(runs, tmp_path):
    """A rendered RGB-D frame written as PNGs, and the ``tripose.predict`` command line for it
    (without its boxes); also the Predictor, the scene's box and its object."""
    rgbd, _, cache = runs
    p = Predictor.from_run(rgbd, overrides=[f"paths.cache_dir={cache}"])
    view, bbox, obj, _, _ = _scene(p, 3)
    cv2.imwrite(str(tmp_path / "rgb.png"), cv2.cvtColor(view.rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp_path / "depth.png"), np.round(view.depth * 1000).astype(np.uint16))
    K = LINEMOD_K
    cmd = [sys.executable, "-m", "tripose.predict", f"run_dir={rgbd}", f"image={tmp_path / 'rgb.png'}",
           f"depth={tmp_path / 'depth.png'}", f"K=[{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}]"]
    return p, view, bbox, obj, cmd


def test_cli_prints_json(runs, tmp_path):
    _, _, bbox, obj, cmd = _cli_frame(runs, tmp_path)
    cmd = [*cmd, f"bbox={bbox}"]
    # The run's cache lives elsewhere: point the composed config at it through the environment-free
    # route, a run-dir override file is not needed since templates are re-rendered if missing.
    out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout)
    assert res["obj"] == obj and len(res["quaternion"]) == 4 and len(res["t"]) == 3
    bad = subprocess.run([*cmd[:-1], "bbox=[650,470,50,50]"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "no pixel inside" in bad.stderr and "Traceback" not in bad.stderr


def test_cli_takes_an_images_boxes_from_a_detections_file(runs, tmp_path):
    p, view, bbox, _, cmd = _cli_frame(runs, tmp_path)
    dets = [{"scene_id": 1, "image_id": 7, "category_id": 3, "bbox": list(bbox), "score": 0.75},
            {"scene_id": 1, "image_id": 8, "category_id": 2, "bbox": [1, 1, 5, 5], "score": 0.5},
            {"scene_id": 2, "image_id": 8, "category_id": 2, "bbox": [1, 1, 5, 5], "score": 0.5}]
    (tmp_path / "dets.json").write_text(json.dumps(dets))
    cmd = [*cmd, f"detections={tmp_path / 'dets.json'}"]
    out = subprocess.run([*cmd, "image_id=7"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout)
    assert len(res) == 1 and res[0]["detector"] == {"score": 0.75, "category_id": 3}
    one = p.predict(view.rgb, LINEMOD_K, bbox=bbox, depth=view.depth)
    # The PNG holds whole millimetres of depth: the surface, and so t, moves by up to about 1 mm.
    assert res[0]["obj"] == one.obj and np.allclose(res[0]["t"], one.t, atol=2e-3)
    cases = ((["image_id=8"], "image_id=8 is in scenes \\[1, 2\\]"), (["image_id=9"], "has no detection of image 9"),
             ([], "needs image_id"), (["image_id=7", f"bbox={bbox}"], "not both"))
    for extra, message in cases:
        bad = subprocess.run([*cmd, *extra], cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert bad.returncode != 0 and re.search(message, bad.stderr) and "Traceback" not in bad.stderr, bad.stderr


# --- silent wrong answers made loud: units, images, boxes, unused depth, K's forms --------------
def _colour_cli(runs, tmp_path, image=None):
    """The colour run's scene written as an 8-bit RGB PNG (or ``image``, BGR or BGRA as cv2 writes
    it), and ``tripose.predict.main`` arguments for it with ``bbox``; also the Predictor, the scene."""
    _, rgb, cache = runs
    p = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"])
    view, bbox, _, _, _ = _scene(p, 3)
    cv2.imwrite(str(tmp_path / "rgb.png"), cv2.cvtColor(view.rgb, cv2.COLOR_RGB2BGR) if image is None else image)
    K = LINEMOD_K
    args = [f"run_dir={rgb}", f"image={tmp_path / 'rgb.png'}", f"K=[{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}]", f"bbox={bbox}"]
    return p, view, bbox, args


def test_depth_far_outside_the_training_distances_names_its_unit(runs, tmp_path, capsys):
    """Depth in millimetres read as metres put the object 553 m away and was accepted: now the
    median depth in the box (or around the centre pixel) is refused when it lies 5x outside the
    run's training distances (templates at 0.6 m, views jittered by 10%), with the unit that
    brings it back; too near is refused as consistently, from the cube's near half."""
    from tripose.predict import main

    rgbd, rgb, cache = runs
    p = Predictor.from_run(rgbd, overrides=[f"paths.cache_dir={cache}"])
    assert p.distances == pytest.approx((0.54, 0.66), abs=1e-3)
    view, bbox, _, _, _ = _scene(p, 3)
    span = r"far outside the run's training distances \(0\.54-0\.66 m\): "
    box = re.escape(str(bbox))
    with pytest.raises(ValueError, match=rf"^depth median 5\d\d m in bbox {box}: {span}is the depth in millimetres\? "
                                         r"give depth_scale=0\.001 \(CLI\) or depth in metres \(API\)$"):
        p.predict(view.rgb, LINEMOD_K, bbox=bbox, depth=view.depth * 1000)
    u, v = bbox[0] + bbox[2] // 2, bbox[1] + bbox[3] // 2
    with pytest.raises(ValueError, match=rf"^depth median 5\d\d m around center \({u}, {v}\): {span}is the depth in millimetres"):
        p.predict(view.rgb, LINEMOD_K, center=[u, v], depth=view.depth * 1000)
    with pytest.raises(ValueError, match=rf"depth median 5\.\d\de\+03 m in bbox {box}: {span}is the depth in tenths of a "
                                         r"millimetre\? give depth_scale=0\.0001"):
        p.predict(view.rgb, LINEMOD_K, bbox=bbox, depth=view.depth * 10000)
    with pytest.raises(ValueError, match=rf"depth median 0\.0005\d+ m in bbox {box}: {span}is the depth divided by 1000 once "
                                         "too often"):
        p.predict(view.rgb, LINEMOD_K, bbox=bbox, depth=view.depth / 1000)
    # Near but within 5x: the cube the patch is cut in no longer fits in front of the camera.
    with pytest.raises(ValueError, match=r"^object centre estimated at z=0\.1\d+ m from the depth: inside the near half of "
                                         r"the run's 0\.4 m cube \(patch\.cube\), nearer than its patches can frame \(the "
                                         r"run's training distances: 0\.54-0\.66 m\): is the depth in metres"):
        p.predict(view.rgb, LINEMOD_K, bbox=bbox, depth=view.depth * 0.22)
    # The CLI: a millimetre PNG with depth_scale=1.
    cv2.imwrite(str(tmp_path / "rgb.png"), cv2.cvtColor(view.rgb, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp_path / "depth.png"), np.round(view.depth * 1000).astype(np.uint16))
    K = LINEMOD_K
    args = [f"run_dir={rgbd}", f"image={tmp_path / 'rgb.png'}", f"depth={tmp_path / 'depth.png'}", f"bbox={bbox}",
            f"K=[{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}]"]
    with pytest.raises(SystemExit, match=rf"^tripose\.predict: depth median 5\d\d m in bbox {box}: {span}is the depth in "
                                         r"millimetres\? give depth_scale=0\.001 \(CLI\)"):
        main([*args, "depth_scale=1"])
    assert main(args)[0]["t"][2] == pytest.approx(0.6, abs=0.01)  # the default 0.001 reads it right


def test_a_box_size_distance_far_outside_the_training_distances_names_the_box_and_K(runs):
    """Without depth the distance comes from the box's size: a box or K in other units gives an
    absurd one. A colour run (box crops) and one cut on the centre refuse it alike; a K
    normalised by the image size is refused by its focal lengths first."""
    _, rgb, cache = runs
    q = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"])
    c = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}", "data.crop=centre"])
    view, bbox, _, _, _ = _scene(q, 3)
    tiny = [bbox[0], bbox[1], 2, 2]  # 2 px: a box in other units than this image's pixels
    span = r"far outside the run's training distances \(0\.54-0\.66 m\): "
    hint = (r"are the box \[x, y, width, height\] in this image's pixels and K \(fx=572\.411, fy=573\.57\) this image's "
            r"intrinsics in pixels \(not normalised, not of another resolution\)\?$")
    with pytest.raises(ValueError, match=rf"^the box \[x, y, w, h\] = {re.escape(str(tiny))} puts the object \d\d\.\d m from "
                                         rf"the camera: {span}{hint}"):
        q.predict(view.rgb, LINEMOD_K, bbox=tiny)
    with pytest.raises(ValueError, match=rf"^object centre estimated at z=\d\d\.\d m from the size of bbox "
                                         rf"{re.escape(str(tiny))}: {span}{hint}"):
        c.predict(view.rgb, LINEMOD_K, bbox=tiny)
    # The whole image as the box: every extent's distance is inside the cube's near half.
    with pytest.raises(ValueError, match=r"^object centre estimated at z=0\.\d+ m from the size of bbox \[0, 0, 640, 480\]: "
                                         r"inside the near half of the run's 0\.4 m cube"):
        c.predict(view.rgb, LINEMOD_K, bbox=[0, 0, 640, 480])
    normalised = LINEMOD_K / np.array([[640.0], [480.0], [1.0]])
    with pytest.raises(ValueError, match=r"^K's focal lengths fx=0\.894393, fy=1\.19494 are under 1/20 of the 640x480 "
                                         r"image's sides \(a field of view over 168 degrees\): is K normalised by the image "
                                         r"size, or in millimetres\? give it in pixels$"):
        q.predict(view.rgb, normalised, bbox=bbox)


def test_images_that_are_not_rgb_are_refused_or_warned_about(runs, tmp_path, capsys):
    """The CLI read images as colour, which made a grayscale PNG three equal channels and
    dropped an alpha channel unsaid: now grayscale is refused, alpha dropped with a warning,
    16-bit colour read as value / 257 with a warning; the API refuses (H, W) and (H, W, 4)."""
    from tripose.predict import USAGE, main, read_rgb

    p, view, bbox, args = _colour_cli(runs, tmp_path)
    bgr = cv2.cvtColor(view.rgb, cv2.COLOR_RGB2BGR)
    gray = tmp_path / "gray.png"
    cv2.imwrite(str(gray), cv2.cvtColor(view.rgb, cv2.COLOR_RGB2GRAY))
    with pytest.raises(SystemExit, match=rf"^tripose\.predict: image {re.escape(str(gray))} has one channel \(grayscale\): "
                                         "tripose needs the colour RGB image the camera gave$"):
        main([*args, f"image={gray}"])
    # RGBA: the alpha dropped, said on stderr; the answer is the RGB file's.
    plain = main(args)
    capsys.readouterr()
    rgba = tmp_path / "rgba.png"
    cv2.imwrite(str(rgba), np.dstack([bgr, np.full(bgr.shape[:2], 128, np.uint8)]))
    assert main([*args, f"image={rgba}"]) == plain
    err = capsys.readouterr().err
    assert f"tripose.predict: warning: image {rgba} has an alpha channel: it is dropped, and transparent pixels keep their " \
           "stored colour" in err
    # 16-bit colour: value / 257, exact for 8-bit values stored as 16 bits; 12-bit data comes out dark.
    for name, img, dark in (("rgb16.png", bgr.astype(np.uint16) * 257, False), ("rgb12.png", bgr.astype(np.uint16) * 16, True)):
        cv2.imwrite(str(tmp_path / name), img)
        got = read_rgb(str(tmp_path / name))
        err = capsys.readouterr().err
        assert f"image {tmp_path / name} is 16-bit colour: read as 8-bit by value / 257 (65535 -> 255)" in err
        assert ("so it comes out dark: give an 8-bit image" in err) == dark
        if not dark:
            np.testing.assert_array_equal(got, view.rgb)
    cv2.imwrite(str(tmp_path / "grey3.png"), cv2.cvtColor(cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY), cv2.COLOR_GRAY2BGR))
    read_rgb(str(tmp_path / "grey3.png"))
    assert "has R = G = B everywhere: a grayscale image saved as colour?" in capsys.readouterr().err
    cv2.imwrite(str(tmp_path / "float.tif"), bgr.astype(np.float32) / 255)
    with pytest.raises(SystemExit, match=r"holds float32 values: give an 8-bit \(or 16-bit\) colour image"):
        read_rgb(str(tmp_path / "float.tif"))
    assert "read as RGB" in USAGE and "BGR one, OpenCV's cv2.imread order, gives wrong answers without an error" in USAGE
    assert "BGR array (OpenCV's ``cv2.imread`` order)" in Predictor.predict.__doc__
    # The API.
    with pytest.raises(ValueError, match=r"^rgb is a \(480, 640\) grayscale image: grayscale is not supported"):
        p.predict(view.rgb[..., 0], LINEMOD_K, bbox=bbox)
    with pytest.raises(ValueError, match=r"^rgb is \(480, 640, 4\), RGBA: pass rgb\[\.\.\., :3\], an \(H, W, 3\) RGB image"):
        p.predict(np.dstack([view.rgb, np.full(view.rgb.shape[:2], 255, np.uint8)]), LINEMOD_K, bbox=bbox)


def test_a_principal_point_far_from_the_image_centre_warns(runs):
    """A transposed image (480x640 for a 640x480 camera's K) kept K's principal point inside
    the image and passed: now it warns (not an error: a crop of a larger image is legitimate)."""
    import warnings

    from tripose.predictor import PredictorWarning

    _, rgb, cache = runs
    p = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"])
    view, bbox, _, _, _ = _scene(p, 3)
    transposed = np.ascontiguousarray(view.rgb.transpose(1, 0, 2))
    with pytest.warns(PredictorWarning, match=r"^K's principal point \(cx, cy\) = \(325\.3, 242\.0\) is far from the centre "
                                              r"\(240, 320\) of the 480x640 image: is the image transposed \(width and height "
                                              r"swapped\) or resized, or K that of another resolution\? \(a crop of a larger "
                                              r"image is fine\)$"):
        p.predict(transposed, LINEMOD_K, bbox=[bbox[1], bbox[0], bbox[3], bbox[2]])
    with warnings.catch_warnings():
        warnings.simplefilter("error", PredictorWarning)
        p.predict(view.rgb, LINEMOD_K, bbox=bbox)  # LineMOD's own image: no warning


def test_a_box_mostly_outside_the_image_names_the_box_format(runs, tmp_path):
    """Corners [x1, y1, x2, y2] read as [x, y, w, h] run past the bottom right and were clipped
    silently: a box with less than half its area inside is refused, naming the format; one
    half inside (an amodal box of a truncated object) is still clipped."""
    from tripose.predict import USAGE, main

    p, view, bbox, args = _colour_cli(runs, tmp_path)
    corners = [400, 300, 460, 360]  # x1, y1, x2, y2 of a box in the bottom right
    message = (r"^bbox \[x, y, w, h\] = \[400, 300, 460, 360\] lies mostly outside the 640x480 image \(26% inside\): boxes "
               r"are \[x, y, width, height\] in pixels; for corners \[x1, y1, x2, y2\] give \[x1, y1, x2 - x1, y2 - y1\]$")
    with pytest.raises(ValueError, match=message):
        p.predict(view.rgb, LINEMOD_K, bbox=corners)
    with pytest.raises(ValueError, match=message):  # in a list too: one box refuses the frame's batch
        p.predict(view.rgb, LINEMOD_K, bbox=[bbox, corners])
    with pytest.raises(SystemExit, match="tripose.predict: " + message[1:]):
        main([*args, f"bbox={corners}"])
    assert Predictor._clip_box([600, 200, 80, 60], 640, 480) == [600.0, 200.0, 40.0, 60.0]  # 50% inside
    assert "bbox is [x,y,width,height] in pixels, not corners" in USAGE
    assert "one with less than half of its area inside is refused" in USAGE


def test_depth_given_to_a_colour_run_is_unused_and_said_so_once(runs, tmp_path, capsys):
    """A colour run cut on the box takes its translation from the box and the template: a depth
    image changes nothing, which is now said once per Predictor (on stderr in the CLI); an
    RGB-D run given no depth says how to get a colour-only model."""
    import warnings

    from tripose.predict import main
    from tripose.predictor import PredictorWarning

    rgbd, rgb, cache = runs
    p, view, bbox, args = _colour_cli(runs, tmp_path)
    assert p.depth_unused
    message = (r"^the run's channels \['rgb'\] use no depth: the depth image is not used; the pose's translation comes from "
               r"the box size and the matched template's distance")
    with pytest.warns(PredictorWarning, match=message):
        a = p.predict(view.rgb, LINEMOD_K, bbox=bbox, depth=view.depth * 1000)  # not even its units are looked at
    with warnings.catch_warnings():
        warnings.simplefilter("error", PredictorWarning)
        b = p.predict(view.rgb, LINEMOD_K, bbox=bbox, depth=view.depth)  # once per Predictor
    assert a.to_dict() == b.to_dict() == p.predict(view.rgb, LINEMOD_K, bbox=bbox).to_dict()
    cv2.imwrite(str(tmp_path / "depth.png"), np.round(view.depth * 1000).astype(np.uint16))
    capsys.readouterr()
    main([*args[:-1], f"bbox={[bbox, bbox]}", f"depth={tmp_path / 'depth.png'}"])
    err = capsys.readouterr().err
    assert err.count("tripose.predict: warning: the run's channels ['rgb'] use no depth: the depth image is not used") == 1
    # A colour run cut on the centre does use depth (for the distance): no warning.
    c = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}", "data.crop=centre"])
    assert not c.depth_unused
    d = Predictor.from_run(rgbd, overrides=[f"paths.cache_dir={cache}"])
    with pytest.raises(ValueError, match=r"^the run's channels \['rgb', 'depth'\] need a depth image \(metres\); for a "
                                         r"colour-only model, train a colour run with patch\.channels=\[rgb\] "
                                         r"\(tripose-train \.\.\. patch\.channels=\[rgb\]\)$"):
        d.predict(view.rgb, LINEMOD_K, bbox=bbox)


def test_intrinsics_in_either_form(runs, tmp_path, capsys):
    """The CLI took only [fx, fy, cx, cy] and the API only the 3x3 matrix: both now take either
    (and the matrix's 9 entries row by row), through one function that refuses anything else."""
    from tripose.geometry.camera import as_intrinsics
    from tripose.predict import main

    K = LINEMOD_K
    four = [K[0, 0], K[1, 1], K[0, 2], K[1, 2]]
    for form in (four, K, K.tolist(), K.ravel().tolist(), tuple(four)):
        got = as_intrinsics(form)
        assert got.dtype == np.float64 and got.shape == (3, 3)
        np.testing.assert_array_equal(got, K)
    forms = r"the accepted forms are \[fx, fy, cx, cy\], a 3x3 matrix \[\[fx, 0, cx\], \[0, fy, cy\], \[0, 0, 1\]\]"
    for bad, shown in (([1, 2, 3], r"\[1, 2, 3\]"), ([[1, 2], [3, 4]], r"\[\[1, 2\], \[3, 4\]\]"), ("fx", "'fx'"),
                       ([572, 573, "a", 242], r"\[572, 573, 'a', 242\]"),
                       ([572, 573, float("nan"), 242], r"\[572, 573, nan, 242\]")):
        with pytest.raises(ValueError, match=rf"^K must be \[fx, fy, cx, cy\], got {shown}: {forms}"):
            as_intrinsics(bad)
    with pytest.raises(ValueError, match=r"^K's focal lengths must be positive pixels, got fx=-572\.4, fy=573\.6"):
        as_intrinsics([-572.4, 573.6, 325.3, 242.0])
    with pytest.raises(ValueError, match=r"^K's last row must be \[0, 0, 1\], got \[325\.2611, 242\.04899, 1\.0\]: it looks "
                                         r"transposed, give K\.T"):
        as_intrinsics(K.T)
    with pytest.raises(ValueError, match=r"^K's last row must be \[0, 0, 1\], got \[0\.0, 0\.0, 2\.0\] \(K = "):
        as_intrinsics(K * 2)
    # The API with the CLI's form, the CLI with the API's: the same answers.
    p, view, bbox, args = _colour_cli(runs, tmp_path)
    assert p.predict(view.rgb, four, bbox=bbox).to_dict() == p.predict(view.rgb, K, bbox=bbox).to_dict()
    with pytest.raises(ValueError, match=rf"^K must be \[fx, fy, cx, cy\], got \[572\.4, 573\.6\]: {forms}"):
        p.predict(view.rgb, [572.4, 573.6], bbox=bbox)
    by_four = main(args)
    matrix = "[" + ",".join("[" + ",".join(repr(float(v)) for v in row) + "]" for row in K) + "]"
    assert main([*args, f"K={matrix}"]) == by_four
    assert main([*args, f"K={K.ravel().tolist()}".replace(" ", "")]) == by_four
    with pytest.raises(SystemExit, match=rf"^tripose\.predict: K must be \[fx, fy, cx, cy\], got \[\[1, 0\], \[0, 1\]\]: "
                                         rf"{forms}"):
        main([*args, "K=[[1,0],[0,1]]"])
    with pytest.raises(SystemExit, match=r"^tripose\.predict: K's last row must be \[0, 0, 1\]"):
        main([*args, f"K={K.T.ravel().tolist()}".replace(" ", "")])


def test_cli_shows_the_predictors_warnings_on_stderr_once_even_when_it_fails(monkeypatch, tmp_path, capsys):
    """The CLI's warnings: the Predictor's as its own stderr lines, each message once, and shown
    also when the prediction then fails; other libraries' warnings as Python shows them."""
    import warnings

    import tripose.predictor
    from tripose.predict import main
    from tripose.predictor import PredictorWarning

    class Fake:
        def predict(self, *args, **kwargs):
            warnings.warn("twice", PredictorWarning)
            warnings.warn("twice", PredictorWarning)
            warnings.warn("a library's", UserWarning)
            raise ValueError("no answer")

    monkeypatch.setattr(tripose.predictor.Predictor, "from_run", classmethod(lambda cls, *a, **k: Fake()))
    cv2.imwrite(str(tmp_path / "rgb.png"), np.random.default_rng(0).integers(0, 255, (48, 64, 3), dtype=np.uint8))
    with pytest.raises(SystemExit, match="^tripose.predict: no answer$"), pytest.warns(UserWarning, match="a library's") as w:
        main([f"run_dir={tmp_path}", f"image={tmp_path / 'rgb.png'}", "K=[60,60,32,24]", "bbox=[1,2,3,4]"])
    assert not any(issubclass(x.category, PredictorWarning) for x in w)  # those went to stderr, once
    assert capsys.readouterr().err.count("tripose.predict: warning: twice") == 1


def test_refined_predictions_say_so_and_keep_the_coarse_pose(runs):
    """refine=colour: each answer is refined against the image, says so, carries its score and
    retrieval's own pose; refine=none leaves retrieval's answer as it was. On the toy renders the
    refined pose is no farther from the truth than a few degrees beyond retrieval's."""
    _, rgb, cache = runs
    coarse = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"], pose_refine="none")
    fine = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"], pose_refine="colour")
    assert coarse.meshes is not None and len(coarse.meshes) == 2
    view, bbox, obj, R, X = _scene(coarse, 3)
    a = coarse.predict(view.rgb, LINEMOD_K, bbox=bbox)
    b = fine.predict(view.rgb, LINEMOD_K, bbox=bbox)
    assert not a.refined and a.score is None and "score" not in a.to_dict()
    assert b.refined and np.isfinite(b.score) and b.coarse["R"] == a.R and b.coarse["t"] == a.t
    d = b.to_dict()
    assert d["refined"] is True and set(d["coarse"]) == {"obj", "name", "quaternion", "R", "t"}
    assert np.allclose(np.array(b.R), quaternion_to_matrix(np.array(b.quaternion)), atol=1e-6)
    err = lambda p: np.degrees(quaternion_angle_np(np.array(p.quaternion), matrix_to_quaternion(R)))  # noqa: E731
    assert b.obj == obj and err(b) < err(a) + 5.0, (err(a), err(b))
    assert fine.refine_seconds > 0
    # Refinement keeps retrieval's object: another object's alternative is not refined at all.
    seen = []
    refine = fine.refiner.refine
    fine.refiner.refine = lambda image, K, hyps, *args: seen.append(hyps) or refine(image, K, hyps, *args)
    other = {"obj": 1 - a.obj, "name": fine.names[1 - a.obj], "quaternion": a.quaternion, "distance": 0.0}
    same = {"obj": a.obj, "name": a.name, "quaternion": a.quaternion, "distance": 0.1}
    c = fine._refined(dataclasses.replace(a, alternatives=[other, same]), ColourImage(view.rgb), LINEMOD_K, None, "colour")
    assert c.obj == a.obj and [h.obj for h in seen[0]] == [a.obj, a.obj]


def test_refinement_refuses_what_it_cannot_do(runs):
    _, rgb, cache = runs
    p = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"], pose_refine="depth")
    view, bbox, *_ = _scene(p, 3)
    with pytest.raises(ValueError, match="refine=depth needs a depth image"):
        p.predict(view.rgb, LINEMOD_K, bbox=bbox)
    with pytest.raises(ValueError, match="refine must be one of"):
        Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"], pose_refine="icp")
    q = Predictor.from_run(rgb, overrides=[f"paths.cache_dir={cache}"], pose_refine="none")
    with pytest.raises(ValueError, match="needs the objects' meshes"):
        Predictor(q.net, q.fmt, q.db, q.names, q.size, crop=q.crop, pose_refine="colour")
