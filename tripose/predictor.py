"""Predictor: object identity and full 6D pose of detections in a user's image, from a trained run.

    from tripose import Predictor
    p = Predictor.from_run("outputs/demo")
    out = p.predict(rgb, K, bbox=[x, y, w, h], depth=depth_m)   # one detection -> Prediction

``rgb`` is RGB: an array from ``cv2.imread`` is BGR and gives wrong answers without an error
(convert it with ``cv2.cvtColor(img, cv2.COLOR_BGR2RGB)``). ``depth`` is in metres.

A detection is a box or a centre pixel. The object's 3-D centre is estimated along the ray
through that pixel: from the measured depth there (surface depth plus the matched template's
depth offset from the centre to that surface point), or without depth from the box size and the
matched template's metric extent. Each detection is matched twice: once at a first distance
guess, once at the refined centre. The patch is cut after the virtual rotation ``Rc`` that puts
the centre on the optical axis (as the templates see their object), so the rotation in the
image is ``Rc^T R_template``.
"""
from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from tripose.augment.inplane import rotate_patches
from tripose.data.crop import box_window, check_crop, cut_box
from tripose.data.edge_cache import cached_edge_templates
from tripose.data.patches import InputFormat, extract
from tripose.data.samples import SampleSet
from tripose.data.view import View
from tripose.geometry.camera import as_intrinsics, ray_to_axis_rotation, translation_from_template
from tripose.geometry.quaternion import matrix_to_quaternion, quaternion_to_matrix, rotate_pose
from tripose.refine.colour import ColourImage
from tripose.refine.depth import refine_depth
from tripose.refine.model import RefineModel
from tripose.refine.refiner import Hypothesis, PoseRefiner, check_mode, expand
from tripose.retrieval.aspect import box_log_aspect, rolled_mask_shapes
from tripose.retrieval.embed import embed
from tripose.retrieval.index import Index
from tripose.retrieval.match import Matches, match, merge_rolled
from tripose.retrieval.verify import response_maps, verify

#: How far, as a factor either way, a measured depth may lie outside the run's training distances
#: before it is refused. Unit mistakes are factors of 10 and more (millimetres read as metres 1000,
#: centimetres 100, BigBIRD's 0.1 mm 10^4), while a scene the run can describe is within a factor
#: of 2 or 3 of its training distance: 5x farther, an object covers 1/25 of the pixels it had in
#: training, and 5x nearer, the 0.4 m cube of a 0.6 m run no longer fits in front of the camera.
DEPTH_FACTOR = 5.0
#: The same for a distance from a box's size (no depth): looser, since a small box (a distant or
#: partly seen object, a detector's false positive) honestly puts an object several times beyond
#: the templates, while a box or K in other units (normalised coordinates, a focal length in
#: millimetres) puts it 100 times and more off.
BOX_FACTOR = 20.0
#: How far K's principal point may lie from the image centre, as a fraction of the image's side,
#: before a warning: calibrated cameras are within a few percent (LineMOD 1.6%); a transposed
#: 640x480 image moves it 18% (85 px of 480), a K of another resolution more.
PRINCIPAL_POINT_TOL = 0.15
#: Answers kept per detection unless the caller asks for other: the run's ``retrieval.k``, at
#: least this many (the best and its alternatives, from which refinement draws its hypotheses).
MIN_K = 5
#: ``refine=auto``: the refinement used without depth and with it (measured on LM-O's tune crops
#: and rendered RGB-D scenes: docs/refinement.md).
AUTO_REFINE = {"colour": "colour", "depth": "depth"}


def _network(config: dict) -> nn.Module:
    """A descriptor network of a saved config (its ``_target_`` a class of :mod:`tripose.models`,
    so that a model file cannot name any other callable)."""
    from hydra.utils import instantiate

    target = config.get("_target_") if isinstance(config, dict) else None
    if not isinstance(target, str) or not target.startswith("tripose.models."):
        raise TypeError(f"network config with _target_ {target!r} (not a tripose.models class)")
    return instantiate(config)


class PredictorWarning(UserWarning):
    """An input the Predictor accepts but whose answer may not be what the caller meant (the CLI
    prints these on stderr)."""


@dataclass
class Prediction:
    """One detection's answer.

    Attributes:
        obj: object index; name: its name.
        quaternion: (w, x, y, z), object to camera (OpenCV camera frame).
        R: (3, 3) rotation matrix of ``quaternion``; t: (3,) object centre in the camera, metres.
        distance: squared descriptor distance to the best template (lower = more confident).
        alternatives: the other top-k answers, each a dict with obj, name, quaternion, distance.
        refined: whether the pose was refined against the image (:mod:`tripose.refine`); then
            ``score`` is the refinement's (higher = better, :class:`tripose.refine.refiner.Refined`)
            and ``coarse`` retrieval's own answer before it (obj, name, quaternion, R, t).
    """

    obj: int
    name: str
    quaternion: list[float]
    R: list[list[float]]
    t: list[float]
    distance: float
    alternatives: list[dict] = field(default_factory=list)
    refined: bool = False
    score: float | None = None
    coarse: dict | None = None

    def to_dict(self) -> dict:
        out = {"obj": self.obj, "name": self.name, "quaternion": self.quaternion, "R": self.R, "t": self.t,
               "distance": self.distance, "refined": self.refined, "alternatives": self.alternatives}
        if self.refined:
            out.update(score=self.score, coarse=self.coarse)
        return out


@dataclass
class TemplatePoses:
    """What matching reads of the templates once they are embedded: a loaded Predictor's ``db``
    (:meth:`Predictor.load`; one made from a run keeps the whole :class:`SampleSet`).

    Attributes:
        obj: (N,) object index; q: (N, 4) rotation (w, x, y, z); centre: (N, 3) object centre in
            the template's camera, metres (None: centre crops); focal: (N,) the template camera's
            focal length, patch pixels (None: centre crops).
    """

    obj: torch.Tensor
    q: torch.Tensor
    centre: torch.Tensor | None = None
    focal: torch.Tensor | None = None

    def __len__(self) -> int:
        return len(self.obj)


