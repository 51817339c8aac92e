"""Colour refinement (tripose.refine.colour, tripose.refine.refiner) on real renders: an object in
a cluttered scene, its pose perturbed, brought back by its contour against the image's colours."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import trimesh

from tripose.refine.colour import ColourImage, refine_colour
from tripose.refine.model import RefineModel
from tripose.refine.refiner import Hypothesis, PoseRefiner, expand, rolled
from tripose.render.renderer import Renderer

K = np.array([[572.4, 0.0, 325.3], [0.0, 573.6, 242.0], [0.0, 0.0, 1.0]])
LMO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "lmo"


def asymmetric_mesh() -> trimesh.Trimesh:
    """An L-shaped block with a cylinder on top, coloured by part: no rotational symmetry."""
    a = trimesh.creation.box((0.10, 0.04, 0.05))
    b = trimesh.creation.box((0.04, 0.08, 0.05))
    b.apply_translation((0.03, 0.05, 0.0))
    c = trimesh.creation.cylinder(radius=0.015, height=0.05)
    c.apply_translation((-0.03, 0.0, 0.045))
    for m, col in ((a, (200, 60, 40)), (b, (40, 160, 60)), (c, (230, 210, 40))):
        m.visual.vertex_colors = np.tile(np.array([*col, 255], np.uint8), (len(m.vertices), 1))
    mesh = trimesh.util.concatenate([a, b, c])
    mesh.apply_translation(-mesh.bounds.mean(0))
    return mesh


def angle(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1))))


def cluttered(r: Renderer, R: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The object rendered over clutter: blocks of random colour and random filled shapes."""
    v = r.render(K, R, t)
    bg = cv2.resize(rng.integers(0, 256, (15, 20, 3), dtype=np.uint8), (640, 480), interpolation=cv2.INTER_NEAREST)
    for _ in range(12):
        c = tuple(int(x) for x in rng.integers(0, 256, 3))
        cv2.circle(bg, (int(rng.integers(0, 640)), int(rng.integers(0, 480))), int(rng.integers(10, 60)), c, -1)
    return np.where(v.mask[..., None], v.rgb, bg).astype(np.uint8)


def perturbed(R: np.ndarray, t: np.ndarray, deg: float, metres: float, rng: np.random.Generator):
    ax = rng.normal(size=3)
    dR, _ = cv2.Rodrigues(ax / np.linalg.norm(ax) * np.radians(deg))
    dt = rng.normal(size=3)
    return dR @ R, t + dt / np.linalg.norm(dt) * metres


@pytest.fixture(scope="module")
def scenes():
    """Six views of LM-O's driller (the real scan, its own colours) over clutter, with their GT
    poses. (On the procedural L-block below, plain colours on flat faces, 2 of 4 such starts
    diverged, to 29 and 41 deg: flat single-colour faces give the contour lines little to hold.)"""
    if not (LMO / "models" / "obj_000008.ply").is_file():
        pytest.skip("needs ../shared/data/lmo (the LM-O scans)")
    from tripose.data.bop import BopObjects

    objs = BopObjects(LMO, obj_ids=[8])
    mesh = objs.meshes()[0]
    rng = np.random.default_rng(3)
    out = []
    with Renderer(640, 480) as r:
        r.set_mesh(mesh)
        for _ in range(6):
            R, _ = cv2.Rodrigues(rng.normal(size=3))
            t = np.array([rng.uniform(-0.08, 0.08), rng.uniform(-0.06, 0.06), rng.uniform(0.7, 0.9)])
            out.append((cluttered(r, R, t, rng), R, t))
    return RefineModel.from_mesh(mesh), out


@pytest.fixture(scope="module")
def block():
    """One view of the procedural L-block over clutter (no shared data needed)."""
    mesh = asymmetric_mesh()
    R, _ = cv2.Rodrigues(np.array([0.4, -0.3, 0.2]))
    t = np.array([0.02, -0.01, 0.7])
    with Renderer(640, 480) as r:
        r.set_mesh(mesh)
        rgb = cluttered(r, R, t, np.random.default_rng(0))
    return RefineModel.from_mesh(mesh), [(rgb, R, t)]


def test_perturbed_pose_comes_back(scenes):
    """A 10 deg / 2 cm perturbation: the median rotation error falls to under half, every
    translation error under 1.5 cm (measured: 10 deg -> about 2-4 deg, 20 mm -> 3-8 mm)."""
    model, views = scenes
    rng = np.random.default_rng(0)
    before, after, moved = [], [], []
    for rgb, R, t in views:
        R0, t0 = perturbed(R, t, 10.0, 0.02, rng)
        fit = refine_colour(model, ColourImage(rgb), K, R0, t0)
        before.append(angle(R0, R))
        after.append(angle(fit.R, R))
        moved.append(np.linalg.norm(fit.t - t))
    assert np.median(after) < 0.5 * np.median(before), (before, after)
    assert max(moved) < 0.015, moved


def test_true_pose_stays(scenes):
    """Started at the true pose, the refinement stays near it (no drift from a biased contour)."""
    model, views = scenes
    for rgb, R, t in views:
        fit = refine_colour(model, ColourImage(rgb), K, R, t)
        assert angle(fit.R, R) < 4.0 and np.linalg.norm(fit.t - t) < 0.008


