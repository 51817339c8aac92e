"""BOP datasets (LineMOD, LM-O, YCB-V, ...): object models and real, posed frames.

Layout read (https://github.com/thodan/bop_toolkit/blob/master/docs/bop_datasets_format.md)::

    <root>/models/models_info.json, obj_NNNNNN.ply        (millimetres)
    <root>/<split>/<scene>/rgb/NNNNNN.png|jpg
    <root>/<split>/<scene>/depth/NNNNNN.png               (optional; value * depth_scale = mm)
    <root>/<split>/<scene>/scene_gt.json, scene_camera.json, scene_gt_info.json

Real patches are cut around each ground-truth instance: the object's box centre is projected,
the cube's side in pixels follows from its depth, and the off-axis view is corrected as in
:mod:`tripose.data.realcrop`.
"""
from __future__ import annotations

import json
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import cv2
import numpy as np
import trimesh
from tqdm.auto import tqdm

from tripose.data.box_jitter import check_jitter, jitter_box
from tripose.data.realcrop import RealCrops
from tripose.data.source import file_fingerprint, require_root
from tripose.data.view import View
from tripose.render.mesh import load_mesh

MM = 0.001


def read_json(path: Path, what: str) -> object:
    """Reads a JSON file; errors name the file and what it should hold."""
    if not path.is_file():
        raise FileNotFoundError(f"BOP {what} not found: {path}")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"BOP {what} {path} is not valid JSON: {e}") from e


def _numbers(v, n: int | None = None) -> np.ndarray:
    """``v`` as finite float64 numbers (``n`` of them if given); ValueError otherwise."""
    if isinstance(v, bool) or (isinstance(v, list) and any(isinstance(x, bool) for x in v)):
        raise ValueError(f"{v!r} is not numbers")
    a = np.asarray(v, np.float64)  # TypeError / ValueError for other things
    if (n is not None and a.size != n) or not np.isfinite(a).all():
        raise ValueError(f"{v!r} is not {n or 'finite'} finite numbers")
    return a.reshape(-1)


def _entries(doc, path: Path, what: str) -> dict:
    """A per-frame JSON file (``{"<frame>": ...}`` with integer keys) or a ValueError naming it."""
    if not isinstance(doc, dict):
        raise ValueError(f"{path}: a BOP {what} file maps frame ids to entries, got {type(doc).__name__}")
    for f in doc:
        if not str(f).lstrip("-").isdigit():
            raise ValueError(f"{path}: frame id {f!r} is not an integer")
    return doc


def _check_models_info(info, path: Path) -> dict[int, dict]:
    """models_info.json: per object id, box (min_*, size_*) and diameter numbers, symmetries
    as lists; a ValueError naming the file and object otherwise."""
    if not isinstance(info, dict) or not info:
        raise ValueError(f"BOP models info {path} lists no objects")
    out = {}
    for k, v in info.items():
        where = f"{path}: object {k!r}"
        if not str(k).isdigit():
            raise ValueError(f"{where}: object ids are integers")
        if not isinstance(v, dict):
            raise ValueError(f"{where}: an object's entry is an object of numbers, got {type(v).__name__}")
        v = dict(v)
        try:
            for key in ("min_x", "min_y", "min_z", "size_x", "size_y", "size_z", "diameter"):
                if key in v:
                    x = v[key] = float(_numbers(v[key], 1)[0])  # [[12.5]] is read as 12.5 from here on
                    # Millimetres: an object's box within 10 m of its origin; a size above 0.
                    if not abs(x) <= 1e4 or (key.startswith("size") or key == "diameter") and not x > 0:
                        raise ValueError(f"{key}={x:g} is not a plausible size in millimetres")
            for m in v.get("symmetries_discrete", []) or []:
                _numbers(m, 16)
            for c in v.get("symmetries_continuous", []) or []:
                _numbers(c["axis"], 3), _numbers(c["offset"], 3)
        except (KeyError, TypeError, ValueError, OverflowError) as e:
            raise ValueError(f"{where}: {type(e).__name__}: {e}") from None
        out[int(k)] = v
    return out


