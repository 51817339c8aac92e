"""Prediction entry point: object and 6D pose of detections in an image, printed as JSON.

``python -m tripose.predict run_dir=<run> image=<rgb.png> (K=[fx,fy,cx,cy] | camera=<camera.json>)
bbox=[x,y,w,h] [center=[u,v]] [depth=<depth.png> depth_scale=0.001] [ckpt=best] [k=<n>] [ensemble=<run>,...]``

``bbox`` and ``center`` may also be lists of them (``bbox=[[...],[...]]``). ``camera`` is a BOP
``camera.json`` (fx, fy, cx, cy, depth_scale); a depth PNG's values times ``depth_scale`` are
metres (BOP's camera.json gives it in millimetres per unit, which is read as such). Detections
are matched as the run's test was (its ``retrieval`` group); ``k`` answers per detection, the best
and its alternatives (default: the run's ``retrieval.k``, at least 5).
"""
from __future__ import annotations

import contextlib
import difflib
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import yaml

KEYS = ("run_dir", "image", "K", "camera", "bbox", "center", "depth", "depth_scale", "ckpt", "k", "device",
        "detections", "image_id", "scene_id", "ensemble")
USAGE = """usage: tripose-predict run_dir=<run> image=<rgb.png> (K=[fx,fy,cx,cy] | camera=<camera.json>)
                      bbox=[x,y,w,h] [center=[u,v]] [depth=<depth.png> depth_scale=0.001] [ckpt=best] [k=<n>]
                      [device=auto|cpu|cuda] [ensemble=<run>[,<run>...]]
       tripose-predict ... detections=<BOP detections.json> image_id=<n> [scene_id=<n>]   (instead of bbox)
       (or python -m tripose.predict ...)

The object and 6D pose (R, t in metres, camera frame) of each detection, printed as JSON.
bbox and center may be lists of them (bbox=[[...],[...]]): a frame's detections in one call.
A box running past the image border is clipped to it. camera is a BOP camera.json.
detections takes the boxes of one image (image_id, and scene_id where image ids repeat across
scenes) from a BOP default-detection file; each answer then carries the detector's score and
category_id. ensemble joins other runs (e.g. other seeds of the same recipe): their best
checkpoints' descriptors are matched beside the run's.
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
        out[k] = yaml.safe_load(v) if k not in ("run_dir", "image", "depth", "camera", "ckpt", "device", "detections",
                                                 "ensemble") else v
    for req in ("run_dir", "image"):
        if req not in out:
            raise SystemExit(f"tripose.predict: {req}=... is required")
    if "K" not in out and "camera" not in out:
        raise SystemExit("tripose.predict: give the intrinsics, K=[fx,fy,cx,cy] or camera=<BOP camera.json>")
    if "detections" in out:
        if "bbox" in out or "center" in out:
            raise SystemExit("tripose.predict: give the boxes as bbox=... or detections=<file>, not both")
        if not isinstance(out.get("image_id"), int):
            raise SystemExit("tripose.predict: detections=<file> needs image_id=<n> (and scene_id=<n> where image ids repeat)")
    elif "bbox" not in out and "center" not in out:
        raise SystemExit("tripose.predict: give bbox=[x,y,w,h] (or center=[u,v] with a depth image, or detections=<file>)")
    return out


def read_image(path: str, what: str, flags: int) -> np.ndarray:
    img = cv2.imread(path, flags)
    if img is None:
        raise SystemExit(f"tripose.predict: cannot read {what} {path} (missing or not an image)")
    return img


def intrinsics(args: dict) -> tuple[np.ndarray, float]:
    """(K, depth scale in metres per unit) from ``K=`` or a BOP ``camera=`` file."""
    scale = 0.001
    if "camera" in args:
        try:
            cam = json.loads(Path(args["camera"]).read_text())
            K = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1]], np.float64)
            scale = float(cam.get("depth_scale", 1.0)) * 0.001  # BOP: depth unit in mm
        except KeyError as e:
            raise SystemExit(f"tripose.predict: camera {args['camera']} lacks {e} "
                             "(a BOP camera.json holds fx, fy, cx, cy)") from None
        except (OSError, ValueError) as e:
            raise SystemExit(f"tripose.predict: cannot read camera {args['camera']}: {e}") from None
    if "K" in args:
        k = args["K"]
        if not (isinstance(k, list) and len(k) == 4):
            raise SystemExit(f"tripose.predict: K must be [fx, fy, cx, cy], got {k!r}")
        K = np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1]], np.float64)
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


def main(argv: list[str] | None = None) -> list[dict]:
    args = parse(sys.argv[1:] if argv is None else argv)
    extra = None
    if "detections" in args:
        args["bbox"], extra = detection_boxes(args)
    K, scale = intrinsics(args)
    rgb = cv2.cvtColor(read_image(args["image"], "image", cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    depth = None
    if "depth" in args:
        depth = read_image(args["depth"], "depth image", cv2.IMREAD_UNCHANGED)
        if depth.ndim != 2:
            raise SystemExit(f"tripose.predict: depth image {args['depth']} must have one channel, got {depth.shape}")
        depth = depth.astype(np.float32) * scale
    from tripose.predictor import Predictor
    from tripose.run.folders import RunDirError, parse_members

    try:
        with contextlib.redirect_stdout(sys.stderr):  # stdout carries the JSON alone
            p = Predictor.from_run(args["run_dir"], str(args.get("ckpt", "best")), k=int(args["k"]) if "k" in args else None,
                                   device=str(args.get("device", "auto")), ensemble=parse_members(args.get("ensemble")))
            out = p.predict(rgb, K, bbox=args.get("bbox"), center=args.get("center"), depth=depth)
    except (RunDirError, ValueError) as e:
        raise SystemExit(f"tripose.predict: {e}") from None
    res = [_rounded(o.to_dict()) for o in (out if isinstance(out, list) else [out])]
    if extra is not None:  # the detector's own fields beside tripose's answer
        res = [{**r, "detector": e} for r, e in zip(res, extra)]
    print(json.dumps(res if isinstance(out, list) else res[0]))
    return res


def _rounded(x, digits: int = 6):
    """Floats rounded for printing (1e-6 is a micrometre, or a millionth of a rotation's entry)."""
    if isinstance(x, float):
        return round(x, digits)
    if isinstance(x, dict):
        return {k: _rounded(v, digits) for k, v in x.items()}
    if isinstance(x, list):
        return [_rounded(v, digits) for v in x]
    return x


def cli() -> None:
    """The ``tripose-predict`` console script."""
    main()


if __name__ == "__main__":
    cli()