def test_score_prefers_the_true_pose(scenes):
    """The refined true pose scores higher than a hypothesis rolled 90 deg, refined too: the
    score compares hypotheses without the ground truth."""
    model, views = scenes
    for rgb, R, t in views:
        img = ColourImage(rgb)
        good = refine_colour(model, img, K, R, t).score
        bad = refine_colour(model, img, K, rolled(Hypothesis(0, R, t), 90.0).R, t).score
        assert good > bad


def test_refiner_picks_the_best_hypothesis(scenes):
    """Of a wrong hypothesis (another object's, 60 deg off) and a near one, the near one answers."""
    model, views = scenes
    rgb, R, t = views[0]
    R_far, _ = perturbed(R, t, 60.0, 0.0, np.random.default_rng(1))
    R_near, t_near = perturbed(R, t, 5.0, 0.005, np.random.default_rng(2))
    ref = PoseRefiner([model, model])
    out = ref.refine(rgb, K, [Hypothesis(1, R_far, t, 0), Hypothesis(0, R_near, t_near, 1)])
    assert out.obj == 0 and out.source.rank == 1 and angle(out.R, R) < 5.0
    assert len(out.scores) == 2


def test_expand_rolls_the_best():
    h = Hypothesis(0, np.eye(3), np.array([0.0, 0.0, 1.0]))
    hs = expand([h, Hypothesis(1, np.eye(3), np.array([0.0, 0.0, 1.0]), 1)], (-15.0, 15.0))
    assert [x.roll for x in hs] == [0.0, 0.0, -15.0, 15.0]
    assert angle(hs[3].R, np.eye(3)) == pytest.approx(15.0)
    # A roll turns about the ray through the centre: the centre stays, the ray is its axis.
    assert np.allclose(hs[3].t, h.t)
    assert np.allclose((hs[3].R @ h.R.T) @ h.t, h.t)


def test_bad_input(block):
    model, views = block
    rgb, R, t = views[0]
    ref = PoseRefiner([model, None])
    with pytest.raises(ValueError, match="no mesh for object"):
        ref.refine(rgb, K, [Hypothesis(1, R, t)])
    with pytest.raises(ValueError, match="3, 3"):
        ref.refine(rgb, K[:2], [Hypothesis(0, R, t)])
    with pytest.raises(ValueError, match="refine must be one of"):
        ref.refine(rgb, K, [Hypothesis(0, R, t)], mode="icp")
    with pytest.raises(ValueError, match="depth is 320x240 but the image is 640x480"):
        PoseRefiner([model], depth_refine=lambda *a: None).refine(rgb, K, [Hypothesis(0, R, t)], np.ones((240, 320), np.float32), "depth")
    with pytest.raises(ValueError, match="needs a depth image"):
        ref.refine(rgb, K, [Hypothesis(0, R, t)], None, "depth")
    with pytest.raises(ValueError, match="uint8"):
        ColourImage(rgb.astype(np.float32))


def test_behind_the_camera_scores_minus_infinity(block):
    model, views = block
    rgb, R, _ = views[0]
    fit = refine_colour(model, ColourImage(rgb), K, R, np.array([0.0, 0.0, -1.0]))
    assert fit.score == -np.inf and fit.iterations == 0


def test_unknown_refinement_is_refused_up_front(tmp_path):
    """refine=icp in tripose-predict, retrieval.pose_refine=icp in a config: refused by name
    before any run, image or template is read."""
    from tests.conftest import compose
    from tripose.predict import main
    from tripose.run.config import ConfigError, validate

    with pytest.raises(SystemExit, match=r"refine=icp: must be one of auto, colour, depth, none"):
        main([f"run_dir={tmp_path / 'nowhere'}", f"image={tmp_path / 'none.png'}", "K=[572,573,325,242]",
              "bbox=[1,2,3,4]", "refine=icp"])
    with pytest.raises(ConfigError, match=r"retrieval.pose_refine must be auto, colour, depth or none"):
        validate(compose(["retrieval.pose_refine=icp"]))


def test_on_real_lmo_crops_the_median_error_falls():
    """On LM-O's real tune crops (visib >= 0.7, 24 of them), GT poses turned 10 deg and moved
    1 cm: the colour step brings the median rotation error below the start's (measured on 60
    crops: 10 -> 5.8 deg, 83% improved; docs/refinement.md)."""
    if not (LMO / "models" / "models_info.json").is_file():
        pytest.skip("needs ../shared/data/lmo")
    from tripose.data.bop import BopObjects
    from tripose.data.tune_split import frame_positions, frame_role

    objs = BopObjects(LMO, min_visib=0.7)
    models = [RefineModel.from_mesh(m) for m in objs.meshes()]
    pos = frame_positions(objs.frames())
    inst = [i for i in objs.instances() if frame_role(pos[(i[0], i[1])]) == "tune"]
    rng = np.random.default_rng(0)
    before, after = [], []
    for i in rng.choice(len(inst), size=24, replace=False):
        s, f, o, R, t, _ = inst[i]
        rgb, _, K_f, _ = objs.read_frame(s, f)
        u, _, vt = np.linalg.svd(R)  # LM-O's stored rotations are orthonormal to 3 digits only
        R = u @ vt
        tc = t + R @ objs.centre(objs.obj_ids[o])
        R0, t0 = perturbed(R, tc, 10.0, 0.01, rng)
        fit = refine_colour(models[o], ColourImage(rgb), K_f, R0, t0)
        before.append(angle(R0, R))
        after.append(angle(fit.R, R))
    assert np.median(after) < np.median(before) - 2.0, (np.median(before), np.median(after))