def _check_scene(gt, cam, info, scene_dir: Path) -> None:
    """Checks every entry of a scene's three JSON files up front, so that a malformed one is named
    by file and frame instead of failing later as a bare KeyError or reshape error; one-number
    values are stored as plain floats (in place)."""
    gt = _entries(gt, scene_dir / "scene_gt.json", "scene GT")
    cam = _entries(cam, scene_dir / "scene_camera.json", "scene camera")
    info = _entries(info, scene_dir / "scene_gt_info.json", "scene GT info")
    for f, insts in gt.items():
        if not isinstance(insts, list):
            insts = [insts]  # fails below, named as the frame's first instance
        for k, g in enumerate(insts):
            try:
                int(g["obj_id"])
                _numbers(g["cam_R_m2c"], 9)
                _numbers(g["cam_t_m2c"], 3)
            except (KeyError, TypeError, ValueError, OverflowError) as e:
                raise ValueError(
                    f"{scene_dir / 'scene_gt.json'}: frame {f}, instance {k} needs obj_id, cam_R_m2c (9 numbers) "
                    f"and cam_t_m2c (3 numbers): {type(e).__name__}: {e}"
                ) from None
        if f in info:
            where = f"{scene_dir / 'scene_gt_info.json'}: frame {f}"
            if not isinstance(info[f], list) or len(info[f]) < len(insts):
                n = len(info[f]) if isinstance(info[f], list) else "no list of"
                raise ValueError(f"{where} lists {n} instances, scene_gt.json {len(insts)}")
            for k, e in enumerate(info[f]):
                try:
                    if not isinstance(e, dict):
                        raise TypeError(f"an instance's entry is an object, got {type(e).__name__}")
                    if "visib_fract" in e:  # as a plain number from here on ([0.9] is read as 0.9)
                        e["visib_fract"] = float(_numbers(e["visib_fract"], 1)[0])
                    for key in ("bbox_visib", "bbox_obj"):
                        if e.get(key) is not None:
                            _numbers(e[key], 4)
                except (TypeError, ValueError) as err:
                    raise ValueError(f"{where}, instance {k}: {err}") from None
        c = cam.get(f)
        if c is not None:
            try:
                if not isinstance(c, dict):
                    raise TypeError(f"a frame's camera is an object, got {type(c).__name__}")
                if "cam_K" in c:
                    _numbers(c["cam_K"], 9)
                if "depth_scale" in c:
                    c["depth_scale"] = float(_numbers(c["depth_scale"], 1)[0])
            except (TypeError, ValueError) as err:
                raise ValueError(f"{scene_dir / 'scene_camera.json'}: frame {f}: {err}") from None


