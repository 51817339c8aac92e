"""Patches of captured frames at known poses, shared by the dataset adapters (BOP, BigBIRD).

A real object off the optical axis is seen along the ray through its centre (``centre`` crops)
or its box centre (``box`` crops). Each crop is cut after the virtual camera rotation that puts
that ray on the axis (an exact homography), so it looks like an on-axis template of the pose
``Rc @ R``, which is the pose stored (:mod:`tripose.data.crop`).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from tripose.data.crop import Cut, check_crop, cut_box, cut_centre, mask_box
from tripose.data.view import View
from tripose.geometry.quaternion import matrix_to_quaternion


class RealCrops:
    """Accumulates real crops into the arrays of :class:`tripose.data.samples.SampleSet`.

    Args:
        cube: crop cube side, metres.
        size: patch side, pixels.
        crop: ``centre`` or ``box`` (:mod:`tripose.data.crop`).
        box_scale: a box crop's window side over the box's larger side.
    """

    COLUMNS = ("rgb", "depth", "mask", "obj", "q", "centre", "focal", "scene", "frame", "inst", "visib", "has_depth",
               "silhouette", "aspect")

    def __init__(self, cube: float, size: int, crop: str = "centre", box_scale: float = 1.2) -> None:
        self.cube, self.size, self.crop, self.box_scale = cube, size, check_crop(crop), box_scale
        self._cols: dict[str, list] = {k: [] for k in self.COLUMNS}

    def __len__(self) -> int:
        return len(self._cols["obj"])

    def add(
        self, view: View, R: np.ndarray, centre: np.ndarray, obj: int, scene: int, frame: int,
        visib: float = 1.0, has_depth: bool = True, where: str = "", box: list[float] | None = None,
        inst: int = 0, silhouette: np.ndarray | None = None,
    ) -> None:
        """Cuts the crop of one instance.

        Args:
            view: the frame (depth 0 where missing; mask = object pixels, or all ones if unknown).
            R: (3, 3) object-to-camera rotation; centre: (3,) the object's box centre, camera frame, m.
            obj: object index; scene, frame: ids kept for reports and error messages.
            has_depth: whether the frame has measured depth at all.
            where: names the frame in error messages.
            box: [x, y, w, h] detection box in pixels (the window of ``box`` crops; needed then).
            inst: the instance's position in its frame's ground truth (BOP's GT index).
            silhouette: optional (H, W) bool, the object's own pixels in the frame (rendered at
                the GT pose), cut like the photo into the ``silhouette`` column; every crop of a
                set has one or none does.
        """
        if centre[2] <= self.cube / 2:
            raise ValueError(f"{where}: object centre at z={centre[2]:.3f} m is behind the camera or inside "
                             f"the crop cube ({self.cube} m)")
        if self.crop == "box" and (box is None or len(box) != 4 or box[2] <= 0 or box[3] <= 0):
            raise ValueError(f"{where}: data.crop=box needs the instance's 2D box, but it has "
                             f"{'none' if box is None else list(box)}")
        cut = self._cut(view, centre, box)
        p, Rc = cut.patch, cut.Rc
        s = self.size
        middle = p.depth[0, s // 4: 3 * s // 4, s // 4: 3 * s // 4]
        c = self._cols
        c["rgb"].append(np.round(p.rgb * 255).astype(np.uint8))
        c["depth"].append(p.depth.astype(np.float16))
        c["mask"].append(p.mask)
        if silhouette is not None:  # the same window and warp, applied to the object's own pixels
            c["silhouette"].append(self._cut(replace(view, mask=silhouette), centre, box).patch.mask)
        c["obj"].append(obj)
        c["q"].append(matrix_to_quaternion(Rc @ R).astype(np.float32))
        c["centre"].append(cut.centre.astype(np.float32))
        c["focal"].append(np.float32(cut.focal))
        c["scene"].append(scene)
        c["frame"].append(frame)
        c["inst"].append(inst)
        c["visib"].append(visib)
        # The box's shape for the retrieval's box-shape gate: the detection box, else the rendered
        # silhouette's bounds; unknown (NaN) without either.
        shape = box if box is not None else (mask_box(silhouette) if silhouette is not None else None)
        c["aspect"].append(np.float32(np.log(shape[2] / shape[3])) if shape is not None else np.float32(np.nan))
        # Measured depth inside the cube somewhere around the centre, not just a depth file.
        c["has_depth"].append(has_depth and bool((middle < 1.0).any()))

    def _cut(self, view: View, centre: np.ndarray, box: list[float] | None) -> Cut:
        if self.crop == "box":
            return cut_box(view, box, float(np.linalg.norm(centre)), self.cube, self.size, self.box_scale, centre)
        return cut_centre(view, centre, self.cube, self.size)

    def arrays(self) -> dict[str, np.ndarray]:
        """rgb (N,3,S,S) uint8, depth (N,1,S,S) float16, mask (N,1,S,S) bool, obj (N,) int64,
        q (N,4) float32, centre (N,3) float32, focal (N,) float32, scene/frame/inst (N,) int64,
        visib (N,) float32, has_depth (N,) bool; silhouette (N,1,S,S) bool when the crops had one;
        aspect (N,) float32 ``log(w / h)`` of each crop's box when every crop has one."""
        c = self._cols
        if not c["obj"]:
            raise ValueError("no real crop was cut")
        if c["silhouette"] and len(c["silhouette"]) != len(c["obj"]):
            raise ValueError(f"{len(c['silhouette'])} of {len(c['obj'])} real crops have a silhouette: all or none must")
        out = {k: np.stack(c[k]) for k in ("rgb", "depth", "mask", "q", "centre", "focal")}
        out["obj"] = np.asarray(c["obj"], np.int64)
        for k in ("scene", "frame", "inst"):
            out[k] = np.asarray(c[k], np.int64)
        out["visib"] = np.asarray(c["visib"], np.float32)
        out["has_depth"] = np.asarray(c["has_depth"], bool)
        if c["silhouette"]:
            out["silhouette"] = np.stack(c["silhouette"])
        aspect = np.asarray(c["aspect"], np.float32)
        if np.isfinite(aspect).all():
            out["aspect"] = aspect
        return out
