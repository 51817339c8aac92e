"""The records the data flow passes around: what to render (:class:`ViewSpec`), how patches are
cut (:class:`PatchSpec`), the rendered val/test sets (:class:`EvalSpec`), and a set of patches
in memory (:class:`SampleSet`). Building them is :mod:`tripose.data.sets`' job."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch

from tripose.data.crop import check_crop
from tripose.geometry.sampling import check_view_range


@dataclass(frozen=True)
class ViewSpec:
    """Viewpoints of the synthetic sets (config group ``views``).

    Attributes:
        db_level: icosphere subdivisions of the template database (2 = 162 vertices).
        train_level: icosphere subdivisions of the training views (3 = 642 vertices).
        inplane: whether training views include the in-plane rotations (templates always do, up
            to ``inplane_max``; 0 leaves every set without in-plane angles).
        inplane_max: largest in-plane angle, degrees.
        inplane_step: step between in-plane angles, degrees.
        distance: camera distance to the object centre, metres.
        hemisphere: ``upper`` (viewpoints on the up axis' side, the paper's) or ``full``
            (:mod:`tripose.geometry.sampling`).
        up_axis: the model frame's up axis (``data.up_axis``: ``z``, ``y``, ``-y``, ...).
    """

    db_level: int = 2
    train_level: int = 3
    inplane: bool = True
    inplane_max: float = 45.0
    inplane_step: float = 15.0
    distance: float = 0.6
    hemisphere: str = "upper"
    up_axis: str = "z"

    def __post_init__(self) -> None:
        check_view_range(self.hemisphere, self.up_axis)

    def key(self) -> dict:
        """The fields as a cache key; the paper's view range (upper, z up) adds nothing, so the
        sets cached before the view range was a setting keep their keys."""
        out = asdict(self)
        for name, default in (("hemisphere", "upper"), ("up_axis", "z")):
            if out[name] == default:
                del out[name]
        return out


@dataclass(frozen=True)
class PatchSpec:
    """Patch geometry (config group ``patch``, and ``data.crop``).

    Attributes:
        size: patch side in pixels.
        cube: cube side in metres (the window of ``centre`` crops; depth is normalised in it).
        render_scale: views are rendered at ``size * render_scale`` and area-averaged down.
        crop: ``centre`` (the cube around the object's 3D centre) or ``box`` (a window on the
            object's 2D box, :mod:`tripose.data.crop`).
        box_scale: a box crop's window side over the box's larger side.
    """

    size: int = 64
    cube: float = 0.4
    render_scale: int = 2
    crop: str = "centre"
    box_scale: float = 1.2

    def __post_init__(self) -> None:
        check_crop(self.crop)
        if not self.box_scale >= 1.0:
            raise ValueError(f"patch.box_scale must be >= 1 (the window holds the box), got {self.box_scale}")


@dataclass(frozen=True)
class EvalSpec:
    """Random off-grid views for val/test: per-object count, seed, distance jitter (fraction)."""

    per_object: int = 100
    seed: int = 1000
    distance_jitter: float = 0.1


@dataclass
class SampleSet:
    """Patches of one set, as tensors.

    Attributes:
        rgb: (N, 3, S, S) uint8 colour.
        depth: (N, 1, S, S) float16 normalised depth in [0, 1].
        mask: (N, 1, S, S) bool object pixels.
        obj: (N,) int64 object index (0-based, into the object list).
        q: (N, 4) float32 object-to-camera rotation, quaternion (w, x, y, z).
        real: (N,) bool, captured (not rendered) samples. Their mask is the object's where the
            dataset has masks (BigBIRD), else every pixel inside the photo (BOP), so background
            fills touch only the studio background, or only padding and uncovered corners.
        centre: optional (N, 3) float32 object centre in each patch's camera frame, metres.
        focal: optional (N,) float32 focal length of each patch's camera, patch pixels (with
            ``centre``: where the object centre projects and how far it is, which the Predictor
            needs to turn a match into a translation; :class:`tripose.data.crop.Cut`).
        silhouette: optional (N, 1, S, S) bool, the object's own pixels where ``mask`` is not
            them: BOP's real crops, whose silhouette is rendered at the GT pose (occluders in
            front of the object included). It lets training swap a photo's surroundings
            (``data.p_real_swap``); :meth:`object_mask` falls back to ``mask``.
        aspect: optional (N,) float32 ``log(w / h)`` of each crop's detection box (BOP's real
            crops: the box a detector would give); :meth:`box_aspect` falls back to the object mask's.
        scene: (N,) bool, rendered scene crops (:mod:`tripose.data.scene_set`): like real crops,
            they bring their own surroundings (``mask`` covers them, ``silhouette`` is the object).
    """

    rgb: torch.Tensor
    depth: torch.Tensor
    mask: torch.Tensor
    obj: torch.Tensor
    q: torch.Tensor
    real: torch.Tensor | None = None
    centre: torch.Tensor | None = None
    focal: torch.Tensor | None = None
    silhouette: torch.Tensor | None = None
    aspect: torch.Tensor | None = None
    scene: torch.Tensor | None = None

    FIELDS = ("rgb", "depth", "mask", "obj", "q", "real", "centre", "focal", "silhouette", "aspect", "scene")

    def __post_init__(self) -> None:
        if self.real is None:
            self.real = torch.zeros(len(self.obj), dtype=torch.bool)
        if self.scene is None:
            self.scene = torch.zeros(len(self.obj), dtype=torch.bool)

    def __len__(self) -> int:
        return len(self.obj)

    @classmethod
    def from_arrays(cls, a: dict[str, np.ndarray], real: bool = False, scene: bool = False) -> SampleSet:
        t = {k: torch.from_numpy(a[k]) for k in ("rgb", "depth", "mask", "obj", "q")}
        extra = {k: torch.from_numpy(a[k]) for k in ("centre", "focal", "silhouette", "aspect") if k in a}
        n = len(t["obj"])
        return cls(**t, real=torch.full((n,), real, dtype=torch.bool), scene=torch.full((n,), scene, dtype=torch.bool),
                   **extra)

    @property
    def own_surroundings(self) -> torch.Tensor:
        """(N,) bool: samples that bring their surroundings (photos, scene crops): training pastes
        no clutter or occluder on them, and a background fill covers only what ``mask`` leaves."""
        return self.real | self.scene

    def subset(self, idx: torch.Tensor) -> SampleSet:
        """The samples at ``idx`` (a (K,) index or (N,) bool tensor)."""
        return SampleSet(*(None if getattr(self, f) is None else getattr(self, f)[idx] for f in self.FIELDS))

    def object_mask(self) -> torch.Tensor:
        """(N, 1, S, S) bool: the object's pixels (``silhouette`` where given, else ``mask``)."""
        return self.mask if self.silhouette is None else self.silhouette

    def box_aspect(self) -> torch.Tensor:
        """(N,) float32 ``log(w / h)`` of each sample's box: the detection box where stored, else
        the object mask's bounds (a rendered patch is cut from its silhouette's box)."""
        from tripose.retrieval.aspect import mask_log_aspect

        return self.aspect if self.aspect is not None else mask_log_aspect(self.object_mask())

    @staticmethod
    def cat(sets: Sequence[SampleSet]) -> SampleSet:
        """The sets one after the other (an optional field survives when every set has it; a
        silhouette when any set has one, the others' object masks standing in)."""
        def join(f: str) -> torch.Tensor | None:
            if f == "silhouette" and any(s.silhouette is not None for s in sets):
                return torch.cat([s.object_mask() for s in sets])
            parts = [getattr(s, f) for s in sets]
            return None if any(p is None for p in parts) else torch.cat(parts)

        return SampleSet(*(join(f) for f in SampleSet.FIELDS))

    def counts(self, num_objects: int) -> list[int]:
        """Samples per object index."""
        return torch.bincount(self.obj, minlength=num_objects).tolist()
