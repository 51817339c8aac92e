"""BigBIRD (Singh et al., 2014): turntable captures of objects by five cameras NP1..NP5.

Per object folder, the published layout::

    <root>/<object>/NP{n}_{angle}.jpg              colour, angle 0..357 step 3
    <root>/<object>/NP{n}_{angle}.h5               depth, dataset /depth, value / 10000 = metres
    <root>/<object>/masks/NP{n}_{angle}_mask.pbm   object pixels black
    <root>/<object>/calibration.h5                 NP{n}_rgb_K, H_NP{n}_from_NP5 (and, for depth
                                                   taken by another sensor, NP{n}_depth_K,
                                                   H_NP{n}_ir_from_NP5)
    <root>/<object>/poses/NP5_{angle}_pose.h5      H_table_from_reference_camera
    <root>/<object>/textured_meshes/*.obj or meshes/poisson.ply   (metres, turntable frame)

The object sits still on the turntable, so the mesh's pose in camera NPn at a turntable angle is
``H_NPn_from_NP5 @ inv(H_table_from_NP5)``. Crops are cut like the BOP ones
(:mod:`tripose.data.realcrop`), with BigBIRD's object masks, so training can paste synthetic
backgrounds around the real objects.
"""
from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import trimesh
from tqdm.auto import tqdm

from tripose.data.crop import mask_box
from tripose.data.realcrop import RealCrops
from tripose.data.source import file_fingerprint, require_root
from tripose.data.view import View
from tripose.render.mesh import load_mesh

DEPTH_UNIT = 1e-4  # BigBIRD depth: value / 10000 = metres
_MESHES = ("textured_meshes/optimized_poisson_texture_mapped_mesh.obj", "textured_meshes/*.obj", "meshes/poisson.ply")


def _h5(path: Path, key: str) -> np.ndarray:
    try:
        import h5py
    except ImportError:
        raise ImportError("data=bigbird reads HDF5 files and needs h5py: pip install 'tripose[bigbird]'") from None

    if not path.is_file():
        raise FileNotFoundError(f"BigBIRD file not found: {path}")
    try:
        with h5py.File(path, "r") as f:
            if key not in f:
                raise KeyError(f"{path} has no dataset {key!r} (has {sorted(f.keys())})")
            return np.asarray(f[key][()])
    except OSError as e:
        raise ValueError(f"could not read HDF5 file {path}: {e}") from e


