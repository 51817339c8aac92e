"""Prediction entry point: object and 6D pose of detections in an image, printed as JSON.

``python -m tripose.predict (run_dir=<run> | model=<file>) images=<dir> detections=<json> out=<dir> [draw=<dir>]``
answers every detection of a folder of images instead (:mod:`tripose.run.predict_folder`).

``python -m tripose.predict (run_dir=<run> | model=<file>) image=<rgb.png> (K=[fx,fy,cx,cy] | camera=<camera.json>)
bbox=[x,y,w,h] [center=[u,v]] [depth=<depth.png> depth_scale=0.001] [ckpt=best] [k=<n>] [ensemble=<run>,...]
[draw=<out.png>]``

``bbox`` and ``center`` may also be lists of them (``bbox=[[...],[...]]``). ``K`` may also be the
3x3 matrix or its 9 entries row by row. ``camera`` is a BOP ``camera.json`` (fx, fy, cx, cy,
depth_scale); a depth PNG's values times ``depth_scale`` are metres (BOP's camera.json gives it in
millimetres per unit, which is read as such). ``image`` is any colour image file, read as RGB
(:func:`read_rgb`). Detections are matched as the run's test was (its ``retrieval`` group); ``k``
answers per detection, the best and its alternatives (default: the run's ``retrieval.k``, at
least 5). ``model`` is a model file (``tripose-export``) in place of the run: it needs neither the
run folder nor the training data nor a renderer. ``draw`` writes the image with each detection's predicted outline, axes and name drawn
over it (:mod:`tripose.analysis.overlay`). Warnings (:class:`tripose.predictor.PredictorWarning` and
the image's) go to stderr.
"""
from __future__ import annotations

import contextlib
import difflib
import json
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import yaml

if TYPE_CHECKING:
    import trimesh

KEYS = ("run_dir", "model", "image", "images", "out", "K", "camera", "bbox", "center", "depth", "depth_scale", "ckpt", "k", "device",
        "detections", "image_id", "scene_id", "ensemble", "draw", "refine")
#: ``refine=``: how each pose is refined against the image (:mod:`tripose.refine`).
REFINE = ("auto", "colour", "depth", "none")
USAGE = """usage: tripose-predict (run_dir=<run> | model=<file>) image=<rgb.png> (K=[fx,fy,cx,cy] | camera=<camera.json>)
                      bbox=[x,y,w,h] [center=[u,v]] [depth=<depth.png> depth_scale=0.001] [ckpt=best] [k=<n>]
                      [device=auto|cpu|cuda] [ensemble=<run>[,<run>...]] [draw=<out.png>]
                      [refine=auto|colour|depth|none]
       tripose-predict ... detections=<BOP detections.json> image_id=<n> [scene_id=<n>]   (instead of bbox)
       tripose-predict (run_dir=<run> | model=<file>) images=<dir> detections=<BOP detections.json> out=<dir>
                      [K=[fx,fy,cx,cy]] [depth=<dir>] [draw=<dir>]   (a folder: BOP results CSV and JSON lines)
       (or python -m tripose.predict ...)

The object and 6D pose (R, t in metres, camera frame) of each detection, printed as JSON.
model is a model file written by tripose-export: it answers as its run, without the run folder,
the training data or pyrender (ckpt and ensemble are the run's then, fixed at export).
image is any colour image file (PNG, JPEG, ...), read as RGB: 8-bit, or 16-bit read as value/257;
grayscale is refused, an alpha channel dropped. (Through the Python API images are RGB arrays:
a BGR one, OpenCV's cv2.imread order, gives wrong answers without an error.)
K is [fx,fy,cx,cy] in pixels, or the 3x3 matrix [[fx,0,cx],[0,fy,cy],[0,0,1]]; camera is a BOP
camera.json. depth_scale is metres per stored depth unit (0.001: millimetres, the default with K).
bbox is [x,y,width,height] in pixels, not corners [x1,y1,x2,y2]. bbox and center may be lists of
them (bbox=[[...],[...]]): a frame's detections in one call. A box running a little past the
image border is clipped to it; one with less than half of its area inside is refused.
refine: each pose refined against the image (the contour against its colours, then with depth ICP
against the depth image); default the run's retrieval.pose_refine (auto: depth when depth= is
given, else colour). Each answer says whether it was refined, its score and its coarse pose.
detections takes the boxes of one image (image_id, and scene_id where image ids repeat across
scenes) from a BOP default-detection file; each answer then carries the detector's score and
category_id. ensemble joins other runs (e.g. other seeds of the same recipe): their best
checkpoints' descriptors are matched beside the run's. draw writes the image (.png or .jpg) with
each detection's predicted outline, axes (x red, y green, z blue) and object name drawn over it.
images is a BOP split (NNNNNN/rgb/ scene folders with scene_camera.json), one BOP scene, or plain
image files (with K=; image ids from the numbers ending their names): every detection of the file
gets its pose, one network batch per image, written to out as tripose_<dataset>-<split>.csv (BOP19)
and predictions.jsonl; draw=<dir> writes a picture per image.
Example: tripose-predict run_dir=outputs/lmo_colour/runs/<time> image=000003.png \\
           camera=lmo/camera.json bbox=[287,149,48,59]"""


