"""RGB-D refinement (tripose.refine.depth): ICP against real pyrender depth with Kinect-like noise,
missing pixels at depth edges, a background plane and an occluder in front of ~30% of the object."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
import trimesh

from tripose.augment.sensor import kinect_like
from tripose.refine.depth import DepthFit, refine_depth
from tripose.refine.model import RefineModel

from .conftest import SHARED_DATA

#: LM-O's camera (camera.json), full resolution.
W, H = 640, 480
K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
T_GT = np.array([0.02, -0.03, 0.8])
APE = SHARED_DATA / "lmo" / "models" / "obj_000001.ply"
#: What the renderer is given for K: pyrender puts OpenCV's pixel (u, v) at (u - 0.5, v - 0.5)
#: (GL pixel centres are at half-integers), which a depth ICP reads as a 0.7 mm shift at 0.8 m.
#: Half a pixel more on the principal point renders the image a camera with K takes.
K_RENDER = K + np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.5], [0.0, 0.0, 0.0]])


def rotvec(w: np.ndarray) -> np.ndarray:
    """(3,) rotation vector -> (3, 3) rotation."""
    return trimesh.transformations.rotation_matrix(float(np.linalg.norm(w)), w / max(np.linalg.norm(w), 1e-12))[:3, :3]


def angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1.0, 1.0))))


@dataclass
class Scene:
    """A rendered frame: ``depth`` (H, W) noisy metres with holes; the object's GT pose; the
    fraction of its silhouette the occluder hides."""

    depth: np.ndarray
    R: np.ndarray
    t: np.ndarray
    occluded: float


def _camera_box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> trimesh.Trimesh:
    """An axis-aligned box given in the camera frame (rendered at the identity pose)."""
    box = trimesh.creation.box(extents=(x1 - x0, y1 - y0, z1 - z0))
    box.apply_translation([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2])
    return box


def render_scene(renderer, mesh: trimesh.Trimesh, R: np.ndarray, t: np.ndarray, occlude: float = 0.3,
                 seed: int = 0, side: str = "left", noise: bool = True) -> Scene:
    """Renders ``mesh`` at (R, t) before a tilted background plane, with a box 15 cm nearer the
    camera hiding the fraction ``occlude`` of its silhouette on the ``side`` ("left" or "right")
    of the image, and makes the depth Kinect-like: noise of sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2
    m, 70% of the pixels along depth edges missing, 1% at random. ``noise`` False: the clean
    render, occluder and all."""
    rng = np.random.default_rng(seed)
    eye, zero = np.eye(3), np.zeros(3)
    renderer.set_mesh(mesh)
    obj = renderer.render(K_RENDER, R, t).depth.astype(np.float64)
    zb = t[2] + 0.2  # a wall 20 cm behind the object's centre, tilted so its depth varies
    plane = trimesh.creation.box(extents=(3.0, 3.0, 0.01))
    plane.apply_transform(trimesh.transformations.rotation_matrix(0.35, [1.0, 0.3, 0.0]))
    plane.apply_translation([0.0, 0.0, zb])
    renderer.set_mesh(plane)
    back = renderer.render(K_RENDER, eye, zero).depth.astype(np.float64)
    mask = obj > 0
    ys, xs = np.nonzero(mask)
    zf = t[2] - 0.15  # the occluder's front face: its x and y bounds project exactly where asked
    if side == "left":  # up to the image column left of which `occlude` of the silhouette lies
        u0, u1 = xs.min() - 40, np.quantile(xs, occlude)
    else:
        u0, u1 = np.quantile(xs, 1 - occlude), xs.max() + 40
    x0, x1 = (u0 - K[0, 2]) * zf / K[0, 0], (u1 - K[0, 2]) * zf / K[0, 0]
    y0, y1 = (ys.min() - 40 - K[1, 2]) * zf / K[1, 1], (ys.max() + 40 - K[1, 2]) * zf / K[1, 1]
    renderer.set_mesh(_camera_box(x0, x1, y0, y1, zf, zf + 0.03))
    occ = renderer.render(K_RENDER, eye, zero).depth.astype(np.float64)
    layers = np.stack([obj, back, occ])
    layers[layers <= 0] = np.inf
    depth = layers.min(0)
    seen = mask & (obj <= depth)
    depth[~np.isfinite(depth)] = 0
    if not noise:
        return Scene(depth=depth.astype(np.float32), R=R, t=t, occluded=1 - seen.sum() / mask.sum())
    depth = kinect_like(depth, rng)  # axial noise, most pixels along depth jumps lost, 1% at random
    return Scene(depth=depth.astype(np.float32), R=R, t=t, occluded=1 - seen.sum() / mask.sum())


def perturb(R: np.ndarray, t: np.ndarray, deg: float, rng: np.random.Generator,
            shift: tuple[float, float] = (0.01, 0.02)) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) rotated by ``deg`` about a random axis through the object's centre and moved by a
    random direction of length uniform in ``shift`` metres."""
    a = rng.normal(size=3)
    d = rng.normal(size=3)
    return rotvec(np.radians(deg) * a / np.linalg.norm(a)) @ R, t + rng.uniform(*shift) * d / np.linalg.norm(d)


