"""The scene crops (config group ``scenes``): crops of rendered cluttered scenes, cached.

Each crop is cut as a real BOP crop is (:mod:`tripose.data.realcrop`). With ``data.crop=box`` the
window comes from the anchor's *visible* box (``bbox_visib``, what a detector sees) and the pose
is the GT's turned onto the box centre's ray; with ``centre``, the window is the cube around the
object's centre. ``mask`` marks every pixel the scene covers (the rest, sky past the ground's
edge, is filled like a rendered anchor's background) and ``silhouette`` the anchor's own visible
pixels. In training they are anchors of their own (``scenes.p``) that keep their surroundings:
other objects, contact, shadows and a textured ground, which the fill of a render on black
cannot give.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

import cv2
import numpy as np
import trimesh
from tqdm.auto import tqdm

from tripose.data.cache import load_or_build
from tripose.data.crop import Cut, box_window, cut_centre
from tripose.data.patches import extract
from tripose.data.samples import PatchSpec, ViewSpec
from tripose.data.scene_layout import SceneSpec, draw_layout, footprint
from tripose.data.source import file_fingerprint
from tripose.geometry.camera import LINEMOD_K, crop_intrinsics, project
from tripose.geometry.quaternion import matrix_to_quaternion
from tripose.render.settings import render_settings

#: Generated distractors in the mesh bank (boxes and cylinders, seeded): shapes the dataset lacks.
N_DISTRACTORS = 12
#: Side of every ground texture in pixels.
TEXTURE_SIDE = 512
#: Bump when the way scene crops are rendered or cut changes.
SCENE_VERSION = 2  # 2: each object's layouts from its own generator (any worker count)


def distractor_meshes(n: int, seed: int) -> list[trimesh.Trimesh]:
    """``n`` boxes and cylinders of 3-14 cm, each one random plain colour, centred on their bounds."""
    rng = np.random.default_rng([seed, 7])
    out = []
    for i in range(n):
        if i % 2 == 0:
            m = trimesh.creation.box(extents=rng.uniform(0.03, 0.14, 3))
        else:
            m = trimesh.creation.cylinder(radius=rng.uniform(0.015, 0.05), height=rng.uniform(0.03, 0.14), sections=24)
        colour = np.append(rng.integers(20, 236, 3), 255).astype(np.uint8)
        m.visual = trimesh.visual.ColorVisuals(m, vertex_colors=np.tile(colour, (len(m.vertices), 1)))
        out.append(m)
    return out


def procedural_texture(rng: np.random.Generator, side: int = TEXTURE_SIDE) -> np.ndarray:
    """Smooth colour noise over three octaves with a random palette shift; (side, side, 3) uint8."""
    img = np.zeros((side, side, 3), np.float32)
    for cells, weight in ((4, 0.5), (16, 0.3), (64, 0.2)):
        grid = rng.uniform(0, 1, (cells, cells, 3)).astype(np.float32)
        img += weight * cv2.resize(grid, (side, side), interpolation=cv2.INTER_CUBIC)
    base = rng.uniform(0.15, 0.85, 3).astype(np.float32)
    img = base + rng.uniform(0.2, 0.8) * (img - img.mean())
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def texture_files(root: str | Path | None) -> list[Path]:
    """The colour images of a backgrounds folder (``*color*``/``*rgb*`` files), sorted."""
    if root is None:
        return []
    from tripose.augment.background_folder import find_pairs

    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"scenes.textures: no folder {root}")
    return [c for c, _ in find_pairs(root)]


def ground_textures(files: Sequence[Path], n_procedural: int, seed: int) -> list[np.ndarray]:
    """The images of ``files`` (resized to TEXTURE_SIDE squares) then ``n_procedural`` noises."""
    out = []
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"scenes.textures: cannot read the image {f}")
        out.append(cv2.resize(img[..., ::-1], (TEXTURE_SIDE, TEXTURE_SIDE), interpolation=cv2.INTER_AREA))
    rng = np.random.default_rng([seed, 11])
    return out + [procedural_texture(rng) for _ in range(n_procedural)]


def _visible_box(vis: np.ndarray, centre: np.ndarray, half: float) -> list[float]:
    """[x, y, w, h] in frame pixels (BOP convention) of a window mask; the window is the square
    ``centre +- half`` of the frame (:func:`tripose.geometry.camera.crop_intrinsics`)."""
    s = vis.shape[1] / (2 * half)
    cols, rows = np.flatnonzero(vis.any(0)), np.flatnonzero(vis.any(1))
    x0, y0 = centre[0] - half, centre[1] - half
    lo = np.array([x0 + cols[0] / s, y0 + rows[0] / s])  # continuous edges (pixel centres at integers)
    hi = np.array([x0 + (cols[-1] + 1) / s, y0 + (rows[-1] + 1) / s])
    return [lo[0] + 0.5, lo[1] + 0.5, hi[0] - lo[0], hi[1] - lo[1]]


#: The columns of a scene-crop set (:func:`render_object_scenes`).
COLUMNS = ("rgb", "depth", "mask", "silhouette", "obj", "q", "centre", "focal", "aspect", "visib")


def render_object_scenes(
    renderer, o: int, rotations: np.ndarray, distances: np.ndarray, n_objects: int,
    footprints: Sequence[tuple[float, float]], n_textures: int, patch: PatchSpec, spec: SceneSpec,
) -> dict[str, np.ndarray]:
    """Renders and cuts object ``o``'s scene crops, its layouts drawn from its own generator (so a
    set is the same whichever process renders which object).

    Args:
        renderer: a :class:`tripose.render.scene.SceneRenderer` of side ``size * render_scale``.
        o: the anchor, one of the bank's first ``n_objects`` meshes (the dataset's objects).
        rotations, distances: (N, 3, 3) and (N,) anchor poses on the optical axis.
        footprints: per mesh of the bank, :func:`tripose.data.scene_layout.footprint`.

    Returns:
        ``rgb`` (N, 3, S, S) uint8, ``depth`` (N, 1, S, S) float16, ``mask`` and ``silhouette``
        (N, 1, S, S) bool, ``obj`` (N,), ``q`` (N, 4), ``centre`` (N, 3), ``focal`` (N,),
        ``aspect`` (N,) log(w / h) of the visible box, ``visib`` (N,) the anchor's visible fraction.
    """
    side = patch.size * patch.render_scale
    rng = np.random.default_rng([spec.seed, 5, o])
    cols: dict[str, list] = {k: [] for k in COLUMNS}
    verts = renderer.vertices[o]
    for R, d in zip(rotations, distances):
        t = np.array([0.0, 0.0, float(d)])
        # First a window on the whole silhouette's box, in the frame's own pixel grid: which of
        # the anchor the layout leaves visible, and that part's box (BOP's bbox_visib).
        uv = project(LINEMOD_K, verts @ R.T + t)
        c = (uv.min(0) + uv.max(0)) / 2
        half1 = float((uv.max(0) - uv.min(0)).max()) / 2 * 1.05 + 2
        K1 = crop_intrinsics(LINEMOD_K, c, half1, side)
        n_alone = None  # the full silhouette's pixels: the same for every layout of this view
        for attempt in range(spec.tries + 1):
            layout = draw_layout(o, R, footprints, n_objects, n_textures, spec, rng)
            if attempt == spec.tries:  # every draw hid too much: the ground and light alone
                layout = layout.without_neighbours()
            renderer.set_layout(o, layout)
            vis = renderer.anchor_pixels(K1, R, t)
            if n_alone is None:
                n_alone = int(renderer.anchor_pixels(K1, R, t, alone=True).sum())
            visib = vis.sum() / max(n_alone, 1)
            if visib >= spec.min_visib and vis.any():
                break
        box = _visible_box(vis, c, half1)
        if patch.crop == "box":  # the crop a detector's box gives: the window on it, turned onto its ray
            point, Rc, half = box_window(LINEMOD_K, box, float(d), patch.box_scale)
            K2 = crop_intrinsics(LINEMOD_K, LINEMOD_K[:2, 2], half, side)
            view, sil = renderer.render(K2, Rc @ R, Rc @ t, R)
            cut = Cut(extract(view, Rc @ point, patch.cube, patch.size, half=side / 2), Rc, Rc @ t,
                      patch.size * LINEMOD_K[0, 0] / (2 * half))
            s = extract(replace(view, mask=sil), Rc @ point, patch.cube, patch.size, half=side / 2)
        else:  # the cube around the object's centre, on the axis, as the rendered sets cut it
            half = LINEMOD_K[0, 0] * patch.cube / 2 / float(d)
            view, sil = renderer.render(crop_intrinsics(LINEMOD_K, LINEMOD_K[:2, 2], half, side), R, t, R)
            cut = cut_centre(view, t, patch.cube, patch.size)
            s = cut_centre(replace(view, mask=sil), t, patch.cube, patch.size).patch
        p = cut.patch
        cols["rgb"].append(np.round(p.rgb * 255).astype(np.uint8))
        cols["depth"].append(p.depth.astype(np.float16))
        cols["mask"].append(p.mask)
        cols["silhouette"].append(s.mask)
        cols["obj"].append(o)
        cols["q"].append(matrix_to_quaternion(cut.Rc @ R).astype(np.float32))
        cols["centre"].append(np.asarray(cut.centre, np.float32))
        cols["focal"].append(np.float32(cut.focal))
        cols["aspect"].append(np.float32(np.log(box[2] / box[3])))
        cols["visib"].append(np.float32(visib))
    out = {k: np.stack(v) for k, v in cols.items()}
    out["obj"] = out["obj"].astype(np.int64)
    return out


def render_scene_crops(
    bank: Sequence[trimesh.Trimesh], textures: Sequence[np.ndarray], n_objects: int,
    rotations: Sequence[np.ndarray], distances: Sequence[np.ndarray], patch: PatchSpec, spec: SceneSpec,
    workers: int = 1,
) -> dict[str, np.ndarray]:
    """Every object's scene crops (:func:`render_object_scenes`), in one process or in
    ``workers`` spawned ones (:func:`tripose.render.pool.scenes_in_workers`), the same arrays either way.

    Args:
        bank: the dataset's ``n_objects`` meshes, then the distractors; textures: the grounds.
        rotations, distances: per object, (N_o, 3, 3) and (N_o,) anchor poses.
    """
    footprints = [footprint(m.vertices) for m in bank]
    tasks = [(o, rotations[o], distances[o], n_objects, footprints, len(textures), patch, spec) for o in range(n_objects)]
    side = patch.size * patch.render_scale
    if workers > 1:
        from tripose.render.pool import scenes_in_workers

        parts = scenes_in_workers(bank, textures, spec.shadows, side, render_object_scenes, tasks, workers)
    else:
        from tripose.render.scene import SceneRenderer

        renderer = SceneRenderer(side, bank, textures, spec.shadows)
        parts = [render_object_scenes(renderer, *task) for task in tqdm(tasks, desc="render scenes", unit="object",
                                                                       leave=False)]
    return {k: np.concatenate([p[k] for p in parts]) for k in COLUMNS}


def build_scenes(
    meshes: Sequence[trimesh.Trimesh], objects_key: dict, views: ViewSpec, patch: PatchSpec, spec: SceneSpec,
    cache_dir: str, workers: int = 1,
) -> tuple[dict[str, np.ndarray], bool]:
    """The scene crops of every object (``spec.per_object`` each), from the cache or rendered
    (by ``workers`` processes, ``render_workers``: the crops do not depend on it).

    Anchor poses are off-grid: uniform upper-hemisphere viewpoints, in-plane angles within the
    views' range and distances within 10% of the views' distance, as the rendered val set draws
    them. Returns (arrays of :func:`render_scene_crops`, served from cache).
    """
    files = texture_files(spec.textures)
    key = {"objects": objects_key, "patch": asdict(patch), "render": render_settings(), "set": "scenes",
           "views": {"distance": views.distance, "inplane_max": views.inplane_max}, "scenes": spec.key(),
           "textures": file_fingerprint(files, Path(spec.textures)) if files else [], "version": SCENE_VERSION}

    def build() -> dict[str, np.ndarray]:
        from tripose.data.sets import random_rotations

        bank = list(meshes) + distractor_meshes(N_DISTRACTORS, spec.seed)
        textures = ground_textures(files, spec.procedural_textures, spec.seed)
        rng = np.random.default_rng([spec.seed, 3])
        Rs = [random_rotations(spec.per_object, views.inplane_max, rng) for _ in meshes]
        ds = [views.distance * (1 + rng.uniform(-0.1, 0.1, spec.per_object)) for _ in meshes]
        return render_scene_crops(bank, textures, len(meshes), Rs, ds, patch, spec, workers)

    return load_or_build(cache_dir, "scenes", key, build)