def parse(argv: list[str]) -> dict:
    """``key=value`` arguments, values read as YAML (lists, numbers)."""
    if any(a in ("-h", "--help") for a in argv):
        print(USAGE)
        raise SystemExit(0)
    out = {}
    for a in argv:
        if "=" not in a:
            raise SystemExit(f"tripose.predict: arguments are key=value, got {a!r}\n{USAGE}")
        k, v = a.split("=", 1)
        if k not in KEYS:
            near = difflib.get_close_matches(k, KEYS, n=1, cutoff=0.6)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise SystemExit(f"tripose.predict: unknown key {k!r}{hint}; keys: {', '.join(KEYS)}")
        out[k] = yaml.safe_load(v) if k not in ("run_dir", "model", "image", "images", "out", "depth", "camera", "ckpt",
                                                 "device", "detections", "ensemble", "draw") else v
    if ("run_dir" in out) == ("model" in out):
        raise SystemExit("tripose.predict: give the trained run (run_dir=<run>) or its model file (model=<file>), "
                         + ("not both" if "run_dir" in out else "one of them"))
    if "model" in out:
        for key in ("ckpt", "ensemble"):
            if key in out:
                raise SystemExit(f"tripose.predict: {key}= goes with run_dir=: a model file holds the networks "
                                 f"it was exported with (tripose-export ... {key}=...)")
    if ("image" in out) == ("images" in out):
        raise SystemExit("tripose.predict: give one image (image=<file>) or a folder of them (images=<dir> "
                         "detections=<file> out=<dir>)" + (", not both" if "image" in out else ""))
    if "images" in out:
        return _check_folder_args(out)
    if "out" in out:
        raise SystemExit("tripose.predict: out=<dir> goes with images=<dir>: one image's answer is printed as JSON")
    if "K" not in out and "camera" not in out:
        raise SystemExit("tripose.predict: give the intrinsics, K=[fx,fy,cx,cy] or camera=<BOP camera.json>")
    if "detections" in out:
        if "bbox" in out or "center" in out:
            raise SystemExit("tripose.predict: give the boxes as bbox=... or detections=<file>, not both")
        if not isinstance(out.get("image_id"), int):
            raise SystemExit("tripose.predict: detections=<file> needs image_id=<n> (and scene_id=<n> where image ids repeat)")
    elif "bbox" not in out and "center" not in out:
        raise SystemExit("tripose.predict: give bbox=[x,y,w,h] (or center=[u,v] with a depth image, or detections=<file>)")
    if "draw" in out:  # before the run loads: a wrong name should not cost a prediction
        from tripose.analysis.overlay import check_image_path

        try:
            check_image_path(out["draw"])
        except ValueError as e:
            raise SystemExit(f"tripose.predict: draw={e}") from None
    return out


def warn(message: str) -> None:
    """A warning for the CLI's user, on stderr (stdout carries the JSON alone)."""
    print(f"tripose.predict: warning: {message}", file=sys.stderr)


def _check_folder_args(out: dict) -> dict:
    """The folder mode's arguments: detections and out are needed, one image's keys are not."""
    for key, what in (("detections", "<BOP detections.json> (the boxes of its images)"), ("out", "<dir> (where the results go)")):
        if key not in out:
            raise SystemExit(f"tripose.predict: images=<dir> needs {key}={what}")
    for key in ("bbox", "center", "image_id", "scene_id"):
        if key in out:
            raise SystemExit(f"tripose.predict: {key}= is for one image; with images=<dir> the detections file gives "
                             "each image's boxes")
    if "camera" in out:
        raise SystemExit("tripose.predict: with images=<dir>, K comes from each BOP scene's scene_camera.json or K=[fx,fy,cx,cy]")
    if "draw" in out and Path(out["draw"]).suffix.lower() in (".png", ".jpg", ".jpeg"):
        raise SystemExit(f"tripose.predict: with images=<dir>, draw=<dir> is the folder of the pictures, one per image: "
                         f"not {out['draw']}")
    return out