def gt_rotation(seed: int) -> np.ndarray:
    from tripose.geometry.camera import look_at_rotation

    rng = np.random.default_rng(seed)
    v = rng.normal(size=3)
    v[2] = abs(v[2]) + 0.5  # seen from the upper half, as objects on a table are
    return look_at_rotation(v / np.linalg.norm(v), inplane=float(rng.uniform(-0.5, 0.5)))


def rock_mesh(seed: int = 0) -> trimesh.Trimesh:
    """An asymmetric object of about 10 cm made here (no shared data): a flattened ellipsoid with
    random bumps a couple of centimetres across, like a stone, box-centred as the refiners'
    models are. Curved all over, so that any 70% of it still pins all six degrees of freedom
    from depth, as a real object's surface does. (A smooth blob leaves a turn about its long
    axis to the noise; flat faces leave slides along them: neither is what this measures.)"""
    rng = np.random.default_rng(seed)
    m = trimesh.creation.icosphere(subdivisions=4)
    v = m.vertices
    bumps = sum(rng.uniform(0.04, 0.08) * np.sin(v @ rng.normal(size=3) * rng.uniform(2.5, 5.0) + rng.uniform(0, 2 * np.pi))
                for _ in range(8))
    m.vertices = v * (1 + bumps)[:, None] * np.array([0.05, 0.035, 0.028])
    m.apply_translation(-m.bounds.mean(0))
    m.visual.face_colors = [160, 120, 80, 255]
    return m


@pytest.fixture(scope="module")
def big_renderer():
    from tripose.render.renderer import Renderer

    r = Renderer(W, H)
    yield r
    r.close()


@pytest.fixture(scope="module")
def ape():
    if not APE.is_file():
        pytest.skip(f"{APE} not present")
    from tripose.render.mesh import load_mesh

    m = load_mesh(APE, scale=0.001)
    m.apply_translation(-m.bounds.mean(0))  # box-centred, as tripose.data.bop gives its models
    return m, RefineModel.from_mesh(m)


@pytest.fixture(scope="module")
def ape_scene(big_renderer, ape):
    return render_scene(big_renderer, ape[0], gt_rotation(1), T_GT, seed=1)


@pytest.fixture(scope="module")
def rock(big_renderer):
    m = rock_mesh()
    return RefineModel.from_mesh(m), render_scene(big_renderer, m, gt_rotation(2), T_GT, seed=2)


def _assert_recovers(model: RefineModel, scene: Scene, deg: float, seeds: range) -> list[DepthFit]:
    fits = []
    for s in seeds:
        R0, t0 = perturb(scene.R, scene.t, deg, np.random.default_rng(s))
        fit = refine_depth(model, scene.depth, K, R0, t0)
        err_r, err_t = angle_deg(fit.R, scene.R), float(np.linalg.norm(fit.t - scene.t))
        assert err_r < 1.0 and err_t < 0.002, f"seed {s}: {err_r:.2f} deg, {err_t * 1000:.2f} mm from a {deg} deg start"
        fits.append(fit)
    return fits


def _assert_hard_enough(scene: Scene) -> None:
    """The occluder hides about 30% of the object and the depth has noise and holes: a test
    that passed on clean, unoccluded depth would say little."""
    assert 0.25 < scene.occluded < 0.35
    assert 0.002 < (scene.depth == 0).mean() < 0.1


def test_scene_is_what_the_tests_claim(rock):
    _assert_hard_enough(rock[1])


def test_ape_with_occlusion_comes_back_within_1_deg_and_2_mm(ape, ape_scene):
    """The issue's target: with depth and 30% occlusion ICP comes back within 1 deg and 2 mm,
    from starts 5 and 10 deg about random axes and 1-2 cm off in random directions."""
    _assert_hard_enough(ape_scene)
    model = ape[1]
    fits = _assert_recovers(model, ape_scene, 5.0, range(8)) + _assert_recovers(model, ape_scene, 10.0, range(8, 16))
    for fit in fits:
        # At the true pose about 70% of the visible points are unoccluded; most of them find their depth.
        assert 0.45 < fit.inliers < 0.8 and fit.rmse < 0.003 and fit.n > 200


