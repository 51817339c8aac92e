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
    return rows


def report(rows: list[dict]) -> str:
    lines = ["| patch side (px) | views | views/s | mesh faces |", "|---|---|---|---|"]
    lines += [f"| {r['size']} | {r['views']} | {r['views_per_s']:.0f} | {r['faces']} |" for r in rows]
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(main()))