def read_rgb(path: str) -> np.ndarray:
    """The (H, W, 3) uint8 RGB image of a colour image file (:func:`tripose.data.images.read_rgb`:
    grayscale and float refused, alpha dropped and 16-bit colour scaled with a warning on stderr)."""
    from tripose.data.images import read_rgb as read

    try:
        return read(path, warn)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"tripose.predict: {e}") from None


def intrinsics(args: dict) -> tuple[np.ndarray, float]:
    """(K, depth scale in metres per unit) from ``K=`` ([fx, fy, cx, cy], a 3x3 matrix or its 9
    entries row by row: :func:`tripose.geometry.camera.as_intrinsics`) or a BOP ``camera=`` file."""
    from tripose.geometry.camera import as_intrinsics

    scale = 0.001
    if "camera" in args:
        try:
            cam = json.loads(Path(args["camera"]).read_text())
            K = as_intrinsics([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1]])
            scale = float(cam.get("depth_scale", 1.0)) * 0.001  # BOP: depth unit in mm
        except KeyError as e:
            raise SystemExit(f"tripose.predict: camera {args['camera']} lacks {e} "
                             "(a BOP camera.json holds fx, fy, cx, cy)") from None
        except (OSError, ValueError) as e:
            raise SystemExit(f"tripose.predict: cannot read camera {args['camera']}: {e}") from None
    if "K" in args:
        try:
            K = as_intrinsics(args["K"])
        except ValueError as e:
            raise SystemExit(f"tripose.predict: {e}") from None
    return K, float(args.get("depth_scale", scale))


def detection_boxes(args: dict) -> tuple[list[list[float]], list[dict]]:
    """The boxes of ``image_id`` (and ``scene_id``) in the ``detections`` file, with each one's
    detector fields for the answer."""
    from tripose.data.detections import read_detections

    try:
        dets = read_detections(args["detections"])
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"tripose.predict: {e}") from None
    im, scene = args["image_id"], args.get("scene_id")
    found = {k: v for k, v in dets.items() if k[1] == im and (scene is None or k[0] == scene)}
    if len(found) > 1:
        raise SystemExit(f"tripose.predict: image_id={im} is in scenes {sorted(k[0] for k in found)} of "
                         f"{args['detections']}: give scene_id=<n>")
    if not found:
        where = f"scene {scene} image {im}" if scene is not None else f"image {im}"
        raise SystemExit(f"tripose.predict: {args['detections']} has no detection of {where}")
    ds = next(iter(found.values()))
    return [list(d.bbox) for d in ds], [{"score": d.score, "category_id": d.obj_id} for d in ds]


def load_predictor(args: dict):
    """The Predictor of ``model=`` (a model file) or ``run_dir=`` (a run), with ``k``, ``device``
    and ``refine`` as given."""
    from tripose.predictor import Predictor
    from tripose.run.folders import parse_members

    refine = args.get("refine")
    with contextlib.redirect_stdout(sys.stderr):  # stdout carries the JSON alone
        if "model" in args:
            return Predictor.load(args["model"], device=str(args.get("device", "auto")),
                                  pose_refine=None if refine is None else str(refine), k=int(args["k"]) if "k" in args else None)
        return Predictor.from_run(args["run_dir"], str(args.get("ckpt", "best")), k=int(args["k"]) if "k" in args else None,
                                  device=str(args.get("device", "auto")), ensemble=parse_members(args.get("ensemble")),
                                  pose_refine=None if refine is None else str(refine))


@contextlib.contextmanager
def predictor_warnings():
    """The Predictor's warnings as the CLI's own lines on stderr, each message once; others as
    Python shows them."""
    from tripose.predictor import PredictorWarning

    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", PredictorWarning)  # each shown; the Predictor gives its own once
            yield
    finally:
        # After the recording ends (inside it, showing a warning would record it again).
        shown = set()
        for w in caught:
            if not issubclass(w.category, PredictorWarning):
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
            elif str(w.message) not in shown:
                shown.add(str(w.message))
                warn(str(w.message))