def test_rock_object_without_shared_data(rock):
    model, scene = rock
    _assert_recovers(model, scene, 5.0, range(4))
    _assert_recovers(model, scene, 10.0, range(4, 8))


def test_clean_depth_is_fitted_to_a_fraction_of_a_pixel(big_renderer):
    """On noise-free depth ICP ends within 0.25 deg and 0.25 mm (a sixth of a pixel at 0.8 m; the
    rest is the nearest pixel's offset across the mesh's facets). A half-pixel slip in the
    projection or the back-projection (pixel centres at u + 0.5) would leave 0.7 mm."""
    m = rock_mesh()
    model = RefineModel.from_mesh(m)
    scene = render_scene(big_renderer, m, gt_rotation(3), T_GT, noise=False)
    for s in range(3):
        fit = refine_depth(model, scene.depth, K, *perturb(scene.R, scene.t, 5.0, np.random.default_rng(s)))
        assert angle_deg(fit.R, scene.R) < 0.25 and np.linalg.norm(fit.t - scene.t) < 2.5e-4
        assert fit.rmse < 2e-4


def test_a_start_two_centimetres_to_the_side_comes_back(rock):
    """Projective pairs see a sideways error only through the surface's slopes: 2 cm across the
    image (14 px, a fifth of the object) is what the sideways search before ICP is for."""
    model, scene = rock
    for side in ([1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [-0.7, 0.7, 0.0]):
        fit = refine_depth(model, scene.depth, K, scene.R, scene.t + 0.02 * np.array(side) / np.linalg.norm(side))
        assert angle_deg(fit.R, scene.R) < 1.0 and np.linalg.norm(fit.t - scene.t) < 0.002


def test_inliers_rank_the_right_pose_above_a_wrong_one(rock):
    """A hypothesis rotated 90 degrees, refined too, explains less of the depth than the right one."""
    model, scene = rock
    rng = np.random.default_rng(7)
    R0, t0 = perturb(scene.R, scene.t, 8.0, rng)
    good = refine_depth(model, scene.depth, K, R0, t0)
    for axis in np.eye(3):
        bad = refine_depth(model, scene.depth, K, rotvec(np.pi / 2 * axis) @ scene.R, scene.t)
        assert angle_deg(bad.R, scene.R) > 20  # it did not find its way back: a real wrong hypothesis
        assert good.inliers > bad.inliers + 0.1


def test_ape_inliers_rank_the_right_pose_above_a_wrong_one(ape, ape_scene):
    model = ape[1]
    good = refine_depth(model, ape_scene.depth, K, *perturb(ape_scene.R, ape_scene.t, 8.0, np.random.default_rng(8)))
    bad = refine_depth(model, ape_scene.depth, K, rotvec(np.array([0.0, np.pi / 2, 0.0])) @ ape_scene.R, ape_scene.t)
    assert good.inliers > bad.inliers + 0.1


def test_clean_start_stays_put(rock):
    """Started at the truth, ICP does not wander off (a sign error in the Jacobian or update would)."""
    model, scene = rock
    fit = refine_depth(model, scene.depth, K, scene.R, scene.t)
    assert angle_deg(fit.R, scene.R) < 0.5 and np.linalg.norm(fit.t - scene.t) < 0.001
    assert 1 <= fit.iterations <= 15


def test_bad_input_is_refused(rock):
    model, scene = rock
    d, R, t = scene.depth, scene.R, scene.t
    with pytest.raises(ValueError, match="2-D float"):
        refine_depth(model, d[..., None], K, R, t)
    with pytest.raises(ValueError, match="2-D float"):
        refine_depth(model, (d * 1000).astype(np.uint16), K, R, t)
    with pytest.raises(ValueError, match=r"K must be .*\(3, 3\)"):
        refine_depth(model, d, K[:2], R, t)
    with pytest.raises(ValueError, match="R is not a rotation"):
        refine_depth(model, d, K, R * 1.1, t)
    with pytest.raises(ValueError, match="R is not a rotation"):
        refine_depth(model, d, K, -R, t)  # det -1: a reflection
    with pytest.raises(ValueError, match="no valid pixel"):
        refine_depth(model, np.zeros_like(d), K, R, t)
    holed = d.copy()
    holed[:, 200:460] = 0  # the depth exists, but none where the object projects
    with pytest.raises(ValueError, match="no valid depth under the object's projection at the start pose"):
        refine_depth(model, holed, K, R, t)
    with pytest.raises(ValueError, match="in front of the camera"):
        refine_depth(model, d, K, R, -t)
