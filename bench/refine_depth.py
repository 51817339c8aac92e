"""Depth refinement (ICP, :func:`tripose.refine.depth.refine_depth`) on cluttered, occluded LM-O
RGB-D scenes: how often it brings a perturbed pose within ADD(-S) < 0.1 d, how close, how fast.

tests/test_refine_depth.py holds ICP to 1 deg / 2 mm on one object (the ape) before a plain wall;
this measures all 8 LM-O objects in scenes closer to the real frames: each object at ``--views``
random poses (seeded; 0.7-1.0 m away, its centre anywhere in the central half of a 640x480 LM-O
image), three other LM-O objects placed around and behind it (their surfaces next to its
outline, where projective pairs can land), a tilted wall behind, and a box 15 cm nearer the
camera hiding ~30% of its silhouette from a random side. The depth is made Kinect-like as the
test makes it: axial noise of :func:`tripose.refine.depth.depth_sigma`, 70% of the pixels along
depth edges and 1% at random missing. Rendered with the project's pyrender Renderer, given K
shifted by half a pixel (the renderer's known half-pixel offset, as the test compensates it).

Each view is started from its GT turned by each of ``--degrees`` about a random axis through the
object's centre and moved ``--mm`` in a random direction. Reported per start angle: the rate of
ADD(-S) < 0.1 d (ADI for the objects with symmetries in models_info.json, eggbox 10 and glue 11;
ADD otherwise; BOP's evaluation points, in the box-centred frame the refiners use, d from
models_info.json), overall and per object; the median / p90 rotation (deg, against the GT itself:
the symmetric flips are 180 deg away) and translation errors (mm); the wall time of the
refine_depth call alone (time.perf_counter, median / p90). A call that raises counts as a miss.
Needs only ``../shared/data/lmo``; times are from whatever else the machine is running.

``python -m bench.refine_depth [--views 6] [--degrees 10 20] [--mm 20] [--seed 0]``
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import trimesh

from tripose.data.bop import BopObjects
from tripose.geometry.camera import look_at_rotation
from tripose.metrics.bop_errors import ADD_TAU, add, adi
from tripose.augment.sensor import kinect_like
from tripose.refine.depth import refine_depth
from tripose.refine.model import RefineModel

LMO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "lmo"
#: LM-O's camera (camera.json), full resolution.
W, H = 640, 480
K = np.array([[572.4114, 0.0, 325.2611], [0.0, 573.57043, 242.04899], [0.0, 0.0, 1.0]])
#: What the renderer is given (tests/test_refine_depth.py): pyrender puts OpenCV's pixel (u, v) at
#: (u - 0.5, v - 0.5); half a pixel more on the principal point renders what a camera with K sees.
K_RENDER = K + np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.5], [0.0, 0.0, 0.0]])
#: Other LM-O objects around and behind the target, per scene.
CLUTTER = 3
#: The fraction of the target's silhouette the occluder's box is cut to hide.
OCCLUDE = 0.3


def rotvec(w: np.ndarray) -> np.ndarray:
    """(3,) rotation vector -> (3, 3) rotation."""
    a = float(np.linalg.norm(w))
    return np.eye(3) if a < 1e-12 else trimesh.transformations.rotation_matrix(a, w / a)[:3, :3]


def angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1.0, 1.0))))


def unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """Seen mostly from the object's upper half, as objects on a table are; any in-plane turn."""
    v = rng.normal(size=3)
    v[2] = abs(v[2]) + 0.3
    return look_at_rotation(v / np.linalg.norm(v), inplane=float(rng.uniform(-np.pi, np.pi)))