def predict_images(args: dict) -> dict:
    """``images=<dir> detections=<file> out=<dir> [draw=<dir>]``: every detection's pose, written
    as BOP results and JSON lines (:mod:`tripose.run.predict_folder`); returns a summary, printed."""
    from tripose.data.detections import read_detections
    from tripose.data.image_folder import ImageFolder
    from tripose.geometry.camera import as_intrinsics
    from tripose.run.folders import RunDirError
    from tripose.run.predict_folder import predict_folder

    try:
        K = as_intrinsics(args["K"]) if "K" in args else None
        folder = ImageFolder(args["images"], K=K, depth_scale=args.get("depth_scale"), depth_dir=args.get("depth"))
        with predictor_warnings():
            p = load_predictor(args)
            dets = read_detections(args["detections"], obj_ids=p.obj_ids)
            res = predict_folder(p, folder, dets, args["detections"], args["out"], args.get("draw"), warn)
    except (RunDirError, ValueError, FileNotFoundError) as e:
        raise SystemExit(f"tripose.predict: {e}") from None
    summary = {"images": res.images, "detections": res.detections, "detections_per_s": round(res.per_second, 2),
               "csv": str(res.csv), "jsonl": str(res.jsonl), "drawings": len(res.drawings)}
    print(json.dumps(summary))
    return summary


def main(argv: list[str] | None = None) -> list[dict] | dict:
    args = parse(sys.argv[1:] if argv is None else argv)
    refine = args.get("refine")
    if refine is not None and refine not in REFINE:
        raise SystemExit(f"tripose.predict: refine={refine}: must be one of {', '.join(REFINE)}")
    if "images" in args:
        return predict_images(args)
    extra = None
    if "detections" in args:
        args["bbox"], extra = detection_boxes(args)
    K, scale = intrinsics(args)
    rgb = read_rgb(args["image"])
    depth = None
    if "depth" in args:
        from tripose.data.images import read_depth

        try:
            depth = read_depth(args["depth"], scale)
        except (FileNotFoundError, ValueError) as e:
            raise SystemExit(f"tripose.predict: {e}") from None
    from tripose.run.folders import RunDirError
    from tripose.run.outputs import rounded

    try:
        with predictor_warnings():
            p = load_predictor(args)
            if "draw" in args and getattr(p, "meshes", None) is None:
                raise SystemExit(f"tripose.predict: draw={args['draw']}: this run's meshes are not available "
                                 "(the Predictor holds no object models), so no pose can be drawn: run without draw=")
            out = p.predict(rgb, K, bbox=args.get("bbox"), center=args.get("center"), depth=depth)
    except (RunDirError, ValueError, FileNotFoundError) as e:
        raise SystemExit(f"tripose.predict: {e}") from None
    res = [rounded(o.to_dict()) for o in (out if isinstance(out, list) else [out])]
    if extra is not None:  # the detector's own fields beside tripose's answer
        res = [{**r, "detector": e} for r, e in zip(res, extra)]
    if "draw" in args:
        draw(args["draw"], rgb, K, p.meshes, [o.to_dict() for o in (out if isinstance(out, list) else [out])])
    print(json.dumps(res if isinstance(out, list) else res[0]))
    return res


def draw(path: str, rgb: np.ndarray, K: np.ndarray, meshes: list[trimesh.Trimesh], predictions: list[dict]) -> None:
    """Writes ``rgb`` with each prediction's outline, axes and name (" refined" where it was) drawn
    over it, each in a colour of its own.

    Args:
        path: the image file; rgb: (H, W, 3) uint8; K: (3, 3).
        meshes: trimesh meshes by object index, metres, in the predictions' object frame.
        predictions: dicts with obj, name, R (3, 3), t (3,), and optionally refined.
    """
    from tripose.analysis.overlay import draw_predictions, save_image

    img = draw_predictions(rgb, K, meshes, predictions)
    try:
        save_image(img, path)
    except OSError as e:
        raise SystemExit(f"tripose.predict: draw={path}: cannot write it ({e})") from None
    print(f"tripose.predict: drew {len(predictions)} detection(s) on {path}", file=sys.stderr)


def cli() -> None:
    """The ``tripose-predict`` console script: any error in one line (``--verbose`` keeps the
    traceback, :mod:`tripose.run.errors`); ``image=~/photo.png`` has its home folder written out."""
    from tripose.run.errors import one_line_errors, take_verbose_flag
    from tripose.run.overrides import expand_home

    take_verbose_flag()
    expand_home(sys.argv)
    with one_line_errors("tripose.predict"):
        main()


if __name__ == "__main__":
    cli()
