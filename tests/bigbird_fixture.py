"""A tiny BigBIRD capture written by the tests in the published layout (h5py, PBM masks, JPEG),
rendered with the real renderer at known turntable poses; depth comes from a separate, offset,
half-resolution sensor, as in BigBIRD."""
from __future__ import annotations

from pathlib import Path

import cv2
import h5py
import numpy as np
import trimesh

from tripose.data.toy import toy_mesh
from tripose.geometry.camera import look_at_rotation

SIZE = (320, 240)
K_RGB = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])
K_DEPTH = np.array([[150.0, 0.0, 80.0], [0.0, 150.0, 60.0], [0.0, 0.0, 1.0]])
ELEVATION = {1: 15.0, 3: 40.0, 5: 65.0}  # degrees, cameras stacked at one azimuth
DISTANCE = 0.7
IR_FROM_RGB = np.eye(4)
IR_FROM_RGB[0, 3] = -0.025  # the depth sensor sits 2.5 cm beside the colour camera


def _h(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    H = np.eye(4)
    H[:3, :3], H[:3, 3] = R, t
    return H


def _rz(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    return _h(np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]), np.zeros(3))


def table_mesh(index: int) -> trimesh.Trimesh:
    """Toy object ``index`` standing on the turntable (box centre 6 cm above the table origin)."""
    m = toy_mesh(index, seed=5)
    m.apply_translation([0.0, 0.0, 0.06])
    return trimesh.Trimesh(m.vertices, m.faces, vertex_colors=m.visual.vertex_colors.copy(), process=False)


def camera_from_table(camera: int, angle: float) -> np.ndarray:
    """(4, 4) table-to-camera transform of camera NP``camera`` at a turntable angle."""
    e = np.deg2rad(ELEVATION[camera])
    v = np.array([np.cos(e), 0.0, np.sin(e)])
    R = look_at_rotation(v)
    centre = np.array([0.0, 0.0, 0.06])
    return _h(R, np.array([0.0, 0.0, DISTANCE]) - R @ centre) @ _rz(angle)


def write_bigbird(root: Path, objects: tuple[str, ...] = ("toy_a", "toy_b"), cameras=(1, 5), angles=(0, 9, 18, 27)) -> dict:
    """Writes one folder per object under ``root``; returns {"meshes": {name: table mesh}}."""
    from tripose.render.renderer import Renderer

    r_rgb = Renderer(*SIZE)
    r_depth = Renderer(SIZE[0] // 2, SIZE[1] // 2)
    meshes = {}
    for i, name in enumerate(objects):
        d = root / name
        (d / "masks").mkdir(parents=True)
        (d / "poses").mkdir()
        (d / "meshes").mkdir()
        mesh = table_mesh(i)
        meshes[name] = mesh
        mesh.export(d / "meshes" / "poisson.ply")
        with h5py.File(d / "calibration.h5", "w") as f:
            ref0 = camera_from_table(5, 0.0)
            for c in cameras:
                H = camera_from_table(c, 0.0) @ np.linalg.inv(ref0)
                f[f"NP{c}_rgb_K"] = K_RGB
                f[f"NP{c}_depth_K"] = K_DEPTH
                f[f"H_NP{c}_from_NP5"] = H
                f[f"H_NP{c}_ir_from_NP5"] = IR_FROM_RGB @ H
        for a in angles:
            with h5py.File(d / "poses" / f"NP5_{a}_pose.h5", "w") as f:
                f["H_table_from_reference_camera"] = np.linalg.inv(camera_from_table(5, a))
            for c in cameras:
                T = camera_from_table(c, a)
                v = r_rgb.render_many(mesh, K_RGB, [(T[:3, :3], T[:3, 3])])[0]
                rgb = v.rgb.copy()
                rgb[~v.mask] = (235, 235, 230)  # BigBIRD's bright studio background
                cv2.imwrite(str(d / f"NP{c}_{a}.jpg"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
                cv2.imwrite(str(d / "masks" / f"NP{c}_{a}_mask.pbm"), np.where(v.mask, 0, 255).astype(np.uint8))
                Ti = IR_FROM_RGB @ T
                vd = r_depth.render_many(mesh, K_DEPTH, [(Ti[:3, :3], Ti[:3, 3])])[0]
                with h5py.File(d / f"NP{c}_{a}.h5", "w") as f:
                    f["depth"] = np.round(vd.depth * 10000).astype(np.uint16)
    r_rgb.close()
    r_depth.close()
    return {"meshes": meshes}
