"""The frames of a folder of images, for predicting over many at once.

Three layouts are read:

- a BOP split (``test/``): scene folders ``NNNNNN`` each with ``rgb/`` (or ``gray/``), optional
  ``depth/`` and ``scene_camera.json`` (``cam_K`` and ``depth_scale`` per image);
- one BOP scene folder (``rgb/`` and ``scene_camera.json`` in it; its scene id from its name);
- plain image files (PNG, JPEG, TIFF), their image id the number their name ends with
  (``000042.png``, ``frame_42.jpg`` -> 42), with one K for all; depth images, where given, in
  another folder under the same names.

Nothing is read until a frame is asked for (:meth:`ImageFolder.read`).
"""
from __future__ import annotations

import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tripose.data.images import read_depth, read_rgb

#: The image files a plain folder's frames are.
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff")


@dataclass(frozen=True)
class Frame:
    """One image of the folder.

    Attributes:
        scene_id: the BOP scene (None: a plain folder, whose images are told apart by image id alone).
        image_id: the image's id; rgb: its colour file; depth: its depth file (None: none).
        K: (3, 3) its intrinsics; depth_scale: metres per stored depth unit.
    """

    scene_id: int | None
    image_id: int
    rgb: Path
    depth: Path | None
    K: np.ndarray
    depth_scale: float


def _image_files(folder: Path) -> dict[str, Path]:
    return {p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()}


def _trailing_id(path: Path) -> int | None:
    m = re.search(r"(\d+)$", path.stem)
    return int(m.group(1)) if m else None


class ImageFolder:
    """The frames of a folder (see the module's layouts).

    Args:
        root: the folder.
        K: (3, 3) intrinsics for every image: needed for plain images, and replaces BOP's cam_K.
        depth_scale: metres per depth unit for every image (default: BOP's ``depth_scale`` x 1 mm,
            0.001 for plain images).
        depth_dir: plain images only: the folder of their depth images (same names).
        use_depth: read the depth images where there are (False: colour only).

    Raises:
        FileNotFoundError: no such folder, or nothing to read in it (the message says what was looked for).
        ValueError: a scene_camera.json that cannot be read or lacks an image's cam_K; plain images
            without K; two images with one id.
    """

    def __init__(self, root: str | Path, K: np.ndarray | None = None, depth_scale: float | None = None,
                 depth_dir: str | Path | None = None, use_depth: bool = True) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"images={self.root}: no such folder")
        self._K = None if K is None else np.asarray(K, np.float64)
        self._scale, self._use_depth = depth_scale, use_depth
        scenes = sorted(p for p in self.root.iterdir() if p.is_dir() and p.name.isdigit() and (p / "scene_camera.json").is_file())
        if scenes:
            self.layout = "bop split"
            self.frames = [f for s in scenes for f in self._scene(s, int(s.name))]
        elif (self.root / "scene_camera.json").is_file():
            self.layout = "bop scene"
            self.frames = self._scene(self.root, int(self.root.name) if self.root.name.isdigit() else 0)
        else:
            self.layout = "images"
            self.frames = self._plain(None if depth_dir is None else Path(depth_dir))
        if not self.frames:
            raise FileNotFoundError(f"images={self.root}: no images found (a BOP split of NNNNNN/rgb/ scene folders, a "
                                    f"BOP scene with rgb/ and scene_camera.json, or {', '.join(IMAGE_SUFFIXES)} files)")
        self._by_id: dict[tuple[int | None, int], Frame] = {}
        for f in self.frames:
            key = (f.scene_id, f.image_id)
            if key in self._by_id:
                raise ValueError(f"images={self.root}: {self._by_id[key].rgb.name} and {f.rgb.name} have the same image id "
                                 f"{f.image_id}")
            self._by_id[key] = f

    def _scene(self, folder: Path, scene_id: int) -> list[Frame]:
        cam_path = folder / "scene_camera.json"
        try:
            cams = json.loads(cam_path.read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"{cam_path}: cannot be read as JSON ({e})") from None
        if not isinstance(cams, dict):
            raise ValueError(f"{cam_path}: must map image ids to cameras (BOP's scene_camera.json)")
        colour = folder / "rgb" if (folder / "rgb").is_dir() else folder / "gray"
        if not colour.is_dir():
            raise FileNotFoundError(f"{folder}: no rgb/ folder of images")
        depths = _image_files(folder / "depth") if self._use_depth and (folder / "depth").is_dir() else {}
        out = []
        for stem, path in _image_files(colour).items():
            if not stem.isdigit():
                continue
            cam = cams.get(str(int(stem)))
            K = self._K
            if K is None:
                if not isinstance(cam, dict) or "cam_K" not in cam:
                    raise ValueError(f"{cam_path}: no cam_K for image {int(stem)} ({path}); or give K=")
                K = np.asarray(cam["cam_K"], np.float64).reshape(3, 3)
            scale = self._scale if self._scale is not None else float((cam or {}).get("depth_scale", 1.0)) * 0.001
            out.append(Frame(scene_id, int(stem), path, depths.get(stem), K, scale))
        return out

    def _plain(self, depth_dir: Path | None) -> list[Frame]:
        files = _image_files(self.root)
        if files and self._K is None:
            raise ValueError(f"images={self.root} holds plain image files: give their intrinsics, K=[fx,fy,cx,cy]")
        if depth_dir is not None and not depth_dir.is_dir():
            raise FileNotFoundError(f"depth={depth_dir}: no such folder")
        depths = _image_files(depth_dir) if depth_dir is not None and self._use_depth else {}
        out = []
        for k, (stem, path) in enumerate(files.items()):
            image_id = _trailing_id(path)
            out.append(Frame(None, k if image_id is None else image_id, path, depths.get(stem), self._K,
                             0.001 if self._scale is None else self._scale))
        return out

    def __len__(self) -> int:
        return len(self.frames)

    def frame(self, scene_id: int, image_id: int) -> Frame | None:
        """The frame of a (scene, image) id pair (a plain folder's by image id alone); None: not here."""
        return self._by_id.get((scene_id, image_id)) or self._by_id.get((None, image_id))

    def read(self, frame: Frame, warn: Callable[[str], None]) -> tuple[np.ndarray, np.ndarray | None]:
        """(rgb (H, W, 3) uint8, depth (H, W) metres or None) of a frame; ``warn`` hears of what was
        read with a change (an alpha channel, 16-bit colour)."""
        rgb = read_rgb(frame.rgb, warn)
        depth = None if frame.depth is None else read_depth(frame.depth, frame.depth_scale)
        if depth is not None and depth.shape != rgb.shape[:2]:
            raise ValueError(f"depth image {frame.depth} is {depth.shape[1]}x{depth.shape[0]}, colour {frame.rgb} is "
                             f"{rgb.shape[1]}x{rgb.shape[0]}")
        return rgb, depth
