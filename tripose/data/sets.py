"""Building and caching the sample sets: S_db (templates), S_train (fine synthetic views), the
rendered val/test sets and the real crops (the records are in :mod:`tripose.data.samples`).

All views are rendered on the optical axis at a LineMOD-like camera, directly at the crop
window of the object's cube (see :func:`tripose.geometry.camera.crop_intrinsics`), then cut
into patches by :func:`tripose.data.patches.extract`.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import asdict
from functools import partial

import numpy as np
import torch
import trimesh
from tqdm.auto import tqdm

from tripose.augment.noises import SmoothColour
from tripose.data.cache import load_or_build
from tripose.data.crop import Cut, box_window, cut_centre
from tripose.data.patches import extract
from tripose.data.samples import EvalSpec, PatchSpec, SampleSet, ViewSpec
from tripose.geometry.camera import (
    LINEMOD_K,
    crop_intrinsics,
    look_at_rotation,
    project,
)
from tripose.geometry.quaternion import matrix_to_quaternion
from tripose.geometry.sampling import (
    UP_AXES,
    hemisphere_viewpoints,
    inplane_angles,
    random_hemisphere_viewpoints,
    up_rotation,
)
from tripose.render.lighting import LIT_SETS, LightSpec, sample_lights
from tripose.render.pool import pool_pays
from tripose.render.settings import render_settings


def grid_rotations(level: int, inplane: bool, inplane_max: float, inplane_step: float, hemisphere: str = "upper",
                   up_axis: str = "z") -> np.ndarray:
    """Object-to-camera rotations of the icosphere grid x in-plane angles, in the model frame
    whose up axis is ``up_axis`` (:func:`tripose.geometry.sampling.up_rotation`); (N, 3, 3)."""
    angles = inplane_angles(inplane_max, inplane_step) if inplane else np.zeros(1)
    U = up_rotation(up_axis)
    return np.stack([look_at_rotation(v, a) @ U.T for v in hemisphere_viewpoints(level, hemisphere) for a in angles])


def random_rotations(n: int, inplane_max: float, rng: np.random.Generator, hemisphere: str = "upper",
                     up_axis: str = "z") -> np.ndarray:
    """Off-grid rotations: uniform viewpoints on the view range, uniform in-plane angles; (n, 3, 3)."""
    vs = random_hemisphere_viewpoints(n, rng, hemisphere)
    angles = rng.uniform(-np.deg2rad(inplane_max), np.deg2rad(inplane_max), size=n)
    U = up_rotation(up_axis)
    return np.stack([look_at_rotation(v, a) @ U.T for v, a in zip(vs, angles)])


def render_views(
    renderer: object, Rs: np.ndarray, ds: np.ndarray, patch: PatchSpec, desc: str = "", lights: np.ndarray | None = None,
    progress: tqdm | None = None,
) -> dict[str, np.ndarray]:
    """Renders the renderer's current mesh at rotations ``Rs`` (N, 3, 3) and distances ``ds``
    (N,) on the optical axis, and cuts the patches as ``patch.crop`` says: ``rgb`` (N, 3, S, S)
    uint8, ``depth`` (N, 1, S, S) float16, ``mask`` (N, 1, S, S) bool, ``q`` (N, 4) float32 pose
    in the patch (``Rc @ R``: a box crop looks along its box centre's ray), ``centre`` (N, 3)
    float32 object centre in the patch camera (metres) and ``focal`` (N,) float32 its focal
    length in patch pixels (:class:`tripose.data.crop.Cut`). ``lights``: optional (N, 7) sampled
    lights (:func:`tripose.render.lighting.sample_lights`), else the renderer's fixed light.
    ``progress``: a shared bar to advance per view (then ``desc`` opens no bar of its own)."""
    side = patch.size * patch.render_scale
    cols: dict[str, list] = {k: [] for k in ("rgb", "depth", "mask", "q", "centre", "focal")}
    views = zip(Rs, ds) if progress is not None else tqdm(zip(Rs, ds), total=len(Rs), desc=desc, leave=False, disable=not desc)
    for i, (R, d) in enumerate(views):
        if progress is not None:
            progress.update(1)
        t = np.array([0.0, 0.0, float(d)])
        light = None if lights is None else lights[i]
        if patch.crop == "box":
            c = _render_box_crop(renderer, R, t, patch, light)
        else:
            half = LINEMOD_K[0, 0] * patch.cube / 2 / d
            K = crop_intrinsics(LINEMOD_K, LINEMOD_K[:2, 2], half, side)
            c = cut_centre(renderer.render(K, R, t, light), t, patch.cube, patch.size)
        cols["rgb"].append(np.round(c.patch.rgb * 255).astype(np.uint8))
        cols["depth"].append(c.patch.depth.astype(np.float16))
        cols["mask"].append(c.patch.mask)
        cols["q"].append(matrix_to_quaternion(c.Rc @ R).astype(np.float32))
        cols["centre"].append(c.centre.astype(np.float32))
        cols["focal"].append(np.float32(c.focal))
    return {k: np.stack(v) for k, v in cols.items()}


def _render_box_crop(renderer: object, R: np.ndarray, t: np.ndarray, patch: PatchSpec, light: np.ndarray | None) -> Cut:
    """A box crop of the renderer's mesh at (R, t), rendered straight into its window.

    The silhouette's box is the box of the projected vertices (exact for a mesh, and what a
    pixel box [x, y, w, h] spans, [x - 0.5, x + w - 0.5]); the camera is then turned onto the box
    centre's ray (pose ``Rc R``, ``Rc t``) and renders just the window, as a crop of a full frame
    would show it after the homography, without the resampling.
    """
    side = patch.size * patch.render_scale
    uv = project(LINEMOD_K, renderer.mesh_vertices @ R.T + t)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    box = [lo[0] + 0.5, lo[1] + 0.5, hi[0] - lo[0], hi[1] - lo[1]]
    point, Rc, half = box_window(LINEMOD_K, box, float(t[2]), patch.box_scale)
    K = crop_intrinsics(LINEMOD_K, LINEMOD_K[:2, 2], half, side)
    # The light turns with the camera: ``light`` is given in the frame of the camera at (R, t).
    if light is not None:
        light = np.concatenate([Rc @ light[:3], light[3:]])
    view = renderer.render(K, Rc @ R, Rc @ t, light)
    p = extract(view, Rc @ point, patch.cube, patch.size, half=side / 2)
    return Cut(p, Rc, Rc @ t, patch.size * LINEMOD_K[0, 0] / (2 * half))


_SET_KEYS = ("rgb", "depth", "mask", "q", "centre", "focal")


def _join(pieces: Iterator[dict[str, np.ndarray]], total: int) -> dict[str, np.ndarray]:
    """Copies consecutive pieces of a set (their arrays' first axis: views) into arrays of
    ``total`` views allocated once, dropping each piece once copied: the set is held once plus
    one piece. (Keeping the pieces and concatenating them held it twice, and three times when a
    pool's chunks were joined per object first: a 15-object set in two render workers peaked at
    3.9 GiB, against 3.0 in one process.)"""
    out: dict[str, np.ndarray] = {}
    at = 0
    for piece in pieces:
        if not out:
            out = {k: np.empty((total, *piece[k].shape[1:]), piece[k].dtype) for k in _SET_KEYS}
        n = len(piece["q"])
        for k in _SET_KEYS:
            out[k][at: at + n] = piece[k]
        at += n
    if at != total:
        raise RuntimeError(f"rendered {at} views, expected {total}")
    return out


def render_patches(
    renderer: object | None,
    meshes: Sequence[trimesh.Trimesh],
    rotations: Sequence[np.ndarray],
    distances: Sequence[np.ndarray],
    patch: PatchSpec,
    desc: str,
    workers: int = 1,
    lights: Sequence[np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Renders every mesh at its rotations and distances and cuts the patches.

    Args:
        renderer: a :class:`tripose.render.renderer.Renderer` of side ``size * render_scale``
            (unused, and may be None, with ``workers > 1``).
        meshes: the objects, metres.
        rotations: per object, (N_o, 3, 3) object-to-camera rotations.
        distances: per object, (N_o,) distances of the object centre on the optical axis.
        workers: render processes; above 1, spawned workers with their own OpenGL contexts
            (:mod:`tripose.render.pool`) render chunks of views, with the same output.
        lights: per object, optional (N_o, 7) sampled lights (:mod:`tripose.render.lighting`).

    Returns:
        Arrays as in :class:`SampleSet`.
    """
    if workers > 1:
        from tripose.render.pool import render_in_workers

        pieces = render_in_workers(meshes, rotations, distances, patch.size * patch.render_scale,
                                   partial(render_views, patch=patch), workers, desc, lights)
        out = _join(pieces, sum(len(Rs) for Rs in rotations))
    else:
        def per_object(bar):
            for o, (mesh, Rs, ds) in enumerate(zip(meshes, rotations, distances)):
                bar.set_description(f"render {desc}: object {o + 1} of {len(meshes)}")
                renderer.set_mesh(mesh)
                yield render_views(renderer, Rs, ds, patch, lights=None if lights is None else lights[o], progress=bar)

        # One bar over every object's views: its estimate covers the whole set, not one object.
        with tqdm(total=sum(len(Rs) for Rs in rotations), desc=f"render {desc}", unit="view", leave=False) as bar:
            out = _join(per_object(bar), bar.total)
    out["obj"] = np.concatenate([np.full(len(Rs), o, np.int64) for o, Rs in enumerate(rotations)])
    return out


#: Identifies the val/test background family in cache keys: bump it when SmoothColour changes.
EVAL_BACKGROUND = "smooth-v2"


def fill_backgrounds(arrays: dict[str, np.ndarray], seed: int) -> dict[str, np.ndarray]:
    """Pastes :class:`SmoothColour` backgrounds behind every patch (for val/test sets)."""
    rgb = torch.from_numpy(arrays["rgb"]).float() / 255
    depth = torch.from_numpy(arrays["depth"]).float()
    mask = torch.from_numpy(arrays["mask"])
    rgb, depth = SmoothColour(seed=seed).fill_batch(rgb, depth, mask)
    return {**arrays, "rgb": (rgb * 255).round().to(torch.uint8).numpy(), "depth": depth.half().numpy()}


def build_sets(
    meshes: Sequence[trimesh.Trimesh],
    objects_key: dict,
    views: ViewSpec,
    patch: PatchSpec,
    val: EvalSpec,
    test: EvalSpec,
    cache_dir: str,
    names: Sequence[str] = ("db", "train", "val", "test"),
    workers: int = 1,
    lighting: LightSpec | None = None,
) -> tuple[dict[str, SampleSet], dict[str, bool]]:
    """Prepares (or loads from the cache) the db, train, val and test sets.

    Args:
        meshes: the objects, metres, centred on their cube centre.
        objects_key: what identifies the objects in the cache key (source, count, seed...).
        views, patch, val, test: the set specifications.
        cache_dir: cache folder.
        names: the sets to prepare (e.g. no rendered ``test`` when real frames are the test).
        workers: render processes (``render_workers``) for the sets large enough to repay their
            start-up (:func:`tripose.render.pool.pool_pays`); the sets do not depend on it.
        lighting: sampled lights for the sets it names (:mod:`tripose.render.lighting`); the
            others, and every set without it, have the renderer's fixed light.

    Returns:
        ({name: set}, {name: served from cache}).
    """
    renderer = None

    def get_renderer():  # opened only on a cache miss: a full cache hit touches no OpenGL
        nonlocal renderer
        if renderer is None:
            from tripose.render.renderer import Renderer

            side = patch.size * patch.render_scale
            renderer = Renderer(side, side)
        return renderer

    n = len(meshes)
    base = {"objects": objects_key, "patch": asdict(patch), "render": render_settings()}
    d0 = views.distance

    def grid(level: int, inplane: bool):
        Rs = grid_rotations(level, inplane, views.inplane_max, views.inplane_step, views.hemisphere, views.up_axis)
        return [Rs] * n, [np.full(len(Rs), d0)] * n

    def rand(spec: EvalSpec):
        rng = np.random.default_rng(spec.seed)
        Rs = [random_rotations(spec.per_object, views.inplane_max, rng, views.hemisphere, views.up_axis) for _ in range(n)]
        ds = [d0 * (1 + rng.uniform(-spec.distance_jitter, spec.distance_jitter, spec.per_object)) for _ in range(n)]
        return Rs, ds

    plans = {
        "db": ({"level": views.db_level, "inplane": True}, lambda: grid(views.db_level, True), None),
        "train": ({"level": views.train_level, "inplane": views.inplane}, lambda: grid(views.train_level, views.inplane), None),
        "val": ({**asdict(val), "background": EVAL_BACKGROUND}, lambda: rand(val), val.seed + 1),
        "test": ({**asdict(test), "background": EVAL_BACKGROUND}, lambda: rand(test), test.seed + 1),
    }
    sets, hits = {}, {}
    try:
        for name, (extra, poses, bg_seed) in ((k, plans[k]) for k in names):
            spec = {**base, "set": name, "views": {**views.key(), **extra}}
            lit = lighting is not None and name in lighting.sets
            if lit:
                spec["lighting"] = lighting.key()

            def build(poses=poses, bg_seed=bg_seed, name=name, lit=lit):
                Rs, ds = poses()
                lights = None
                if lit:  # one generator per set, drawn in view order: any worker count, same lights
                    rng = np.random.default_rng([lighting.seed, LIT_SETS.index(name)])
                    lights = [sample_lights(R, lighting, rng, UP_AXES[views.up_axis]) for R in Rs]
                pooled = pool_pays(sum(len(r) for r in Rs), workers)  # small sets: this process
                a = render_patches(None if pooled else get_renderer(), meshes, Rs, ds, patch, name,
                                   workers if pooled else 1, lights)
                return fill_backgrounds(a, bg_seed) if bg_seed is not None else a

            arrays, hits[name] = load_or_build(cache_dir, name, spec, build)
            sets[name] = SampleSet.from_arrays(arrays)
    finally:
        if renderer is not None:
            renderer.close()
    return sets, hits


#: Bump when the way real crops are cut changes.
REAL_VERSION = 5  # 2: centre and focal of each crop; 3: the GT instance index; 4: BOP silhouettes; 5: box shapes


def build_real(objects, patch: PatchSpec, cache_dir: str) -> tuple[dict[str, np.ndarray], bool]:
    """Real GT crops of an object source with ``real_samples`` (e.g. BOP), cached.

    Returns:
        (arrays of :meth:`tripose.data.bop.BopObjects.real_samples`, served from cache).
    """
    spec = {"objects": objects.key(), "patch": {"size": patch.size, "cube": patch.cube},
            "filters": {"min_visib": getattr(objects, "min_visib", 0.0)}, "set": "real", "real_version": REAL_VERSION}
    if patch.crop != "centre":  # centre crops keep their cache keys
        spec["crop"] = {"mode": patch.crop, "box_scale": patch.box_scale}
        if getattr(objects, "box_jitter", 0):  # unjittered boxes keep theirs
            spec["crop"]["box_jitter"] = [objects.box_jitter, objects.box_seed]
    return load_or_build(cache_dir, "real", spec,
                         lambda: objects.real_samples(patch.cube, patch.size, patch.crop, patch.box_scale))


def summary(sets: dict[str, SampleSet], names: Sequence[str], hits: dict[str, bool] | None = None) -> str:
    """A table of samples per set and per object; each object's column is as wide as its whole
    name (at least 10), so that long names line up with their counts instead of being cut."""
    widths = [max(10, len(str(n))) for n in names]
    head = f"{'set':<6} {'total':>6}  " + " ".join(f"{n:>{w}}" for n, w in zip(names, widths))
    rows = [head]
    for k, s in sets.items():
        src = "" if hits is None else ("  (cache)" if hits.get(k) else "  (built)")
        n_real = int(s.real.sum())
        if n_real:
            src += f"  {n_real} real"
        n_scene = int(s.scene.sum())
        if n_scene:
            src += f"  {n_scene} scene crops" + ("  (cache)" if hits and hits.get("scenes") else "")
        rows.append(f"{k:<6} {len(s):>6}  " + " ".join(f"{c:>{w}}" for c, w in zip(s.counts(len(names)), widths)) + src)
    return "\n".join(rows)