def _render(renderer, mesh: trimesh.Trimesh, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    renderer.set_mesh(mesh)
    d = renderer.render(K_RENDER, R, t).depth.astype(np.float64)
    d[d <= 0] = np.inf
    return d


def _camera_box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> trimesh.Trimesh:
    """An axis-aligned box given in the camera frame (rendered at the identity pose)."""
    box = trimesh.creation.box(extents=(x1 - x0, y1 - y0, z1 - z0))
    box.apply_translation([(x0 + x1) / 2, (y0 + y1) / 2, (z0 + z1) / 2])
    return box


def render_scene(renderer, meshes: list[trimesh.Trimesh], radii: list[float], i: int, R: np.ndarray,
                 t: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Object ``i`` at (R, t) among CLUTTER others, before a wall, behind an occluder: the noisy
    (H, W) depth (metres, 0 = missing) and the fraction of the object's silhouette hidden."""
    eye, zero = np.eye(3), np.zeros(3)
    obj = _render(renderer, meshes[i], R, t)
    layers = [obj]
    # Others around and behind: bounding spheres a few millimetres to 3 cm apart, up to 40 deg
    # behind the object's side (so they border its outline rather than cover it).
    others = rng.choice([j for j in range(len(meshes)) if j != i], size=CLUTTER, replace=False)
    phi0 = rng.uniform(0, 2 * np.pi)
    for k, j in enumerate(others):
        dist = radii[i] + radii[j] + rng.uniform(0.005, 0.03)
        phi = phi0 + 2 * np.pi * k / CLUTTER + rng.uniform(-0.5, 0.5)
        back = rng.uniform(0.0, np.radians(40))
        off = dist * np.array([np.cos(back) * np.cos(phi), np.cos(back) * np.sin(phi), np.sin(back)])
        layers.append(_render(renderer, meshes[j], random_rotation(rng), t + off))
    # A wall 30 cm behind the object's centre, tilted so that its depth varies.
    wall = trimesh.creation.box(extents=(3.0, 3.0, 0.01))
    wall.apply_transform(trimesh.transformations.rotation_matrix(rng.uniform(0.2, 0.5), [*unit(rng)[:2], 0.0]))
    wall.apply_translation([t[0], t[1], t[2] + 0.3])
    layers.append(_render(renderer, wall, eye, zero))
    # The occluder: a box whose front face, 15 cm nearer than the object's centre, covers the
    # OCCLUDE quantile of its silhouette's columns (or rows) from a random side.
    mask = np.isfinite(obj)
    ys, xs = np.nonzero(mask)
    zf = t[2] - 0.15
    side = rng.integers(4)
    u0, u1, v0, v1 = xs.min() - 40, xs.max() + 40, ys.min() - 40, ys.max() + 40
    if side == 0:
        u1 = np.quantile(xs, OCCLUDE)
    elif side == 1:
        u0 = np.quantile(xs, 1 - OCCLUDE)
    elif side == 2:
        v1 = np.quantile(ys, OCCLUDE)
    else:
        v0 = np.quantile(ys, 1 - OCCLUDE)
    x0, x1 = (u0 - K[0, 2]) * zf / K[0, 0], (u1 - K[0, 2]) * zf / K[0, 0]
    y0, y1 = (v0 - K[1, 2]) * zf / K[1, 1], (v1 - K[1, 2]) * zf / K[1, 1]
    layers.append(_render(renderer, _camera_box(x0, x1, y0, y1, zf, zf + 0.03), eye, zero))
    depth = np.min(layers, axis=0)
    hidden = 1 - (mask & (obj <= depth)).sum() / mask.sum()
    depth[~np.isfinite(depth)] = 0
    depth = kinect_like(depth, rng)  # axial noise, most pixels along depth jumps lost, 1% at random
    return depth.astype(np.float32), float(hidden)


def random_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A GT pose: 0.7-1.0 m away, the centre projecting into the image's central half."""
    z = rng.uniform(0.7, 1.0)
    uv1 = np.array([rng.uniform(0.25, 0.75) * W, rng.uniform(0.25, 0.75) * H, 1.0])
    return random_rotation(rng), z * (np.linalg.inv(K) @ uv1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--views", type=int, default=6, help="random poses per object")
    ap.add_argument("--degrees", type=float, nargs="+", default=[10.0, 20.0], help="start rotation errors")
    ap.add_argument("--mm", type=float, default=20.0, help="start translation error, mm")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    from tripose.render.renderer import Renderer

    objs = BopObjects(LMO)
    ids = list(objs.obj_ids)
    meshes = objs.meshes()
    models = [RefineModel.from_mesh(m) for m in meshes]
    radii = [float(np.linalg.norm(m.vertices, axis=1).max()) for m in meshes]
    # BOP's evaluation points in the refiners' box-centred frame, metres (ADD is frame-free).
    pts = [objs.eval_points(o) * 1e-3 - objs.centre(o) for o in ids]
    diam = [objs.models_info[o]["diameter"] * 1e-3 for o in ids]
    sym = [bool(objs.models_info[o].get("symmetries_discrete") or objs.models_info[o].get("symmetries_continuous"))
           for o in ids]
    rng = np.random.default_rng(a.seed)
    rows = {d: [] for d in a.degrees}  # (object index, ok, rot deg, trans mm, ms, iterations)
    hidden, holes, wall0 = [], [], time.perf_counter()
    renderer = Renderer(W, H)
    warm = False
    try:
        for i in range(len(ids)):
            for _ in range(a.views):
                R, t = random_pose(rng)
                depth, h = render_scene(renderer, meshes, radii, i, R, t, rng)
                hidden.append(h)
                holes.append(float((depth == 0).mean()))
                if not warm:  # first-call costs (imports, caches) out of the timings
                    refine_depth(models[i], depth, K, R, t)
                    warm = True
                for deg in a.degrees:
                    R0 = rotvec(np.radians(deg) * unit(rng)) @ R
                    t0 = t + a.mm * 1e-3 * unit(rng)
                    start = time.perf_counter()
                    try:
                        fit = refine_depth(models[i], depth, K, R0, t0)
                    except ValueError:
                        rows[deg].append((i, False, np.inf, np.inf, 1000 * (time.perf_counter() - start), 0))
                        continue
                    ms = 1000 * (time.perf_counter() - start)
                    err = (adi if sym[i] else add)(fit.R, fit.t, R, t, pts[i])
                    rows[deg].append((i, err < ADD_TAU * diam[i], angle_deg(fit.R, R),
                                      1000 * float(np.linalg.norm(fit.t - t)), ms, fit.iterations))
    finally:
        renderer.close()
    hidden, holes = np.array(hidden), np.array(holes)
    print(f"refine_depth: {len(ids)} LM-O objects x {a.views} views, {CLUTTER} objects of clutter, a wall, "
          f"an occluder hiding {100 * np.median(hidden):.0f}% of the silhouette "
          f"(median; p10 {100 * np.quantile(hidden, 0.1):.0f}%, p90 {100 * np.quantile(hidden, 0.9):.0f}%), "
          f"{100 * np.median(holes):.1f}% of the pixels missing; starts {a.mm:g} mm off; "
          f"{time.perf_counter() - wall0:.0f} s in all")
    print(f"{'start':>7} {'ADD(-S)<0.1d':>13} {'rot deg med/p90':>16} {'trans mm med/p90':>17} "
          f"{'ms med/p90':>12} {'iters':>5} {'raised':>6}")
    for deg, r in rows.items():
        ok = np.array([x[1] for x in r])
        rot, tr, ms, it = (np.array([x[k] for x in r], np.float64) for k in (2, 3, 4, 5))
        print(f"{deg:>5g}deg {100 * ok.mean():>12.1f}% {np.median(rot):>7.2f}/{np.quantile(rot, 0.9):<8.2f} "
              f"{np.median(tr):>8.2f}/{np.quantile(tr, 0.9):<8.2f} {np.median(ms):>5.1f}/{np.quantile(ms, 0.9):<6.1f} "
              f"{np.median(it):>5.0f} {int((~np.isfinite(rot)).sum()):>6}")
    print("ADD(-S)<0.1d per object (%):")
    print(f"{'start':>7} " + " ".join(f"{'obj ' + str(o) + ('*' if s else ''):>7}" for o, s in zip(ids, sym)))
    for deg, r in rows.items():
        cells = []
        for i in range(len(ids)):
            ok = [x[1] for x in r if x[0] == i]
            cells.append(f"{100 * np.mean(ok):>7.0f}" if ok else f"{'-':>7}")
        print(f"{deg:>5g}deg " + " ".join(cells))
    print("(* symmetric: ADD-S)")


if __name__ == "__main__":
    main()