class BopObjects:
    """Object source for ``data=linemod`` (any BOP dataset): models and real GT crops.

    Args:
        root: dataset root (holds ``models/`` and the split folder).
        obj_ids: object ids to use (default: every object that appears in the scenes' GT).
        scenes: scene ids (default: every folder of the split).
        split: split folder, e.g. ``test``.
        min_visib: keep GT instances with ``visib_fract >= min_visib`` (scene_gt_info.json).
        names: optional {obj_id: name}; default ``obj_<id>``.
        models: models folder name.
        targets: a BOP targets file (relative to ``root``): its instances are the test set.
        box_jitter: the GT boxes' detector-like jitter J (``data.box_jitter``, 0: none) and
            box_seed its seed (:mod:`tripose.data.box_jitter`).
    """

    def __init__(
        self,
        root: str | Path | None,
        obj_ids: Sequence[int] | None = None,
        scenes: Sequence[int] | None = None,
        split: str = "test",
        min_visib: float = 0.0,
        names: Mapping[int, str] | None = None,
        models: str = "models",
        targets: str | None = None,
        box_jitter: float = 0.0,
        box_seed: int = 0,
    ) -> None:
        self.box_jitter, self.box_seed = check_jitter(box_jitter), int(box_seed)  # before any reading
        self.root = require_root(root, "BOP dataset root", "give the BOP dataset root, e.g. data.root=../shared/data/lmo")
        self.models_dir = self.root / models
        if not self.models_dir.is_dir():
            raise FileNotFoundError(f"data.root: no models folder in the BOP root: {self.models_dir}")
        path = self.models_dir / "models_info.json"
        self.models_info = _check_models_info(read_json(path, "models info"), path)
        if not 0.0 <= min_visib <= 1.0:
            raise ValueError(f"data.min_visib must be in [0, 1], got {min_visib}")
        self.split, self.min_visib = split, float(min_visib)
        split_dir = self.root / split
        if not split_dir.is_dir():
            raise FileNotFoundError(f"data.split: split folder not found: {split_dir}")
        if scenes is None:
            scenes = sorted(int(p.name) for p in split_dir.iterdir() if p.is_dir() and p.name.isdigit())
            if not scenes:
                raise FileNotFoundError(f"data.scenes: no scene folders (NNNNNN) in {split_dir}")
        self.scenes = [int(s) for s in scenes]
        self._gt = {s: self._read_scene(s) for s in self.scenes}
        self.targets_path = None if not targets else (Path(targets) if Path(targets).is_absolute() else self.root / targets)
        self._targets = None if self.targets_path is None else _read_targets(self.targets_path)
        seen = sorted({int(g["obj_id"]) for gt, _, _ in self._gt.values() for inst in gt.values() for g in inst})
        self.obj_ids = [int(o) for o in obj_ids] if obj_ids is not None else seen
        if not self.obj_ids:
            raise ValueError(f"no ground-truth instances in {split_dir} (every scene_gt.json is empty)")
        for o in self.obj_ids:
            if o not in self.models_info:
                where = "data.obj_ids" if obj_ids is not None else next(
                    f"{self.scene_dir(s) / 'scene_gt.json'}" for s, (gt, _, _) in self._gt.items()
                    if any(int(g["obj_id"]) == o for inst in gt.values() for g in inst))
                raise ValueError(f"{where}: object {o} is not in {self.models_dir / 'models_info.json'}")
        names = {int(k): str(v) for k, v in (names or {}).items()}
        self._names = [names.get(o, f"obj_{o:02d}") for o in self.obj_ids]

    # --- reading ----------------------------------------------------------------------------
    def scene_dir(self, scene: int) -> Path:
        return self.root / self.split / f"{scene:06d}"

    def _read_scene(self, scene: int) -> tuple[dict, dict, dict]:
        d = self.scene_dir(scene)
        if not d.is_dir():
            raise FileNotFoundError(f"data.scenes: scene {scene} not found: {d}")
        gt = read_json(d / "scene_gt.json", "scene GT")
        cam = read_json(d / "scene_camera.json", "scene camera")
        info_path = d / "scene_gt_info.json"
        if info_path.is_file():
            info = read_json(info_path, "scene GT info")
        elif self.min_visib > 0:
            raise FileNotFoundError(f"data.min_visib={self.min_visib} needs visibilities, but {info_path} is missing")
        else:
            info = {}
        if not isinstance(gt, dict) or not gt:
            raise ValueError(f"BOP scene GT {d / 'scene_gt.json'} is empty: no posed frames")
        _check_scene(gt, cam, info, d)
        return gt, cam, info

    def _image_path(self, scene: int, frame: int, kind: str) -> Path | None:
        folder = self.scene_dir(scene) / kind
        for ext in (".png", ".jpg", ".tif"):
            p = folder / f"{frame:06d}{ext}"
            if p.is_file():
                return p
        return None

    def depth_path(self, scene: int, frame: int) -> Path:
        """Where a frame's depth would be (it may not exist)."""
        return self._image_path(scene, frame, "depth") or self.scene_dir(scene) / "depth" / f"{frame:06d}.png"

    # --- the object-source interface ----------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return list(self._names)

    def model_path(self, obj_id: int) -> Path:
        return self.models_dir / f"obj_{obj_id:06d}.ply"

    def key(self) -> dict:
        """What identifies these objects (and their real frames) in cache keys."""
        files = [self.models_dir / "models_info.json"] + [self.model_path(o) for o in self.obj_ids]
        files += [self.scene_dir(s) / n for s in self.scenes for n in ("scene_gt.json", "scene_camera.json", "scene_gt_info.json")]
        return {
            "source": "bop", "root": str(self.root), "obj_ids": self.obj_ids, "scenes": self.scenes,
            "split": self.split, "files": file_fingerprint(files, self.root), "adapter": 1,
            **({} if self.targets_path is None else {"targets": file_fingerprint([self.targets_path], self.root)}),
        }

    def centre(self, obj_id: int) -> np.ndarray:
        """The model's 3D box centre in the model frame, metres (the crop cube's centre)."""
        i = self.models_info[obj_id]
        try:
            lo = np.array([i["min_x"], i["min_y"], i["min_z"]], np.float64)
            size = np.array([i["size_x"], i["size_y"], i["size_z"]], np.float64)
        except KeyError as e:
            raise ValueError(f"{self.models_dir / 'models_info.json'}: object {obj_id} lacks {e}") from None
        return (lo + size / 2) * MM

    def meshes(self) -> list[trimesh.Trimesh]:
        """The models in metres, shifted so that their box centre is the origin."""
        out = []
        for o in self.obj_ids:
            path = self.model_path(o)
            mesh = load_mesh(path, scale=MM)
            diameter = self.models_info[o].get("diameter")
            if diameter:
                extent = float(np.linalg.norm(mesh.extents))
                ratio = extent / (diameter * MM)
                if not 0.5 < ratio < 2.0:
                    warnings.warn(
                        f"mesh {path}: size {extent:.3f} m disagrees with models_info diameter "
                        f"{diameter * MM:.3f} m (x{ratio:.3g}): wrong units?", stacklevel=2,
                    )
            mesh.apply_translation(-self.centre(o))
            out.append(mesh)
        return out

    def symmetries(self) -> list[np.ndarray]:
        """Per object, the discrete symmetry rotations of models_info (identity included); (n_o, 3, 3)."""
        out = []
        for o in self.obj_ids:
            Rs = [np.eye(3)]
            for s in self.models_info[o].get("symmetries_discrete", []):
                Rs.append(np.asarray(s, np.float64).reshape(4, 4)[:3, :3])
            out.append(np.stack(Rs))
        return out

    def instances(self) -> list[tuple[int, int, int, np.ndarray, np.ndarray, float]]:
        """GT instances kept by the filters: (scene, frame, object index, R (3,3), t (3,) m, visib)."""
        return [(s, f, o, R, t, vis) for s, f, _, o, R, t, vis in self._kept()]

    def _kept(self) -> list[tuple[int, int, int, int, np.ndarray, np.ndarray, float]]:
        """As :meth:`instances`, with each instance's position in its frame's GT list after the frame."""
        index = {o: i for i, o in enumerate(self.obj_ids)}
        out = []
        for s in self.scenes:
            gt, _, info = self._gt[s]
            for f in sorted(gt, key=int):
                for k, g in enumerate(gt[f]):
                    o = int(g["obj_id"])
                    if o not in index:
                        continue
                    # No scene_gt_info.json (allowed when min_visib is 0): every instance counts as visible.
                    vis = info[f][k].get("visib_fract", 1.0) if f in info else 1.0
                    if self._targets is not None:  # BOP's targets decide, whatever their visibility
                        if (s, int(f), o) not in self._targets:
                            continue
                    elif vis < self.min_visib:
                        continue
                    _, R, t_mm = self.gt_pose(s, int(f), k)
                    out.append((s, int(f), k, index[o], R, t_mm * MM, float(vis)))
        if not out:
            which = (f"is a target of {self.targets_path}" if self._targets is not None
                     else f"has visib_fract >= data.min_visib={self.min_visib}")
            raise ValueError(f"no GT instance of objects {self.obj_ids} in {self.root / self.split} scenes {self.scenes} {which}")
        return out

    def instance_box(self, scene: int, frame: int, k: int) -> list[float]:
        """The GT detection box [x, y, w, h] of the ``k``-th GT instance of a frame: ``bbox_visib``
        (what a detector sees), else ``bbox_obj``; with ``box_jitter``, jittered as a detector's
        box would be (:func:`tripose.data.box_jitter.jitter_box`).

        Raises:
            ValueError: naming scene_gt_info.json and the frame when the instance has no box.
        """
        _, _, info = self._gt[scene]
        where = self.scene_dir(scene) / "scene_gt_info.json"
        entries = info.get(str(frame), [])
        entry = entries[k] if k < len(entries) else {}
        box = entry.get("bbox_visib") or entry.get("bbox_obj")
        if not box or len(box) != 4 or box[2] <= 0 or box[3] <= 0:
            raise ValueError(f"{where}: frame {frame}, instance {k} has no bbox_visib/bbox_obj box "
                             f"(got {box!r}), which data.crop=box needs")
        return jitter_box(box, self.box_jitter, self.box_seed, scene, frame, k)

    def frame_instances(self, scene: int, frame: int) -> list[tuple[int, np.ndarray, np.ndarray, float]]:
        """Every GT instance of a frame, in GT order: (object id, R (3, 3), t (3,) in mm, its
        ``visib_fract``, 1 when scene_gt_info.json has none), whatever its object or visibility."""
        _, _, info = self._gt[scene]
        entries = info.get(str(frame), [])
        out = []
        for k in range(len(self._gt[scene][0][str(frame)])):
            o, R, t = self.gt_pose(scene, frame, k)
            out.append((o, R, t, float(entries[k].get("visib_fract", 1.0)) if k < len(entries) else 1.0))
        return out

    def target_count(self, scene: int, frame: int, obj_id: int) -> int | None:
        """The targets file's ``inst_count`` of an object in a frame (None: no targets file, or
        not a target)."""
        return None if self._targets is None else self._targets.get((scene, frame, obj_id))

    def frames(self) -> set[tuple[int, int]]:
        """Every posed (scene, image) id of the scenes read."""
        return {(s, int(f)) for s in self.scenes for f in self._gt[s][0]}

    def gt_pose(self, scene: int, frame: int, k: int) -> tuple[int, np.ndarray, np.ndarray]:
        """The ``k``-th GT instance of a frame: (object id, R (3, 3), t (3,) in mm, BOP's units)."""
        g = self._gt[scene][0][str(frame)][k]
        return int(g["obj_id"]), np.asarray(g["cam_R_m2c"], np.float64).reshape(3, 3), np.asarray(g["cam_t_m2c"], np.float64)

    def eval_points(self, obj_id: int) -> np.ndarray:
        """(P, 3) model points in mm for BOP's pose errors: the vertices of ``models_eval`` (BOP's
        evaluation models, resampled uniformly) when the root has them, else of the model."""
        path = self.root / "models_eval" / f"obj_{obj_id:06d}.ply"
        path = path if path.is_file() else self.model_path(obj_id)
        try:
            mesh = trimesh.load(path, process=False, force="mesh")
        except Exception as e:  # trimesh raises many types on a broken file
            raise ValueError(f"{path}: cannot read the model's vertices ({e})") from e
        if len(mesh.vertices) == 0:
            raise ValueError(f"{path}: the model has no vertices")
        return np.asarray(mesh.vertices, np.float64)

    def _camera(self, scene: int, frame: int) -> tuple[np.ndarray, float]:
        _, cam, _ = self._gt[scene]
        c = cam.get(str(frame))
        if c is None or "cam_K" not in c:
            raise ValueError(f"{self.scene_dir(scene) / 'scene_camera.json'}: no cam_K for frame {frame}")
        return np.asarray(c["cam_K"], np.float64).reshape(3, 3), float(c.get("depth_scale", 1.0))

    def read_frame(self, scene: int, frame: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, Path]:
        """(rgb (H,W,3) uint8, depth (H,W) metres or None, K, rgb path) of one frame."""
        path = self._image_path(scene, frame, "rgb")
        if path is None:
            raise FileNotFoundError(f"colour image of frame {frame} not found in {self.scene_dir(scene) / 'rgb'}")
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"could not read colour image {path}")
        K, scale = self._camera(scene, frame)
        h, w = bgr.shape[:2]
        if not (0 < K[0, 2] < w and 0 < K[1, 2] < h):
            raise ValueError(f"cam_K of frame {frame} ({self.scene_dir(scene) / 'scene_camera.json'}) puts the "
                             f"principal point at ({K[0, 2]:.1f}, {K[1, 2]:.1f}), outside the {w}x{h} image {path}")
        dpath = self._image_path(scene, frame, "depth")
        depth = None
        if dpath is not None:
            raw = cv2.imread(str(dpath), cv2.IMREAD_ANYDEPTH)
            if raw is None:
                raise ValueError(f"could not read depth image {dpath}")
            if raw.shape != (h, w):
                raise ValueError(f"depth image {dpath} is {raw.shape[1]}x{raw.shape[0]}, colour {path} is {w}x{h}")
            depth = raw.astype(np.float32) * np.float32(scale * MM)
            depth[~np.isfinite(depth) | (depth < 0)] = 0.0
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), depth, K, path

    def real_samples(self, cube: float, size: int, crop: str = "centre", box_scale: float = 1.2) -> dict[str, np.ndarray]:
        """Cuts every kept GT instance into a patch (see :mod:`tripose.data.realcrop`); ``box``
        crops take their window from the instance's GT box (:meth:`instance_box`).

        Returns:
            The arrays of :meth:`tripose.data.realcrop.RealCrops.arrays`; the mask marks the
            pixels inside the photo (BOP gives no object masks), the silhouette the object's own
            pixels, rendered at the GT pose (what is in front of the object stays in it).
        """
        from tripose.render.renderer import Renderer  # on a cache miss only: a cache hit opens no GL

        by_frame: dict[tuple[int, int], list] = {}
        for s, f, k, o, R, t, vis in self._kept():
            # Boxes are read up front: a missing one fails before any image is read.
            box = self.instance_box(s, f, k) if crop == "box" else None
            by_frame.setdefault((s, f), []).append((o, R, t, vis, box, k))
        crops = RealCrops(cube, size, crop, box_scale)
        meshes, renderer = self.meshes(), None
        try:
            for (s, f), insts in tqdm(by_frame.items(), desc="cut real BOP crops", leave=False):
                rgb, depth, K, path = self.read_frame(s, f)
                h, w = rgb.shape[:2]
                if renderer is None or (renderer.width, renderer.height) != (w, h):
                    renderer = Renderer(w, h)
                view = View(rgb=rgb, depth=depth if depth is not None else np.zeros((h, w), np.float32),
                            mask=np.ones((h, w), bool), K=K, R=np.eye(3), t=np.zeros(3))
                for o, R, t, vis, box, k in insts:
                    centre = R @ self.centre(self.obj_ids[o]) + t  # where the box-centred mesh's origin is
                    where = f"{self.scene_dir(s) / 'scene_gt.json'} frame {f}, object {self.obj_ids[o]}"
                    renderer.set_mesh(meshes[o])
                    silhouette = renderer.silhouette(K, R, centre)
                    crops.add(view, R, centre, o, s, f, vis, depth is not None, where, box, inst=k, silhouette=silhouette)
        finally:
            if renderer is not None:
                renderer.close()
        return crops.arrays()


