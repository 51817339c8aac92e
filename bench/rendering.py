"""Rendering speed: views/s at 64 and 128 px with one renderer reused (issue 5: >= 300 at 128 px).

A toy object (a few thousand faces) seen from the template viewpoints at the toy distance, each
view rendered into the crop window of a LineMOD camera like the training sets are.

``python -m bench.rendering``
"""
from __future__ import annotations

import time

import numpy as np

from tripose.data.toy import ToyObjects
from tripose.geometry.camera import LINEMOD_K, crop_intrinsics, look_at_rotation
from tripose.geometry.sampling import hemisphere_viewpoints
from tripose.render.renderer import Renderer


def main(sizes: tuple[int, ...] = (64, 128), views: int = 300) -> list[dict]:
    mesh = ToyObjects(1, seed=0).meshes()[0]
    vps = hemisphere_viewpoints(2)
    d, cube = 0.6, 0.4
    rows = []
    for size in sizes:
        half = LINEMOD_K[0, 0] * cube / 2 / d
        K = crop_intrinsics(LINEMOD_K, LINEMOD_K[:2, 2], half, size)
        poses = [(look_at_rotation(vps[i % len(vps)], 0.0), np.array([0.0, 0.0, d])) for i in range(views)]
        with Renderer(size, size) as r:
            r.render_many(mesh, K, poses[:20])  # warm-up: context, buffers, shaders
            t = time.perf_counter()
            r.render_many(mesh, K, poses)
            dt = time.perf_counter() - t
        rows.append({"size": size, "views": views, "views_per_s": views / dt, "faces": len(mesh.faces)})
    return rows + sets() + scenes()


def sets(objects: int = 2, workers: tuple[int, ...] = (1, 2)) -> list[dict]:
    """Whole template sets (db level 2, 7 in-plane angles: 623 views per object) rendered at 128 px
    and cut into 64 px patches, by one process or by ``render_workers`` spawned processes
    (their start-up, about a second each, included)."""
    from tripose.data.samples import PatchSpec
    from tripose.data.sets import grid_rotations, render_patches

    meshes = ToyObjects(objects, seed=0).meshes()
    Rs = grid_rotations(2, True, 45.0, 15.0)
    patch, ds = PatchSpec(size=64, render_scale=2), np.full(len(Rs), 0.6)
    rows = []
    for w in workers:
        t = time.perf_counter()
        if w == 1:
            with Renderer(128, 128) as r:
                render_patches(r, meshes, [Rs] * objects, [ds] * objects, patch, "", 1)
        else:
            render_patches(None, meshes, [Rs] * objects, [ds] * objects, patch, "", w)
        dt = time.perf_counter() - t
        rows.append({"size": 128, "views": objects * len(Rs), "views_per_s": objects * len(Rs) / dt,
                     "faces": len(meshes[0].faces), "set_workers": w})
    return rows


def scenes(per_object: int = 20) -> list[dict]:
    """Scene crops (``scenes=cluttered``) of the LM-O scans when ../shared/data/lmo is here, else of
    toy objects: layouts, the visibility passes, the shadowed colour pass and both cuts, per view,
    with the preset's 2-5 neighbours and 0-3 distractors on procedural grounds, in one and in two
    processes (their start-up included). 20 per object (160 LM-O crops), to keep make bench in
    its 15 minutes: against 40 per object, one process took 87 ms a crop against 88, and two 78
    against 65, their pool's start-up being spread over half the crops."""
    from pathlib import Path

    from tripose.data.samples import PatchSpec
    from tripose.data.scene_layout import SceneSpec
    from tripose.data.scene_set import N_DISTRACTORS, distractor_meshes, ground_textures, render_scene_crops
    from tripose.data.sets import random_rotations

    lmo = Path(__file__).resolve().parents[2] / "shared" / "data" / "lmo"
    if lmo.is_dir():
        from tripose.data.bop import BopObjects

        meshes, what = BopObjects(root=lmo).meshes(), "LM-O scans"
    else:
        meshes, what = ToyObjects(4, seed=0).meshes(), "toy objects"
    patch, spec = PatchSpec(size=64, cube=0.25, crop="box", render_scale=2), SceneSpec(per_object=per_object, seed=0)
    bank = list(meshes) + distractor_meshes(N_DISTRACTORS, 0)
    textures = ground_textures([], spec.procedural_textures, 0)
    rng = np.random.default_rng(0)
    Rs = [random_rotations(per_object, 45.0, rng) for _ in meshes]
    ds = [np.full(per_object, 1.0) for _ in meshes]
    rows = []
    for w in (1, 2):
        t = time.perf_counter()
        render_scene_crops(bank, textures, len(meshes), Rs, ds, patch, spec, w)
        dt = time.perf_counter() - t
        n = per_object * len(meshes)
        rows.append({"size": 128, "views": n, "views_per_s": n / dt, "faces": int(np.mean([len(m.faces) for m in meshes])),
                     "scenes": what, "set_workers": w})
    return rows


def report(rows: list[dict]) -> str:
    lines = ["| what | render side (px) | views | views/s | mesh faces |", "|---|---|---|---|---|"]
    for r in rows:
        what = f"set with patches, {r['set_workers']} process(es)" if "set_workers" in r else "renderer only"
        if "scenes" in r:
            what = (f"scene crops (`scenes=cluttered`), {r['scenes']}, {r['set_workers']} process(es): "
                    f"{1e3 / r['views_per_s']:.0f} ms per crop")
        lines.append(f"| {what} | {r['size']} | {r['views']} | {r['views_per_s']:.0f} | {r['faces']} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(main()))
