"""A tiny BOP dataset written by the tests: toy meshes rendered at known, off-axis poses."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import trimesh

from tripose.data.toy import toy_mesh
from tripose.geometry.camera import LINEMOD_K, LINEMOD_SIZE, look_at_rotation

#: Model-frame offset of the box centre from the model origin (metres): BOP origins need not be centred.
OFFSET = np.array([0.01, -0.02, 0.005])


def model_mesh(index: int) -> trimesh.Trimesh:
    """Toy object ``index`` in metres, with its box centre at ``OFFSET`` and vertex colours."""
    m = toy_mesh(index, seed=3)
    m.apply_translation(OFFSET)
    vc = m.visual.vertex_colors.copy()  # from the face colours
    return trimesh.Trimesh(m.vertices, m.faces, vertex_colors=vc, process=False)


def poses(n: int, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """Off-axis object-to-camera poses (R, t metres) with the object inside a 640x480 frame."""
    out = []
    for _ in range(n):
        v = rng.normal(size=3)
        v[2] = abs(v[2]) + 0.3
        R = look_at_rotation(v / np.linalg.norm(v), rng.uniform(-0.5, 0.5))
        z = rng.uniform(0.7, 0.9)
        # Box centre in the camera frame, 12-20 degrees off the optical axis.
        c = np.array([rng.choice([-1, 1]) * rng.uniform(0.2, 0.3) * z, rng.uniform(-0.15, 0.15) * z, z])
        out.append((R, c - R @ OFFSET))
    return out


def write_bop(
    root: Path, num_objects: int = 2, frames: int = 6, depth_frames: int | None = None, seed: int = 0
) -> dict:
    """Writes ``root`` in the BOP layout: models (mm, PLY) and one test scene.

    Frame f shows object f % num_objects alone, rendered with the real renderer at a known,
    off-axis pose (alone, so that a crop holds one object and can be compared with a render).

    Args:
        depth_frames: how many frames get a depth PNG (default: all).

    Returns:
        {"gt": [(frame, obj_id, R, t_m)], "meshes": the metre meshes}.
    """
    from tripose.render.renderer import Renderer

    rng = np.random.default_rng(seed)
    models = root / "models"
    models.mkdir(parents=True)
    info = {}
    meshes = []
    for i in range(num_objects):
        m = model_mesh(i)
        meshes.append(m)
        mm = m.copy()
        mm.apply_scale(1000.0)
        mm.export(models / f"obj_{i + 1:06d}.ply")
        lo, hi = mm.bounds
        info[str(i + 1)] = {
            "diameter": float(np.linalg.norm(hi - lo)), "min_x": lo[0], "min_y": lo[1], "min_z": lo[2],
            "size_x": hi[0] - lo[0], "size_y": hi[1] - lo[1], "size_z": hi[2] - lo[2],
        }
    (models / "models_info.json").write_text(json.dumps(info))
    scene = root / "test" / "000001"
    (scene / "rgb").mkdir(parents=True)
    (scene / "depth").mkdir()
    w, h = LINEMOD_SIZE
    r = Renderer(w, h)
    scene_gt, scene_info, scene_cam, gt = {}, {}, {}, []
    depth_frames = frames if depth_frames is None else depth_frames
    for f in range(frames):
        rgb = np.zeros((h, w, 3), np.uint8)
        depth = np.zeros((h, w), np.float32)
        scene_gt[str(f)], scene_info[str(f)] = [], []
        i = f % num_objects
        for R, t in poses(1, rng):
            v = r.render_many(meshes[i], LINEMOD_K, [(R, t)])[0]
            rgb[v.mask], depth[v.mask] = v.rgb[v.mask], v.depth[v.mask]
            scene_gt[str(f)].append({"obj_id": i + 1, "cam_R_m2c": R.reshape(-1).tolist(), "cam_t_m2c": (t * 1000).tolist()})
            ys, xs = np.nonzero(v.mask)
            box = [int(xs.min()), int(ys.min()), int(np.ptp(xs) + 1), int(np.ptp(ys) + 1)]  # one object a frame
            scene_info[str(f)].append({"visib_fract": 1.0, "bbox_obj": box, "bbox_visib": box})
            gt.append((f, i + 1, R, t))
        scene_cam[str(f)] = {"cam_K": LINEMOD_K.reshape(-1).tolist(), "depth_scale": 1.0}
        cv2.imwrite(str(scene / "rgb" / f"{f:06d}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if f < depth_frames:
            cv2.imwrite(str(scene / "depth" / f"{f:06d}.png"), np.round(depth * 1000).astype(np.uint16))
    r.close()
    for name, d in (("scene_gt", scene_gt), ("scene_gt_info", scene_info), ("scene_camera", scene_cam)):
        (scene / f"{name}.json").write_text(json.dumps(d))
    return {"gt": gt, "meshes": meshes}
