"""Image files as the Predictor takes them: colour as (H, W, 3) uint8 RGB, depth as metres, with
the checks that catch what a user's files commonly get wrong (grayscale, alpha, 16-bit colour,
a missing file), each named with the file."""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np


def read_image(path: str | Path, what: str, flags: int) -> np.ndarray:
    """The file as OpenCV reads it with ``flags``; FileNotFoundError or ValueError naming it (``what``: how
    to call it in the message, e.g. ``image``)."""
    if not Path(path).is_file():  # before OpenCV, which prints a warning of its own for a missing file
        raise FileNotFoundError(f"{what} {path} not found")
    img = cv2.imread(str(path), flags)
    if img is None:
        raise ValueError(f"cannot read {what} {path} (missing or not an image)")
    return img


def read_rgb(path: str | Path, warn: Callable[[str], None]) -> np.ndarray:
    """The (H, W, 3) uint8 RGB image of a colour image file; ``warn`` is told what was accepted
    with a change.

    The file is read as stored first, since reading it as colour would silently turn a grayscale
    image into three equal channels and drop an alpha channel. Grayscale (one channel, which
    OpenCV gives for a single-channel file) and float images are refused; an alpha channel is
    dropped with a warning (transparent pixels keep their stored colour); 16-bit colour is read
    as value / 257 (the full 16-bit range onto 0..255, exact for 8-bit values stored as 16 bits),
    with a warning, one more where the values use only 12 bits or fewer and so come out dark.
    """
    raw = read_image(path, "image", cv2.IMREAD_UNCHANGED)
    if raw.ndim == 2 or raw.shape[2] == 1:
        raise ValueError(f"image {path} has one channel (grayscale): tripose needs the colour RGB image the camera gave")
    if raw.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"image {path} holds {raw.dtype} values: give an 8-bit (or 16-bit) colour image")
    if raw.shape[2] == 4:
        warn(f"image {path} has an alpha channel: it is dropped, and transparent pixels keep their stored colour "
             "(often black or white, not the scene)")
    # Read again as colour for the pixels: as before, EXIF orientation applies (the unchanged
    # read ignores it) and the alpha channel goes; ANYDEPTH keeps 16 bits for the rule below.
    img = read_image(path, "image", cv2.IMREAD_COLOR | cv2.IMREAD_ANYDEPTH)
    if img.dtype == np.uint16:
        top = int(img.max())
        dark = "" if top >= 4096 else (f"; its largest value is {top} (10- or 12-bit data?), so it comes out dark: "
                                        "give an 8-bit image")
        warn(f"image {path} is 16-bit colour: read as 8-bit by value / 257 (65535 -> 255){dark}")
        img = np.round(img / 257.0).astype(np.uint8)
    if (img[..., 0] == img[..., 1]).all() and (img[..., 1] == img[..., 2]).all():
        warn(f"image {path} has R = G = B everywhere: a grayscale image saved as colour? tripose needs the colour "
             "image the camera gave")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_depth(path: str | Path, scale: float) -> np.ndarray:
    """(H, W) float32 metres of a one-channel depth image whose values times ``scale`` are metres."""
    depth = read_image(path, "depth image", cv2.IMREAD_UNCHANGED)
    if depth.ndim != 2:
        raise ValueError(f"depth image {path} must have one channel, got {depth.shape}")
    return depth.astype(np.float32) * np.float32(scale)