def _read_targets(path: Path) -> dict[tuple[int, int, int], int]:
    """The (scene, image, object) ids of a BOP targets file (``test_targets_bop19.json``: a list of
    ``{"scene_id", "im_id", "obj_id", "inst_count"}``) with their ``inst_count``; every GT instance
    of a listed object in a listed image is cut, and BOP scores the ``inst_count`` most visible
    (:class:`tripose.metrics.bop_errors.PoseErrors`). A repeated entry replaces the earlier one, as
    in bop_toolkit."""
    entries = read_json(path, "test targets (data.targets)")
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{path}: a BOP targets file is a non-empty JSON list of {{scene_id, im_id, obj_id, inst_count}}")
    out = {}
    for i, e in enumerate(entries):
        try:
            count = int(e["inst_count"])
            if count < 1:
                raise ValueError(f"inst_count {count} < 1")
            out[(int(e["scene_id"]), int(e["im_id"]), int(e["obj_id"]))] = count
        except (KeyError, TypeError, ValueError, OverflowError) as err:
            raise ValueError(f"{path}: entry {i} is not {{scene_id, im_id, obj_id, inst_count}} ({err!r})") from None
    return out


def results_filename(method: str, dataset: str, split: str) -> str:
    """BOP's results file name, ``{method}_{dataset}-{split}[-{split_type}].csv``, which its
    evaluation parses back by splitting at ``_`` and then ``-``: a split folder such as
    ``test_primesense`` (T-LESS) becomes ``test-primesense``, and ``_`` / ``-`` are dropped from
    the method and dataset names."""
    clean = {k: v.replace("_", "").replace("-", "") for k, v in (("method", method), ("dataset", dataset))}
    for k, v in clean.items():
        if not v:
            raise ValueError(f"BOP results file: empty {k} name (from {method!r}, {dataset!r})")
    base, _, split_type = split.partition("_")
    return f"{clean['method']}_{clean['dataset']}-{base}" + (f"-{split_type.replace('_', '')}" if split_type else "") + ".csv"


def bop_results_csv(rows: list[dict]) -> str:
    """BOP19 results CSV (``scene_id,im_id,obj_id,score,R,t,time``): R row-major, t in mm, time
    per image in seconds (the same value on every row of an image, -1 when unknown)."""
    lines = ["scene_id,im_id,obj_id,score,R,t,time"]
    for r in rows:
        R = " ".join(f"{v:.8f}" for v in np.asarray(r["R"], np.float64).reshape(-1))
        t = " ".join(f"{v:.4f}" for v in np.asarray(r["t_mm"], np.float64).reshape(-1))
        lines.append(f"{r['scene_id']},{r['im_id']},{r['obj_id']},{r['score']:.6f},{R},{t},{r.get('time', -1):.4f}")
    return "\n".join(lines) + "\n"