def reproject_depth(depth: np.ndarray, K_depth: np.ndarray, T: np.ndarray, K_rgb: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Depth of another sensor seen from the colour camera (nearest surface wins).

    Args:
        depth: (h, w) metres, 0 = missing; K_depth: its intrinsics.
        T: (4, 4) depth-camera to colour-camera transform.
        K_rgb: colour intrinsics; shape: (H, W) of the colour image.

    Returns:
        (H, W) float32 metres, 0 where no depth point lands.
    """
    v, u = np.nonzero(depth > 0)
    z = depth[v, u].astype(np.float64)
    pts = np.linalg.inv(K_depth) @ np.stack([u * z, v * z, z])
    pts = T[:3, :3] @ pts + T[:3, 3:4]
    out = np.full(shape, np.inf)
    front = pts[2] > 1e-6
    p = K_rgb @ pts[:, front]
    uu = np.round(p[0] / p[2]).astype(int)
    vv = np.round(p[1] / p[2]).astype(int)
    ok = (uu >= 0) & (uu < shape[1]) & (vv >= 0) & (vv < shape[0])
    np.minimum.at(out, (vv[ok], uu[ok]), pts[2, front][ok])
    out[~np.isfinite(out)] = 0.0
    return out.astype(np.float32)


class BigBirdObjects:
    """Object source for ``data=bigbird``: per-object meshes and their real turntable crops.

    Args:
        root: folder of object folders.
        objects: object folder names (default: every folder with a calibration.h5).
        cameras: which of NP1..NP5 to use.
        angle_step: use turntable angles 0, step, 2 step, ... (degrees, multiple of 3).
        reference: the reference camera of the poses (NP5 in BigBIRD).
    """

    def __init__(
        self,
        root: str | Path | None,
        objects: Sequence[str] | None = None,
        cameras: Sequence[int] = (1, 2, 3, 4, 5),
        angle_step: int = 3,
        reference: int = 5,
    ) -> None:
        self.root = require_root(root, "BigBIRD root", "give the folder of BigBIRD object folders")
        if objects is None:
            objects = sorted(p.name for p in self.root.iterdir() if (p / "calibration.h5").is_file())
            if not objects:
                raise FileNotFoundError(f"data.root: no BigBIRD object folder (with calibration.h5) in {self.root}")
        self.objects = [str(o) for o in objects]
        for o in self.objects:
            if not (self.root / o).is_dir():
                raise FileNotFoundError(f"data.objects: object folder not found: {self.root / o}")
        if angle_step < 3 or angle_step % 3:
            raise ValueError(f"data.angle_step must be a positive multiple of 3 degrees, got {angle_step}")
        self.cameras, self.angle_step, self.reference = [int(c) for c in cameras], int(angle_step), int(reference)
        self._centres: dict[str, np.ndarray] = {}

    @property
    def names(self) -> list[str]:
        return list(self.objects)

    def mesh_path(self, obj: str) -> Path:
        d = self.root / obj
        for pattern in _MESHES:
            hits = sorted(d.glob(pattern))
            if hits:
                return hits[0]
        raise FileNotFoundError(f"no mesh for BigBIRD object {obj}: looked for {', '.join(str(d / p) for p in _MESHES)}")

    def key(self) -> dict:
        files = file_fingerprint(
            (p for o in self.objects for p in (self.root / o / "calibration.h5", self.mesh_path(o))), self.root
        )
        return {"source": "bigbird", "root": str(self.root), "objects": self.objects, "cameras": self.cameras,
                "angle_step": self.angle_step, "reference": self.reference, "files": files, "adapter": 1}

    def meshes(self) -> list[trimesh.Trimesh]:
        """The meshes (metres), shifted so that their box centre is the origin (see :meth:`centre`)."""
        out = []
        for o in self.objects:
            m = load_mesh(self.mesh_path(o))
            m.apply_translation(-self.centre(o, m))
            out.append(m)
        return out

    def centre(self, obj: str, mesh: trimesh.Trimesh | None = None) -> np.ndarray:
        """The mesh's box centre in the turntable frame, metres (the mesh is read once per object)."""
        if obj not in self._centres:
            m = mesh if mesh is not None else load_mesh(self.mesh_path(obj))
            lo, hi = m.bounds
            self._centres[obj] = (lo + hi) / 2
        return self._centres[obj]

    def pose(self, obj: str, camera: int, angle: int) -> tuple[np.ndarray, np.ndarray]:
        """Object-to-camera (R, t) of the mesh in camera NP``camera`` at a turntable angle."""
        d = self.root / obj
        H_table = _h5(d / "poses" / f"NP{self.reference}_{angle}_pose.h5", "H_table_from_reference_camera")
        H_cam = _h5(d / "calibration.h5", f"H_NP{camera}_from_NP{self.reference}")
        T = H_cam @ np.linalg.inv(H_table)
        return T[:3, :3], T[:3, 3]

    def read_view(self, obj: str, camera: int, angle: int) -> tuple[View, bool]:
        """The colour frame with its mask and (registered) depth; returns (view, has depth)."""
        d = self.root / obj
        stem = f"NP{camera}_{angle}"
        path = d / f"{stem}.jpg"
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise FileNotFoundError(f"BigBIRD colour image missing or unreadable: {path}")
        h, w = bgr.shape[:2]
        calib = d / "calibration.h5"
        K = _h5(calib, f"NP{camera}_rgb_K").astype(np.float64)
        depth = np.zeros((h, w), np.float32)
        dpath = d / f"{stem}.h5"
        has_depth = dpath.is_file()
        if has_depth:
            raw = _h5(dpath, "depth").astype(np.float32) * DEPTH_UNIT
            raw[~np.isfinite(raw) | (raw < 0)] = 0.0
            if raw.shape == (h, w):
                depth = raw
            else:  # another sensor: move its points into the colour camera
                try:
                    K_d = _h5(calib, f"NP{camera}_depth_K")
                    H_ir = _h5(calib, f"H_NP{camera}_ir_from_NP{self.reference}")
                except KeyError as e:
                    raise ValueError(f"depth {dpath} is {raw.shape[1]}x{raw.shape[0]}, colour {path} is {w}x{h}, and {e}") from None
                H_rgb = _h5(calib, f"H_NP{camera}_from_NP{self.reference}")
                depth = reproject_depth(raw, K_d, H_rgb @ np.linalg.inv(H_ir), K, (h, w))
        mpath = d / "masks" / f"{stem}_mask.pbm"
        if mpath.is_file():
            m = cv2.imread(str(mpath), cv2.IMREAD_GRAYSCALE)
            if m is None or m.shape != (h, w):
                raise ValueError(f"BigBIRD mask {mpath} is unreadable or not {w}x{h} like {path}")
            mask = m < 128  # the object is black
        else:
            if not (d / "masks").is_dir():
                warnings.warn(f"BigBIRD object {obj}: no masks folder, crops keep their whole background", stacklevel=2)
            else:
                raise FileNotFoundError(f"BigBIRD mask missing: {mpath}")
            mask = np.ones((h, w), bool)
        return View(rgb=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), depth=depth, mask=mask, K=K, R=np.eye(3), t=np.zeros(3)), has_depth

    def real_samples(self, cube: float, size: int, crop: str = "centre", box_scale: float = 1.2) -> dict[str, np.ndarray]:
        """One crop per object, camera and turntable angle. ``scene`` is the camera, ``frame`` the angle;
        ``box`` crops take their window from the box of the object's mask.

        Returns:
            The arrays of :meth:`tripose.data.realcrop.RealCrops.arrays`; masks are the object's.
        """
        crops = RealCrops(cube, size, crop, box_scale)
        angles = range(0, 360, self.angle_step)
        jobs = [(i, o, c, a) for i, o in enumerate(self.objects) for c in self.cameras for a in angles]
        for i, o, c, a in tqdm(jobs, desc="cut BigBIRD crops", leave=False):
            if not (self.root / o / f"NP{c}_{a}.jpg").is_file():
                continue  # captures are not always complete
            R, t = self.pose(o, c, a)
            view, has_depth = self.read_view(o, c, a)
            where = f"{self.root / o}/NP{c}_{a}"
            box = None
            if crop == "box":
                box = mask_box(view.mask) if not view.mask.all() else None
                if box is None:
                    raise ValueError(f"{where}: data.crop=box needs the object's box, but its mask "
                                     f"({self.root / o / 'masks'}) is missing or empty")
            crops.add(view, R, R @ self.centre(o) + t, i, c, a, 1.0, has_depth, where, box)
        if len(crops) == 0:
            raise FileNotFoundError(f"no BigBIRD image NP{self.cameras}_<angle>.jpg found under {self.root} for {self.objects}")
        return crops.arrays()

    def depth_path(self, camera: int, angle: int) -> str:
        """Names a frame's depth file pattern in error messages."""
        return f"{self.root}/<object>/NP{camera}_{angle}.h5"