def template_boxes(db: SampleSet, cube: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Each template's object box, in metres at the object centre's depth (a patch pixel spans
    cube / S there): (N,) extent (the box's larger side) and (N, 2) offset of the box centre
    from the object centre's projection (the patch centre), x right and y down."""
    m = db.mask[:, 0]
    s = m.shape[-1]
    idx = torch.arange(s)

    def bounds(a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:  # (N, S) occupancy -> lo, hi
        return torch.where(a, idx, s).amin(1), torch.where(a, idx, -1).amax(1)

    (y0, y1), (x0, x1) = bounds(m.any(dim=2)), bounds(m.any(dim=1))
    empty = x1 < 0
    extent = torch.maximum(x1 - x0 + 1, y1 - y0 + 1).clamp(min=1).float() * cube / s
    centre = torch.stack([(x0 + x1).float() / 2, (y0 + y1).float() / 2], 1) - (s - 1) / 2
    offset = torch.where(empty[:, None], torch.zeros(()), centre * cube / s)
    return extent, offset


class Predictor:
    """Matches image patches against a trained run's templates.

    Args:
        net: the descriptor network (eval mode).
        fmt: the run's input format (channels, colour normalisation, cube).
        db: the template set S_db (patches, objects, rotations).
        names: object names, by index.
        size: patch side in pixels.
        k: answers kept per detection (the best and k - 1 alternatives).
        refine: refine the rotation from the top-k neighbours (:func:`tripose.retrieval.match.match`).
        bf16: CPU bfloat16 autocast, as the run was trained.
        backend, kind: the retrieval index (:class:`tripose.retrieval.index.Index`).
        index: the templates' index when the caller has already embedded them with ``net``
            (``tripose.evaluate``); built here otherwise.
        crop: how the run's templates were cut (``data.crop``): ``box`` cuts each detection on its
            box in one pass (:mod:`tripose.data.crop`), ``centre`` searches for the 3D centre.
        box_scale: a box crop's window side over the box's larger side (``patch.box_scale``).
        vote: the top-k vote for the object (``retrieval.vote``).
        aspect_tol: the box-shape gate (``retrieval.aspect_tol``): with a detection box, templates
            whose silhouette box's ``log(w/h)`` differs by more are not candidates; None: off.
        inplane_tta: in-plane test variants, degrees (``retrieval.inplane_tta``; box crops): each
            box's crop is also matched rolled by these angles and the most confident variant
            answers, its rotation and the template's centre offset rolled back.
        verify, verify_k, verify_rolls, verify_shift: the gradient verification
            (``retrieval.verify``; box crops): the nearest ``verify_k`` templates, each also rolled
            by ``verify_rolls`` degrees and shifted by up to ``verify_shift`` pixels, are re-ranked
            by their edges against the crop's (:mod:`tripose.retrieval.verify`).
        cache_dir: where the verification's template features are cached (``paths.cache_dir``;
            None: computed at every start, about 10 s for LM-O).
        device: where the network runs: ``auto`` (a GPU if torch sees one), ``cpu``, ``cuda``
            (:func:`tripose.run.runtime.resolve_device`); cutting and the search stay on the CPU.
        distance_jitter: the +- fraction of the views' distance the run's training and test views
            were rendered at (``data.distance_jitter``): with the templates' distances, the run's
            training distances, against which a measured depth or an estimated distance far
            outside is refused (:data:`DEPTH_FACTOR`, :data:`BOX_FACTOR`).
        meshes: per object index, its mesh (metres, the object frame of the poses; None: none),
            for refinement and for drawings.
        pose_refine: how each pose is refined against the image (:data:`tripose.refine.refiner.MODES`):
            ``colour``, ``depth`` (ICP against the depth image after the colour step; needs depth),
            ``none``, or ``auto`` (:data:`AUTO_REFINE`: what measurably helps, by the input).
        hypotheses: retrieval's answers refined per detection (the best and its nearest
            alternatives of the same object: refinement keeps retrieval's object), the best also
            rolled in-plane by each of ``rolls`` degrees (none by default: on LM-O's tune frames,
            acc_10 0.489 and acc_20 0.815 without them against 0.485 and 0.804 with +-15 deg, in a
            fifth less time; docs/refinement.md).
    """

    def __init__(
        self, net: nn.Module, fmt: InputFormat, db: SampleSet, names: Sequence[str], size: int, k: int = 5,
        refine: bool = False, bf16: bool = False, backend: str = "auto", kind: str = "flat", index: Index | None = None,
        crop: str = "centre", box_scale: float = 1.2, vote: bool = False, device: str = "cpu",
        aspect_tol: float | None = None, inplane_tta: Sequence[float] = (), verify: str | None = None,
        verify_k: int = 50, verify_rolls: Sequence[float] = (-10.0, -5.0, 5.0, 10.0), verify_shift: int = 1,
        cache_dir: str | None = None, distance_jitter: float = 0.1, meshes: Sequence | None = None,
        pose_refine: str = "none", hypotheses: int = 3, rolls: Sequence[float] = (),
    ) -> None:
        from tripose.run.runtime import resolve_device

        if pose_refine != "auto":
            check_mode(pose_refine)
        if pose_refine != "none" and meshes is None:
            raise ValueError(f"refine={pose_refine} needs the objects' meshes: give meshes=, or refine=none")
        self.meshes = None if meshes is None else list(meshes)
        self.pose_refine, self.hypotheses, self.rolls = pose_refine, max(1, int(hypotheses)), tuple(float(a) for a in rolls)
        self._refiner: PoseRefiner | None = None
        self.refine_seconds = 0.0  # spent refining, over this Predictor's life (the benchmarks' split)
        # Set by from_run (and load): what save() writes beside the state (None: unknown here).
        self.network_configs: list[dict] | None = None
        self.symmetries: list[torch.Tensor] | None = None
        self.source: dict | None = None
        # The objects' dataset ids (BOP obj_id; 1..N where the source has none) and (N, 3) where
        # each one's source model has its origin in the mesh frame of the poses, metres (the meshes
        # were centred on their box for rendering): BOP results give t - R @ origins[obj].
        self.obj_ids: list[int] = list(range(1, len(names) + 1))
        self.origins = np.zeros((len(names), 3))

        check_crop(crop)
        if crop == "box" and (db.centre is None or db.focal is None):
            raise ValueError("box crops need each template's centre and focal length (templates cut by an older "
                             "tripose: delete the run's template cache to render them again)")
        self.crop, self.box_scale, self.vote = crop, float(box_scale), vote
        self.aspect_tol = None if aspect_tol is None else float(aspect_tol)
        self.db_aspect = db.box_aspect() if aspect_tol is not None else None
        self.inplane_tta = tuple(float(a) for a in inplane_tta)
        # Per variant, the templates' boxes rolled back by its angle (what the detector saw): their
        # shapes for the gate, their sizes for the distance (a box crop is scaled by the box).
        rolled = rolled_mask_shapes(db.object_mask(), self.inplane_tta)
        self.db_aspect_rolled = [a if aspect_tol is not None else None for a, _ in rolled]
        self.db_scale_rolled = [g for _, g in rolled]
        self.verify, self.verify_k, self.edges = verify, int(verify_k), None
        if verify is not None:
            if crop != "box":
                raise ValueError(f"retrieval.verify={verify} in the Predictor needs box crops (data.crop=box), not {crop}")
            self.edges = cached_edge_templates(db.rgb, db.object_mask(), verify_rolls, verify_shift, cache_dir)
            # Per verification roll a, the templates' box growth when rolled by a (a rolled
            # template answers; the crop's scale follows its box, as for the in-plane variants).
            angles = [a for a in self.edges.rolls.tolist() if a]
            self.verify_grow = dict(zip(angles, (g for _, g in rolled_mask_shapes(db.object_mask(), [-np.degrees(a) for a in angles]))))
        self.device = resolve_device(device)
        self.net, self.fmt, self.db, self.names, self.size = net.eval().to(self.device), fmt, db, list(names), size
        self.k, self.refine, self.bf16 = max(1, k), refine, bf16
        self.cube = fmt.cube
        self.index_backend = backend  # as asked ("auto": faiss where it is installed), for save()
        if index is None:
            x = [fmt(db.rgb[i: i + 512].float() / 255, db.depth[i: i + 512].float()) for i in range(0, len(db), 512)]
            index = Index(embed(self.net, x, bf16), backend, kind)
        if len(index) != len(db):
            raise ValueError(f"the index holds {len(index)} descriptors for {len(db)} templates")
        self.index = index
        self.extents, self.box_offset = template_boxes(db, self.cube)
        # Depth offset from the object's centre to its surface at the patch's centre pixel, per template.
        s = size // 2
        centre_depth = db.depth[:, 0, s - 1: s + 1, s - 1: s + 1].float().mean(dim=(1, 2))
        self.surface_offset = torch.where(centre_depth < 1.0, (centre_depth - 0.5) * self.cube, torch.zeros(()))
        # The run's training distances (metres): its templates' centres, widened by the views'
        # jitter; None for templates stored without their centres (then only the cube's near
        # limit is checked).
        j = float(distance_jitter)
        zc = db.centre[:, 2] if db.centre is not None and len(db) else None
        self.distances = None if zc is None else (float(zc.min()) * (1 - j), float(zc.max()) * (1 + j))
        self._warned: set[str] = set()  # the once-per-instance warnings given

    @classmethod
    def from_run(cls, run_dir: str | Path, ckpt: str = "best", overrides: Sequence[str] = (), k: int | None = None,
                 refine: bool | None = None, device: str = "auto", ensemble: Sequence[str | Path] = (),
                 pose_refine: str | None = None) -> "Predictor":
        """Loads a run (config, checkpoint weights) and prepares its templates (cached renders).

        Detections are matched as the run's test was (its ``retrieval`` group: ``k``, ``refine``,
        ``vote``, ``aspect_tol``, ``inplane_tta``); ``k`` and ``refine`` given here replace the
        run's (``k`` is at least 5 by default, for the alternatives).

        A run trained with ``members=K`` brings its members; ``ensemble``: other trained runs (e.g.
        other seeds) whose best checkpoints' descriptors join too
        (:func:`tripose.run.folders.load_ensemble`); each query then runs every network.
        ``pose_refine``: how poses are refined against the image (the class's argument; default
        the run's ``retrieval.pose_refine``); the objects' meshes come from the run's data source.
        """
        from tripose.data.bop import BopObjects
        from tripose.run.builders import build_datamodule, retrieval_settings
        from tripose.run.folders import (
            compose_run,
            cpu_bf16,
            find_checkpoint,
            load_ensemble,
            network_configs,
        )
        from tripose.run.members import run_members

        ckpt_path = find_checkpoint(run_dir, ckpt)
        cfg = compose_run(run_dir, list(overrides))
        dm = build_datamodule(cfg)
        dm.setup("predict")
        members = [*run_members(run_dir), *ensemble]
        r = cfg.retrieval
        k = max(int(r.k), MIN_K) if k is None else k
        refine = bool(r.refine) if refine is None else refine
        tol = r.get("aspect_tol")
        s = retrieval_settings(cfg)  # the verification's keys with their defaults
        p = cls(load_ensemble(cfg, ckpt_path, members), dm.fmt, dm.sets["db"], dm.names, int(cfg.patch.size), k, refine, cpu_bf16(cfg),
                   r.backend, r.kind, crop=dm.patch.crop, box_scale=dm.patch.box_scale,
                   vote=bool(r.get("vote", False)), device=device, aspect_tol=None if tol is None else float(tol),
                   inplane_tta=tuple(r.get("inplane_tta") or ()), verify=s.verify,
                   verify_k=s.verify_k, verify_rolls=s.verify_rolls, verify_shift=s.verify_shift, cache_dir=dm.cache_dir,
                   distance_jitter=float(cfg.data.get("distance_jitter", 0.1)), meshes=dm.objects.meshes(),
                   pose_refine=str(r.get("pose_refine", "auto")) if pose_refine is None else pose_refine)
        # What save() needs beyond the Predictor's own state: how to build its networks again,
        # and what a user of the model file may want to know of its objects and origin.
        p.network_configs = network_configs(cfg, members)
        if isinstance(dm.objects, BopObjects):
            p.obj_ids = [int(o) for o in dm.objects.obj_ids]
            p.origins = np.stack([dm.objects.centre(o) for o in p.obj_ids]).astype(np.float64)
        p.symmetries = [torch.as_tensor(np.asarray(x, np.float32)) for x in dm.symmetries] if dm.symmetries else None
        p.source = {"run": Path(run_dir).name, "checkpoint": ckpt_path.name, "data": str(cfg.data.name)}
        return p

    # --- the model file -------------------------------------------------------------------------
    def save(self, path: str | Path) -> int:
        """Writes this Predictor as one model file (:mod:`tripose.data.model_file`), atomically; returns
        its size in bytes. :meth:`load` gives back a Predictor that answers as this one does,
        without the run folder, the training data or a renderer.

        It holds the networks (their configs and weights), the templates as matching reads them
        (descriptors, poses, box geometry, the verification's edge features), the objects' names,
        symmetries, meshes and refinement models, and every setting of :meth:`predict`.
        Only a Predictor made by :meth:`from_run` (or :meth:`load`) knows its networks' configs.
        """
        from tripose import __version__
        from tripose.data.model_file import write_model

        if self.network_configs is None:
            raise ValueError("save() needs the networks' configs, which only Predictor.from_run knows: "
                             "make the Predictor with Predictor.from_run(<run>) (or tripose-export run_dir=<run>)")
        net = self.net.to("cpu")
        try:
            weights = {k: v.detach().clone() for k, v in net.state_dict().items()}
        finally:
            self.net.to(self.device)
        db = self.db
        models = self.refiner.models if self.meshes is not None else None
        payload = {
            "networks": {"configs": self.network_configs, "weights": weights},
            "input": {"channels": list(self.fmt.channels), "rgb_norm": self.fmt.rgb_norm, "cube": float(self.fmt.cube),
                      "size": int(self.size), "crop": self.crop, "box_scale": float(self.box_scale)},
            "retrieval": {"k": int(self.k), "refine": bool(self.refine), "bf16": bool(self.bf16),
                          "backend": self.index_backend, "kind": self.index.kind, "vote": bool(self.vote),
                          "aspect_tol": self.aspect_tol, "inplane_tta": list(self.inplane_tta),
                          "verify": self.verify, "verify_k": int(self.verify_k), "pose_refine": self.pose_refine,
                          "hypotheses": int(self.hypotheses), "rolls": list(self.rolls)},
            "templates": {
                "obj": db.obj.clone(), "q": db.q.clone(),
                "centre": None if db.centre is None else db.centre.clone(),
                "focal": None if db.focal is None else db.focal.clone(),
                "descriptors": self.index.db.clone(), "extents": self.extents, "box_offset": self.box_offset,
                "surface_offset": self.surface_offset, "aspect": self.db_aspect, "aspect_rolled": self.db_aspect_rolled,
                "scale_rolled": self.db_scale_rolled,
                "distances": None if self.distances is None else list(self.distances),
                "edges": None if self.edges is None else {
                    **{k: torch.from_numpy(v) for k, v in self.edges.to_arrays().items()}, "shift": int(self.edges.shift),
                    "grow_angles": list(self.verify_grow), "grow": list(self.verify_grow.values())},
            },
            "objects": {
                "names": list(self.names),
                "ids": list(self.obj_ids),
                "origins": torch.from_numpy(np.asarray(self.origins, np.float64)),
                "symmetries": self.symmetries,
                "meshes": None if self.meshes is None else [
                    None if m is None else {"vertices": torch.as_tensor(np.asarray(m.vertices, np.float32)),
                                            "faces": torch.as_tensor(np.asarray(m.faces, np.int32))} for m in self.meshes],
                "refine_models": None if models is None else [
                    None if m is None else {"points": torch.from_numpy(m.points), "normals": torch.from_numpy(m.normals),
                                            "spacing": m.spacing, "diameter": m.diameter} for m in models],
            },
            "source": self.source,
        }
        return write_model(path, payload, tripose=__version__, objects=len(self.names), templates=len(db),
                           source=self.source)

    @classmethod
    def load(cls, path: str | Path, device: str = "auto", pose_refine: str | None = None,
             k: int | None = None) -> "Predictor":
        """The Predictor saved in a model file (:meth:`save`, ``tripose-export``): no run folder,
        training data or renderer is read. ``pose_refine`` replaces the saved refinement
        (``colour``, ``depth``, ``none``, ``auto``), ``k`` the answers kept per detection.

        Raises:
            FileNotFoundError: no file at ``path``.
            tripose.data.model_file.ModelFileError: not a model file, another format version, truncated
                or corrupt, or a payload without what a Predictor needs (the message names the key).
        """
        from tripose.data.model_file import ModelFileError, read_model

        _, f = read_model(path)
        try:
            p = cls._from_payload(f, device, pose_refine)
            if k is not None:
                p.k = max(1, int(k))
            return p
        except (KeyError, TypeError, IndexError) as e:
            raise ModelFileError(f"{path}: the model file lacks or garbles {e} (a file of another tripose? "
                                 "export it again)") from None

    @classmethod
    def _from_payload(cls, f: dict, device: str, pose_refine: str | None) -> "Predictor":
        import trimesh

        from tripose.models.ensemble import DescriptorEnsemble
        from tripose.retrieval.verify import EdgeTemplates
        from tripose.run.runtime import resolve_device

        nets = [_network(c) for c in f["networks"]["configs"]]
        net = nets[0] if len(nets) == 1 else DescriptorEnsemble(nets)
        net.load_state_dict(f["networks"]["weights"])
        inp, r, t, o = f["input"], f["retrieval"], f["templates"], f["objects"]
        p = cls.__new__(cls)
        p.device = resolve_device(device)
        p.net = net.eval().to(p.device)
        p.fmt = InputFormat(tuple(inp["channels"]), inp["rgb_norm"], float(inp["cube"]))
        p.cube, p.size, p.crop, p.box_scale = p.fmt.cube, int(inp["size"]), inp["crop"], float(inp["box_scale"])
        p.k, p.refine, p.bf16, p.vote = int(r["k"]), bool(r["refine"]), bool(r["bf16"]), bool(r["vote"])
        p.aspect_tol, p.inplane_tta = r["aspect_tol"], tuple(r["inplane_tta"])
        p.verify, p.verify_k = r["verify"], int(r["verify_k"])
        mode = r["pose_refine"] if pose_refine is None else pose_refine
        if mode != "auto":
            check_mode(mode)
        p.pose_refine, p.hypotheses, p.rolls = mode, int(r["hypotheses"]), tuple(r["rolls"])
        p.db = TemplatePoses(t["obj"], t["q"], t["centre"], t["focal"])
        p.index_backend = r["backend"]
        p.index = Index(t["descriptors"], r["backend"], r["kind"])
        p.extents, p.box_offset, p.surface_offset = t["extents"], t["box_offset"], t["surface_offset"]
        p.db_aspect, p.db_aspect_rolled, p.db_scale_rolled = t["aspect"], list(t["aspect_rolled"]), list(t["scale_rolled"])
        p.distances = None if t["distances"] is None else tuple(t["distances"])
        e = t["edges"]
        p.edges = None if e is None else EdgeTemplates.from_arrays({k: e[k].numpy() for k in ("rolls", "positions", "valid")},
                                                                     int(e["shift"]))
        if e is not None:
            p.verify_grow = dict(zip(e["grow_angles"], e["grow"]))
        p.names = list(o["names"])
        p.obj_ids, p.origins = [int(i) for i in o["ids"]], o["origins"].numpy()
        p.meshes = None if o["meshes"] is None else [
            None if m is None else trimesh.Trimesh(m["vertices"].numpy().astype(np.float64), m["faces"].numpy(), process=False)
            for m in o["meshes"]]
        if mode != "none" and p.meshes is None:
            raise ValueError(f"refine={mode}: the model file holds no meshes; load it with pose_refine='none'")
        models = o["refine_models"]
        p._refiner = None if models is None else PoseRefiner(
            [None if m is None else RefineModel(m["points"].numpy(), m["normals"].numpy(), float(m["spacing"]), float(m["diameter"]))
             for m in models], refine_depth, names=p.names)
        p.refine_seconds = 0.0
        p.network_configs, p.symmetries, p.source = list(f["networks"]["configs"]), o["symmetries"], f["source"]
        p._warned = set()
        return p

    # --- batched core -------------------------------------------------------------------------
    def describe(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, S, S) network inputs -> (B, D) descriptors."""
        return embed(self.net, [x[i: i + 512] for i in range(0, len(x), 512)], self.bf16)

    def match_inputs(self, x: torch.Tensor, k: int | None = None, boxes: Sequence[Sequence[float]] | None = None,
                     db_aspect: torch.Tensor | None = None, rgb: torch.Tensor | None = None) -> Matches:
        """Matches (B, C, S, S) prepared inputs; rotations in the patch's on-axis frame. ``boxes``:
        the B detection boxes [x, y, w, h], for the box-shape gate (``aspect_tol``), against the
        templates' shapes (``db_aspect``: rolled ones for a rolled variant; default their own).
        ``rgb``: the (B, 3, S, S) crops' colour in [0, 1], which the verification needs."""
        gate = None
        if self.aspect_tol is not None and boxes is not None:
            shapes = self.db_aspect if db_aspect is None else db_aspect
            gate = (box_log_aspect(boxes).repeat_interleave(len(x) // len(boxes)), shapes)
        if self.edges is None:
            return match(self.index, self.db.obj, self.db.q, self.describe(x), k or self.k, self.refine, vote=self.vote,
                         aspect=gate, aspect_tol=self.aspect_tol)
        if rgb is None:
            raise ValueError("retrieval.verify needs the crops' colour: pass rgb to match_inputs")
        m = match(self.index, self.db.obj, self.db.q, self.describe(x), max(k or self.k, self.verify_k),
                  aspect=gate, aspect_tol=self.aspect_tol)
        return verify(m, self.db.obj, self.db.q, self.edges, response_maps(rgb), keep=k or self.k)

    # --- images -------------------------------------------------------------------------------
    def _check(self, rgb: np.ndarray, K: np.ndarray | Sequence,
               depth: np.ndarray | None) -> tuple[np.ndarray, np.ndarray | None]:
        """The checked inputs of :meth:`predict`: (3, 3) float64 K, and depth as (H, W) float32
        metres with anything not a positive number read as missing (or None)."""
        rgb = np.asarray(rgb)
        if rgb.ndim == 2 or (rgb.ndim == 3 and rgb.shape[2] == 1):
            raise ValueError(f"rgb is a {rgb.shape} grayscale image: grayscale is not supported, tripose needs the "
                             "(H, W, 3) colour RGB image the camera gave")
        if rgb.ndim == 3 and rgb.shape[2] == 4:
            raise ValueError(f"rgb is {rgb.shape}, RGBA: pass rgb[..., :3], an (H, W, 3) RGB image (transparent pixels "
                             "then keep their stored colour)")
        if rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError(f"rgb must be an (H, W, 3) image, got shape {rgb.shape}")
        if rgb.dtype != np.uint8:
            raise ValueError(f"rgb must be uint8 (0..255, RGB order), got {rgb.dtype}")
        K = as_intrinsics(K)
        h, w = rgb.shape[:2]
        cx, cy = K[0, 2], K[1, 2]
        if not (0 < cx < w and 0 < cy < h):
            raise ValueError(f"K's principal point ({cx:.1f}, {cy:.1f}) lies outside the {w}x{h} image: "
                             "the image is not the size K was calibrated for")
        if K[0, 0] < w / 20 or K[1, 1] < h / 20:
            # Over 168 degrees across the image: past what a pinhole K describes, and what a K
            # normalised by the image size (fx about 1) or a focal length in millimetres gives.
            raise ValueError(f"K's focal lengths fx={K[0, 0]:g}, fy={K[1, 1]:g} are under 1/20 of the {w}x{h} image's sides "
                             "(a field of view over 168 degrees): is K normalised by the image size, or in millimetres? "
                             "give it in pixels")
        if abs(cx - w / 2) > PRINCIPAL_POINT_TOL * w or abs(cy - h / 2) > PRINCIPAL_POINT_TOL * h:
            # A warning, not an error: a crop of a larger image legitimately moves it.
            warnings.warn(f"K's principal point (cx, cy) = ({cx:.1f}, {cy:.1f}) is far from the centre ({w / 2:g}, {h / 2:g}) "
                          f"of the {w}x{h} image: is the image transposed (width and height swapped) or resized, or K "
                          "that of another resolution? (a crop of a larger image is fine)", PredictorWarning, stacklevel=3)
        if depth is not None:
            depth = np.asarray(depth, np.float32)
            if depth.shape != (h, w):
                raise ValueError(f"depth is {depth.shape[::-1][:2]} but the image is {w}x{h}")
            if not np.isfinite(depth).all() or (depth < 0).any():
                depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32)
        if self.fmt.needs_depth and depth is None:
            raise ValueError(f"the run's channels {list(self.fmt.channels)} need a depth image (metres); for a colour-only "
                             "model, train a colour run with patch.channels=[rgb] (tripose-train ... patch.channels=[rgb])")
        if depth is not None and self.depth_unused:
            if "depth" not in self._warned:
                self._warned.add("depth")
                warnings.warn(f"the run's channels {list(self.fmt.channels)} use no depth: the depth image is not used; the "
                              "pose's translation comes from the box size and the matched template's distance (an RGB-D "
                              "run, patch.channels=[rgb,depth], uses depth)", PredictorWarning, stacklevel=3)
            depth = None  # what the answer comes from: no depth at all, nor its checks
        return K, depth

    @property
    def depth_unused(self) -> bool:
        """Whether a depth image changes nothing: colour channels cut on the box (``_boxes`` only
        seeds the cut's distance with it, and colour patches do not depend on that distance), the
        translation then following from the box and the template, and no refinement against the
        depth (``pose_refine`` none or colour; ``auto`` and ``depth`` refine a colour run's poses
        with ICP against it). A colour run cut on the centre (``data.crop=centre``) does use depth,
        for the distance."""
        return not self.fmt.needs_depth and self.crop == "box" and self.pose_refine in ("none", "colour")

    # --- distances ----------------------------------------------------------------------------
    def _check_distance(self, z: float, what: str, factor: float, hint: str, near: float = 0.0) -> None:
        """Refuses a distance ``z`` (metres): one at most ``near`` (the cube's near half, which a
        centre crop cannot cut), or one more than ``factor`` times outside the run's training
        distances. ``what`` says where ``z`` came from, ``hint`` the likely cause."""
        span = "" if self.distances is None else f"{self.distances[0]:.2f}-{self.distances[1]:.2f} m"
        if z <= near:
            raise ValueError(f"{what}: inside the near half of the run's {self.cube:g} m cube (patch.cube), nearer than its "
                             f"patches can frame (the run's training distances: {span or 'unknown'}): {hint}")
        if self._outside(z, factor):
            raise ValueError(f"{what}: far outside the run's training distances ({span}): {hint}")

    def _outside(self, z: float, factor: float) -> bool:
        """Whether ``z`` (metres) lies more than ``factor`` times outside the training distances."""
        return self.distances is not None and not self.distances[0] / factor <= z <= self.distances[1] * factor

    def _depth_hint(self, z: float) -> str:
        """The likely cause of a measured depth ``z`` (metres) far from the training distances:
        the unit that brings it nearest them, when one brings it within their range."""
        generic = "is the depth in metres? give depth_scale=<metres per stored unit> (CLI) or depth in metres (API)"
        if self.distances is None or z <= 0:
            return generic
        mid = math.sqrt(self.distances[0] * self.distances[1])
        units = ((1e-3, "is the depth in millimetres? give depth_scale=0.001 (CLI) or depth in metres (API)"),
                 (1e-4, "is the depth in tenths of a millimetre? give depth_scale=0.0001 (CLI) or depth in metres (API)"),
                 (1e-2, "is the depth in centimetres? give depth_scale=0.01 (CLI) or depth in metres (API)"),
                 (1e3, "is the depth divided by 1000 once too often (a scale applied to depth already in metres)? give "
                       "depth_scale=<metres per stored unit> (CLI: 0.001 for millimetres) or depth in metres (API)"))
        scale, hint = min(units, key=lambda u: abs(math.log(z * u[0] / mid)))
        return hint if abs(math.log(z * scale / mid)) < math.log(DEPTH_FACTOR) else generic

    def _check_depth(self, depth: np.ndarray, box: Sequence[float] | None, centre: tuple[float, float]) -> None:
        """Refuses a detection's measured depth far outside the run's training distances: the
        median of the valid depth in its box (or in 7x7 pixels around its centre pixel)."""
        if box is not None:
            x, y, bw, bh = box
            win = depth[max(0, int(y)): max(0, int(math.ceil(y + bh))), max(0, int(x)): max(0, int(math.ceil(x + bw)))]
            where = f"in bbox {_shown(box)}"
        else:
            u, v = int(centre[0]), int(centre[1])
            win, where = depth[max(0, v - 3): v + 4, max(0, u - 3): u + 4], f"around center ({u}, {v})"
        win = win[win > 0]
        if win.size:
            z = float(np.median(win))
            self._check_distance(z, f"depth median {z:.3g} m {where}", DEPTH_FACTOR, self._depth_hint(z))

    @staticmethod
    def _box_hint(K: np.ndarray) -> str:
        return (f"are the box [x, y, width, height] in this image's pixels and K (fx={K[0, 0]:g}, fy={K[1, 1]:g}) this "
                "image's intrinsics in pixels (not normalised, not of another resolution)?")

    def _cut(self, view: View, X: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
        Rc = ray_to_axis_rotation(X)
        p = extract(view, X, self.cube, self.size, rotate=Rc)
        x = self.fmt(torch.from_numpy(p.rgb)[None], torch.from_numpy(p.depth)[None])
        return x, Rc

    def predict(
        self, rgb: np.ndarray, K: np.ndarray | Sequence, bbox: Sequence[float] | Sequence[Sequence[float]] | None = None,
        center: Sequence[float] | Sequence[Sequence[float]] | None = None, depth: np.ndarray | None = None,
    ) -> Prediction | list[Prediction]:
        """Identity and 6D pose of one detection, or of each of several.

        Args:
            rgb: (H, W, 3) uint8 image, RGB order. A BGR array (OpenCV's ``cv2.imread`` order)
                gives wrong answers without an error: convert it first
                (``cv2.cvtColor(img, cv2.COLOR_BGR2RGB)``). Grayscale (H, W) and RGBA (H, W, 4)
                are refused.
            K: intrinsics of that image: a (3, 3) matrix, [fx, fy, cx, cy], or the matrix's 9
                entries row by row (:func:`tripose.geometry.camera.as_intrinsics`).
            bbox: [x, y, width, height] in pixels (not corners), or a list of them. A box
                running a little past the border is clipped to the image; one with less than
                half of its area inside is refused.
            center: [u, v] object centre pixel(s), instead of or besides ``bbox``.
            depth: optional (H, W) depth in metres (0 = missing); needed when the run uses depth,
                unused (with a warning) by a colour run cut on the box.

        Returns:
            A :class:`Prediction` for one detection, a list for a list.

        Raises:
            ValueError: for inputs that cannot be right (see :meth:`_check`, :meth:`_clip_box`),
                among them a depth or a box-size distance far outside the run's training
                distances (:data:`DEPTH_FACTOR`, :data:`BOX_FACTOR`: depth in millimetres, a box
                or K in other units).

        Warns:
            PredictorWarning: K's principal point far from the image centre; depth given to a
                run that does not use it (once per Predictor).
        """
        K, depth = self._check(rgb, K, depth)
        h, w = rgb.shape[:2]
        many = (bbox is not None and len(bbox) > 0 and isinstance(bbox[0], (list, tuple, np.ndarray))) or (
            center is not None and len(center) > 0 and isinstance(center[0], (list, tuple, np.ndarray)))
        boxes = list(bbox) if many and bbox is not None else ([bbox] if bbox is not None else None)
        centres = list(center) if many and center is not None else ([center] if center is not None else None)
        n = len(boxes) if boxes is not None else len(centres) if centres is not None else 0
        if n == 0:
            raise ValueError("predict needs a bbox=[x, y, w, h] or a center=[u, v] per detection")
        if boxes is not None and centres is not None and len(boxes) != len(centres):
            raise ValueError(f"{len(boxes)} boxes but {len(centres)} centres")
        view = View(rgb=rgb, depth=depth if depth is not None else np.zeros((h, w), np.float32),
                    mask=np.ones((h, w), bool), K=K, R=np.eye(3), t=np.zeros(3))
        if self.crop == "box" and boxes is not None and centres is None:
            out = self._boxes(view, K, [self._clip_box(b, w, h) for b in boxes], depth)  # one batch for the frame
        else:
            out = [self._one(view, K, None if boxes is None else boxes[i], None if centres is None else centres[i], depth)
                   for i in range(n)]
        mode = self.refine_mode(depth)
        if mode != "none":
            t0 = time.perf_counter()
            image = ColourImage(np.ascontiguousarray(rgb))  # quantised once for the frame's detections
            out = [self._refined(p, image, K, depth, mode) for p in out]
            self.refine_seconds += time.perf_counter() - t0
        return out if many else out[0]

    def refine_mode(self, depth: np.ndarray | None) -> str:
        """The refinement a detection gets: ``pose_refine``, ``auto`` resolved by whether depth was
        given (:data:`AUTO_REFINE`)."""
        if self.pose_refine == "auto":
            return AUTO_REFINE["depth" if depth is not None else "colour"]
        if self.pose_refine == "depth" and depth is None:
            raise ValueError("refine=depth needs a depth image: give depth=, or refine=colour")
        return self.pose_refine

    @property
    def refiner(self) -> PoseRefiner:
        """The objects' surface models, made at the first refinement (about 0.1 s an object)."""
        if self._refiner is None:
            if self.meshes is None:
                raise ValueError("refinement needs the objects' meshes (Predictor(meshes=...)); or refine=none")
            models = [None if m is None else RefineModel.from_mesh(m) for m in self.meshes]
            self._refiner = PoseRefiner(models, refine_depth, names=self.names)
        return self._refiner

    def _refined(self, p: Prediction, image: ColourImage, K: np.ndarray, depth: np.ndarray | None,
                 mode: str) -> Prediction:
        """``p`` with its pose refined: retrieval's best answer and its nearest alternatives of the
        same object (with the best's translation), the best also rolled in-plane by ``rolls``; the
        best refined hypothesis answers.

        Other objects' alternatives are not refined: the refined score tracks the error too weakly
        to overrule retrieval's object. Letting them compete lost 0.011 of classification on LM-O's
        tune crops (0.978 to 0.967) and 0.007 of acc_20 (docs/refinement.md)."""
        t = np.asarray(p.t, np.float64)
        hyps = [Hypothesis(p.obj, np.asarray(p.R, np.float64), t, 0)]
        same = [a for a in p.alternatives if int(a["obj"]) == p.obj]
        for j, a in enumerate(same[: self.hypotheses - 1]):
            hyps.append(Hypothesis(p.obj, quaternion_to_matrix(np.asarray(a["quaternion"], np.float64)), t, j + 1))
        hyps = expand(hyps, self.rolls)
        r = self.refiner.refine(image, K, hyps, depth, mode)
        if not np.isfinite(r.score):  # no hypothesis could be drawn in the image: retrieval's answer stands
            return p
        coarse = {"obj": p.obj, "name": p.name, "quaternion": p.quaternion, "R": p.R, "t": p.t}
        return Prediction(obj=r.obj, name=self.names[r.obj], quaternion=matrix_to_quaternion(r.R).tolist(),
                          R=r.R.tolist(), t=[float(c) for c in r.t], distance=p.distance, alternatives=p.alternatives,
                          refined=True, score=r.score, coarse=coarse)

    @staticmethod
    def _clip_box(box, w: int, h: int) -> list[float]:
        """The box [x, y, w, h] clipped to the image (amodal boxes and detectors run a little
        past its border); a box with no pixel inside, less than half of its area inside, or not
        four finite numbers, is refused."""
        try:
            x, y, bw, bh = (float(v) for v in box)
        except (TypeError, ValueError):
            raise ValueError(f"bbox {box!r} is not [x, y, w, h] in pixels") from None
        if not all(np.isfinite([x, y, bw, bh])) or bw <= 0 or bh <= 0:
            raise ValueError(f"bbox {list(box)} is not [x, y, w, h] with a positive width and height")
        x0, y0, x1, y1 = max(x, 0.0), max(y, 0.0), min(x + bw, float(w)), min(y + bh, float(h))
        if x1 <= x0 or y1 <= y0:
            raise ValueError(f"bbox {list(box)} has no pixel inside the {w}x{h} image (x, y, w, h in pixels)")
        inside = (x1 - x0) * (y1 - y0) / (bw * bh)
        if inside < 0.5:
            # Mostly outside is rarely an amodal box (those overhang by a truncated part) and
            # typically corners [x1, y1, x2, y2] read as a width and height, which overhang the
            # bottom right by x1, y1.
            raise ValueError(f"bbox [x, y, w, h] = {_shown(box)} lies mostly outside the {w}x{h} image ({inside:.0%} inside): "
                             "boxes are [x, y, width, height] in pixels; for corners [x1, y1, x2, y2] give "
                             "[x1, y1, x2 - x1, y2 - y1]")
        return [x0, y0, x1 - x0, y1 - y0]

    def _one(self, view: View, K: np.ndarray, box, centre, depth) -> Prediction:
        h, w = view.rgb.shape[:2]
        if box is not None:
            x, y, bw, bh = self._clip_box(box, w, h)
        if self.crop == "box":
            if box is None:
                raise ValueError("this run's patches are box crops (data.crop=box): give bbox=[x, y, w, h], not a centre")
            return self._boxes(view, K, [[x, y, bw, bh]], depth)[0]
        if centre is not None:
            u, v = (float(c) for c in centre)
            if not (0 <= u < w and 0 <= v < h):
                raise ValueError(f"center {list(centre)} is outside the {w}x{h} image")
        else:
            u, v = x + bw / 2, y + bh / 2
        if depth is not None:  # the units first: every estimate below builds on them
            self._check_depth(depth, None if box is None else [x, y, bw, bh], (u, v))
        Kinv = np.linalg.inv(K)
        u_box, v_box = (x + bw / 2, y + bh / 2) if box is not None else (u, v)
        extent_px = max(bw, bh) if box is not None else None
        # Where each centre estimate comes from, for the distance checks before each cut.
        by_depth = ("from the depth", DEPTH_FACTOR, "is the depth in metres (CLI: depth_scale=<metres per stored unit>), "
                    "and the object that near the camera?")
        by_box = (f"from the size of bbox {_shown([x, y, bw, bh])}" if box is not None else "", BOX_FACTOR, self._box_hint(K))

        def surface(u: float, v: float) -> float | None:
            if depth is None:
                return None
            r = max(2, int(0.1 * min(bw, bh))) if box is not None else 3
            win = depth[max(0, int(v) - r): int(v) + r + 1, max(0, int(u) - r): int(u) + r + 1]
            win = win[win > 0]
            return float(np.median(win)) if win.size else None

        z_s = surface(u, v)
        if z_s is None and box is None:
            raise ValueError(f"no valid depth around center ({u:.0f}, {v:.0f}) and no bbox: cannot estimate the distance")
        # First guess: the surface plus the templates' median centre-to-surface depth, or the
        # median template extent seen at the box size.
        ray = Kinv @ np.array([u, v, 1.0])
        if z_s is not None:
            z, source = z_s - float(self.surface_offset.median()), by_depth
        else:
            # A box alone says little about the distance of an unknown object: try the extents
            # of small to large templates and start from the most confident match (of those
            # guesses a patch can be cut at and that are not absurd; none: refused below).
            qs = torch.tensor([0.1, 0.3, 0.5, 0.7, 0.9], dtype=self.extents.dtype)
            zs = (K[0, 0] * torch.quantile(self.extents, qs) / extent_px).tolist()
            source = by_box
            fit = [zc for zc in zs if zc > self.cube / 2 and not self._outside(zc, BOX_FACTOR)]
            if fit:
                xin = torch.cat([self._cut(view, ray * zc)[0] for zc in fit])
                z = fit[int(self.match_inputs(xin, 1, None if box is None else [[x, y, bw, bh]]).distance.argmin())]
            else:
                z = zs[len(zs) // 2]
        X = ray * z
        answer = None
        for _ in range(4):
            what, factor, hint = source
            self._check_distance(float(X[2]), f"object centre estimated at z={X[2]:.3g} m {what}", factor, hint,
                                 near=self.cube / 2)
            xin, Rc = self._cut(view, X)
            m = self.match_inputs(xin, boxes=None if box is None else [[x, y, bw, bh]])
            best = int(m.best[0])
            if box is not None and centre is None:
                # The box centre is not the object centre's projection: shift by the matched
                # template's offset between the two (metres at the centre plane).
                z_ref = max(z, 1e-3)
                u = u_box - K[0, 0] * float(self.box_offset[best, 0]) / z_ref
                v = v_box - K[1, 1] * float(self.box_offset[best, 1]) / z_ref
            z_s = surface(u, v)
            if z_s is not None:
                z_new, source = z_s - float(self.surface_offset[best]), by_depth
            else:
                z_new, source = K[0, 0] * float(self.extents[best]) / extent_px, by_box
            X_new = (Kinv @ np.array([u, v, 1.0])) * z_new
            if answer is None or float(m.distance[0]) < answer[0]:
                # The most confident cut wins, with the centre its match refined.
                answer = (float(m.distance[0]), m, Rc, X_new)
            done = np.linalg.norm(X_new - X) < 1e-3
            X, z = X_new, z_new
            if done:
                break
        _, m, Rc, X = answer
        return self._prediction(m, Rc, X)

    def _boxes(self, view: View, K: np.ndarray, boxes: list[list[float]], depth: np.ndarray | None) -> list[Prediction]:
        """Box crops of all of a frame's detections, matched in one batch: one cut on each box,
        one match; each centre follows from its matched template.

        The template shows its object at the same size in its patch as the query does, so the
        object centre sits at the same metric offsets across the patch axis, at the template's
        depth scaled by the ratio of the two patches' focal lengths. With depth channels, each
        depth cube is centred again on that estimate and matched once more.
        """
        zs = []
        for x, y, bw, bh in boxes:
            z = None
            if depth is not None:
                self._check_depth(depth, [x, y, bw, bh], (x + bw / 2, y + bh / 2))
                r = max(2, int(0.1 * min(bw, bh)))
                u, v = int(x + bw / 2), int(y + bh / 2)
                win = depth[max(0, v - r): v + r + 1, max(0, u - r): u + r + 1]
                win = win[win > 0]
                z = float(np.median(win)) + self.cube / 4 if win.size else None
            if z is None:  # no depth: the templates' typical distance at this window's scale
                _, _, half = box_window(K, [x, y, bw, bh], 1.0, self.box_scale)
                z = float((self.db.centre[:, 2] / self.db.focal).median()) * self.size * K[0, 0] / (2 * half)
            zs.append(z)
        answers: list[tuple | None] = [None] * len(boxes)
        for _ in range(2 if self.fmt.needs_depth else 1):
            cuts = [cut_box(view, b, max(z, self.cube), self.cube, self.size, self.box_scale) for b, z in zip(boxes, zs)]
            rgb = torch.from_numpy(np.stack([c.patch.rgb for c in cuts]))
            d = torch.from_numpy(np.stack([c.patch.depth for c in cuts]))
            m, roll, grow = self._match_variants(rgb, d, torch.from_numpy(np.stack([c.patch.mask for c in cuts])), boxes)
            for i, cut in enumerate(cuts):
                best = int(m.best[i])
                # A rolled variant's template shows the object rolled by its angle: its centre
                # offset turns back with the rotation, and the crop, scaled by the rolled-back
                # box, shows the object smaller than the template does by that box's growth.
                c, s = np.cos(-roll[i]), np.sin(-roll[i])
                cx, cy, cz = self.db.centre[best].double().numpy()
                centre = np.array([c * cx - s * cy, s * cx + c * cy, cz])
                focal = float(self.db.focal[best]) / float(grow[i][best]) if roll[i] else float(self.db.focal[best])
                X = translation_from_template(cut.Rc, cut.focal, centre, focal)
                d = float(np.linalg.norm(X))
                self._check_distance(d, f"the box [x, y, w, h] = {_shown(boxes[i])} puts the object {d:.3g} m from the camera",
                                     BOX_FACTOR, self._box_hint(K))
                if answers[i] is None or float(m.distance[i]) < answers[i][0]:
                    # The verification's alternatives are templates as stored: not rolled back.
                    alt_roll = 0.0 if self.edges is not None else float(roll[i])
                    answers[i] = (float(m.distance[i]), _row(m, i), cut.Rc, X, alt_roll)
                zs[i] = float(np.linalg.norm(X))
        return [self._prediction(m, Rc, X, a) for _, m, Rc, X, a in answers]

    def _match_variants(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor,
                        boxes: list[list[float]]) -> tuple[Matches, np.ndarray, list[torch.Tensor | None]]:
        """The crops' matches, most confident of the plain and the rolled variants (rotations
        rolled back); (B,) the winning roll per crop, radians (0: the plain crop); and per crop
        the (N,) growth of the templates' boxes rolled back by it (None for the plain crop)."""
        if self.edges is not None:
            m = self.match_inputs(self.fmt(rgb, depth), boxes=boxes, rgb=rgb)
            # The answer is its template rolled by m.roll: in this method's terms, a variant
            # rolled by -m.roll (its centre offset and box growth follow from that).
            rolls = m.roll.tolist()
            return m, -np.array(rolls), [self.verify_grow[a] if a else None for a in rolls]
        m = self.match_inputs(self.fmt(rgb, depth), boxes=boxes)
        if not self.inplane_tta:
            return m, np.zeros(len(rgb)), [None] * len(rgb)
        variants = []
        for deg, shapes in zip(self.inplane_tta, self.db_aspect_rolled):
            a = float(np.radians(deg))
            r, d, _, _ = rotate_patches(rgb, depth, mask, torch.full((len(rgb),), a))
            variants.append((a, self.match_inputs(self.fmt(r, d), boxes=boxes, db_aspect=shapes)))
        # merge_rolled keeps the first of equal distances, as argmin does.
        win = torch.stack([m.distance] + [v.distance for _, v in variants]).argmin(0).tolist()
        roll = np.array([0.0] + [a for a, _ in variants])[win]
        grow = [None if w == 0 else self.db_scale_rolled[w - 1] for w in win]
        return merge_rolled(m, variants), roll, grow

    def _prediction(self, m: Matches, Rc: np.ndarray, X: np.ndarray, roll: float = 0.0) -> Prediction:
        obj = int(m.obj[0])
        neighbours = m.neighbours[0].tolist()
        # From 0: a vote may have passed over the nearest; the answer's own template is not repeated.
        alt = [j for j, t in enumerate(neighbours) if t >= 0 and t != int(m.best[0])]
        # The answer's and the alternatives' rotations turned back from the patch camera, in one
        # go (the alternatives of a rolled variant rolled back first, as its answer was).
        alt_q = self.db.q[[neighbours[j] for j in alt]]
        if roll and len(alt):
            alt_q = rotate_pose(alt_q, torch.full((len(alt),), -roll, dtype=alt_q.dtype))
        qs = torch.cat([m.q[:1], alt_q.to(m.q.dtype)]).double().numpy()
        Rs = np.einsum("ji,njk->nik", Rc, quaternion_to_matrix(qs))  # Rc^T R per row
        quats = matrix_to_quaternion(Rs).tolist()
        objs = self.db.obj[[neighbours[j] for j in alt]].tolist()
        alts = [{"obj": o, "name": self.names[o], "quaternion": qa, "distance": float(m.distances[0, j])}
                for o, qa, j in zip(objs, quats[1:], alt)]
        return Prediction(obj=obj, name=self.names[obj], quaternion=quats[0], R=Rs[0].tolist(), t=[float(c) for c in X],
                          distance=float(m.distance[0]), alternatives=alts)


def _row(m: Matches, i: int) -> Matches:
    """Query ``i`` of a batch of matches, as a batch of one."""
    return Matches(obj=m.obj[i: i + 1], q=m.q[i: i + 1], distance=m.distance[i: i + 1], neighbours=m.neighbours[i: i + 1],
                   distances=m.distances[i: i + 1], best=m.best[i: i + 1], roll=None if m.roll is None else m.roll[i: i + 1])


def _shown(box: Sequence[float]) -> str:
    """A box's numbers as a user wrote them: [287, 149, 48, 59] rather than [287.0, 149.0, ...]."""
    return "[" + ", ".join(f"{float(v):g}" for v in box) + "]"
