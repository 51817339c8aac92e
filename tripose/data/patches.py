"""Patches: the cube around the object centre cut from a view, and the network's input.

A patch is cut in two steps so that random background fills can happen in between:
:func:`extract` gives raw arrays (colour in [0, 1], depth normalised in the cube, object mask),
:class:`InputFormat` normalises colour, derives normals from depth and stacks the requested
channels.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import torch

from tripose.data.view import View

#: Channel names and how many network input planes each gives.
CHANNELS: dict[str, int] = {"rgb": 3, "depth": 1, "normals": 3}


@dataclass
class RawPatch:
    """A patch before standardisation.

    Attributes:
        rgb: (3, S, S) float32 colour in [0, 1].
        depth: (1, S, S) float32 depth normalised to [0, 1] inside the cube (0 = front face,
            1 = back face, beyond or missing = 1).
        mask: (1, S, S) bool object pixels.
    """

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray


def check_channels(channels: Sequence[str]) -> int:
    """Validates channel names; returns the number of input planes."""
    if len(channels) == 0:
        raise ValueError("patch.channels must name at least one of " + ", ".join(CHANNELS))
    for c in channels:
        if c not in CHANNELS:
            raise ValueError(f"patch.channels: unknown channel {c!r}; choose from {sorted(CHANNELS)}")
    if len(set(channels)) != len(channels):
        raise ValueError(f"patch.channels: repeated channel in {list(channels)}")
    return sum(CHANNELS[c] for c in channels)


def cube_window(K: np.ndarray, center: np.ndarray, cube: float) -> tuple[float, float, float, float]:
    """Image window (u0, v0, u1, v1) in continuous pixel coordinates of the cube's front face.

    Args:
        K: (3, 3) intrinsics.
        center: (3,) object centre in the camera frame, metres.
        cube: cube side in metres.
    """
    u, v = (K[:2, :2] @ (center[:2] / center[2])) + K[:2, 2]
    hx = K[0, 0] * cube / 2 / center[2]
    hy = K[1, 1] * cube / 2 / center[2]
    return u - hx, v - hy, u + hx, v + hy


def _source_box(M: np.ndarray, big: int, shape: tuple[int, int], margin: int = 2) -> tuple[int, int, int, int]:
    """Integer source box (x0, y0, x1, y1), inside the image, that holds every pixel the warp by
    ``M`` (output pixel -> source pixel) of a ``big`` x ``big`` output reads; at least 1x1.

    The corners' images bound a homography's image of the square (the window never reaches the
    horizon), and ``margin`` covers the bilinear neighbours.
    """
    corners = M @ np.array([[0.0, big, 0.0, big], [0.0, 0.0, big, big], [1.0, 1.0, 1.0, 1.0]])
    xy = corners[:2] / corners[2]
    h, w = shape
    x0 = int(np.clip(np.floor(xy[0].min()) - margin, 0, w - 1))
    y0 = int(np.clip(np.floor(xy[1].min()) - margin, 0, h - 1))
    x1 = int(np.clip(np.ceil(xy[0].max()) + margin + 1, x0 + 1, w))
    y1 = int(np.clip(np.ceil(xy[1].max()) + margin + 1, y0 + 1, h))
    return x0, y0, x1, y1


def extract(
    view: View, center: np.ndarray, cube: float = 0.4, size: int = 64, rotate: np.ndarray | None = None,
    half: float | None = None,
) -> RawPatch:
    """Cuts the ``cube``-metre cube around ``center`` out of ``view`` as a ``size`` patch.

    The window is warped to an integer multiple of ``size`` with bilinear sampling, then
    area-averaged down, which anti-aliases large windows. Depth is averaged over valid
    pixels only, so missing depth (0) never drags an edge towards the camera. Pixels outside
    the image come out black, with missing depth and mask 0 (a centre near the border pads).

    Args:
        view: the image; depth in metres, 0 = missing.
        center: (3,) object centre, camera frame, metres.
        cube: cube side in metres.
        size: patch side in pixels.
        rotate: optional (3, 3) virtual camera rotation applied first (the image is mapped by
            the homography ``K rotate K^-1`` and depth re-measured along the new axis), e.g.
            :func:`tripose.geometry.camera.ray_to_axis_rotation` to view an off-axis object
            the way an on-axis template sees it.
        half: optional half side of the window in pixels (of the rotated image), centred on
            ``center``'s projection, instead of the cube's front face (box crops,
            :func:`box_crop`); depth is still normalised in the cube around ``center``.
    """
    K = np.asarray(view.K, np.float64)
    center = np.asarray(center, np.float64)
    H = np.eye(3)  # new-image pixel -> source pixel
    if rotate is not None:
        Rc = np.asarray(rotate, np.float64)
        center = Rc @ center
        H = K @ Rc.T @ np.linalg.inv(K)
    if center[2] <= cube / 2:
        raise ValueError(f"object centre at z={center[2]:.3f} m is inside the near half of the cube")
    u0, v0, u1, v1 = cube_window(K, center, cube)
    if half is not None:
        u, v = (u0 + u1) / 2, (v0 + v1) / 2
        u0, v0, u1, v1 = u - half, v - half, u + half, v + half
    k = max(1, math.ceil(max(u1 - u0, v1 - v0) / size))
    big = size * k
    sx, sy = big / (u1 - u0), big / (v1 - v0)
    # Output pixel centre j sits at continuous input coordinate u0 + (j + 0.5) / s.
    M = H @ np.array([[1 / sx, 0.0, u0 + 0.5 / sx], [0.0, 1 / sy, v0 + 0.5 / sy], [0.0, 0.0, 1.0]])
    # Only the source pixels under the window are read: convert and re-measure just those (the
    # whole frame cost 2-3x the warp itself), by shifting M onto that part of the image.
    x0, y0, x1, y1 = _source_box(M, big, view.depth.shape)
    M = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]]) @ M
    depth = view.depth[y0:y1, x0:x1].astype(np.float32)
    if rotate is not None:
        # A source pixel's point z * K^-1 (u, v, 1) has depth z * (Rc K^-1 (u, v, 1))_z after the turn.
        r = Rc[2] @ np.linalg.inv(K)
        uu = np.arange(x0, x1, dtype=np.float64)[None, :]
        vv = np.arange(y0, y1, dtype=np.float64)[:, None]
        depth = (depth * (r[0] * uu + r[1] * vv + r[2])).astype(np.float32)

    def warp(img: np.ndarray, flags: int) -> np.ndarray:
        return cv2.warpPerspective(
            img, M, (big, big), flags=flags | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )

    rgb = warp(view.rgb[y0:y1, x0:x1].astype(np.float32) / 255.0, cv2.INTER_LINEAR)
    valid = (depth > 0).astype(np.float32)
    # Nearest for depth: bilinear across a depth edge invents surfaces that do not exist.
    d = warp(depth, cv2.INTER_NEAREST)
    vd = warp(valid, cv2.INTER_NEAREST)
    m = warp(view.mask[y0:y1, x0:x1].astype(np.float32), cv2.INTER_NEAREST)
    area = lambda img: cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA) if k > 1 else img  # noqa: E731
    rgb, m = area(rgb), area(m)
    dsum, vsum = area(d * vd), area(vd)
    d = np.where(vsum > 1e-6, dsum / np.maximum(vsum, 1e-6), 0.0)
    return RawPatch(
        rgb=np.ascontiguousarray(rgb.transpose(2, 0, 1), np.float32),
        depth=normalize_depth(d, float(center[2]), cube)[None],
        mask=(m > 0.5)[None],
    )


def normalize_depth(depth: np.ndarray, z_center: float, cube: float) -> np.ndarray:
    """Maps metric depth to [0, 1] across the cube; outside and missing (0) clip to 1 (far)."""
    z = (depth - (z_center - cube / 2)) / cube
    return np.where(depth > 0, np.clip(z, 0.0, 1.0), 1.0).astype(np.float32)


def standardize_rgb(rgb: torch.Tensor, eps: float = 1e-4) -> torch.Tensor:
    """Zero mean, unit variance over each patch's colour (all three planes together).

    Standardising the planes jointly keeps hue while removing brightness and contrast.

    Args:
        rgb: (B, 3, S, S) colour.

    Returns:
        (B, 3, S, S) standardised colour.
    """
    mean = rgb.mean(dim=(1, 2, 3), keepdim=True)
    std = rgb.std(dim=(1, 2, 3), keepdim=True)
    return (rgb - mean) / (std + eps)


RGB_NORMS = ("patch", "fixed")
# Mean and spread of colour in [0, 1] used by the "fixed" normalisation (a uniform variable's).
_FIXED_MEAN, _FIXED_STD = 0.5, 0.29


def normalize_rgb(rgb: torch.Tensor, mode: str = "patch", out: torch.Tensor | None = None) -> torch.Tensor:
    """Colour as the network sees it.

    ``"patch"`` standardises each patch over its own pixels (:func:`standardize_rgb`), which makes
    the object's values depend on what surrounds it: a template on black and the same view on a
    bright background map the object to different numbers. ``"fixed"`` applies one affine map to
    every patch, so object pixels keep their values whatever the background; brightness changes
    are then left to augmentation.

    Args:
        rgb: (B, 3, S, S) colour in [0, 1].
        mode: one of :data:`RGB_NORMS`.
        out: optional (B, 3, S, S) tensor to write into.

    Returns:
        (B, 3, S, S) normalised colour (``out`` when given).
    """
    if mode == "patch":
        return standardize_rgb(rgb) if out is None else out.copy_(standardize_rgb(rgb))
    if mode == "fixed":
        if out is None or out.dtype == rgb.dtype:
            # (rgb - mean) / std, in two in-place passes over the output and no temporary.
            return torch.sub(rgb, _FIXED_MEAN, out=out).div_(_FIXED_STD)
        # Into another dtype (a bfloat16 batch): rgb / std - mean / std in one pass, computed in
        # rgb's precision and rounded once into ``out``.
        return torch.add(torch.tensor(-_FIXED_MEAN / _FIXED_STD, dtype=rgb.dtype), rgb, alpha=1 / _FIXED_STD, out=out)
    raise ValueError(f"patch.rgb_norm: unknown mode {mode!r}; choose from {list(RGB_NORMS)}")


@dataclass(frozen=True)
class InputFormat:
    """How raw patches become the network's input (config ``patch``).

    Attributes:
        channels: channel names from :data:`CHANNELS`, stacked in this order.
        rgb_norm: colour normalisation, see :func:`normalize_rgb`.
        cube: cube side in metres (the pixel spacing that normals need).
    """

    channels: tuple[str, ...] = ("rgb", "depth")
    rgb_norm: str = "patch"
    cube: float = 0.4

    def __post_init__(self) -> None:
        check_channels(self.channels)
        if self.rgb_norm not in RGB_NORMS:
            raise ValueError(f"patch.rgb_norm: unknown mode {self.rgb_norm!r}; choose from {list(RGB_NORMS)}")

    @property
    def needs_normals(self) -> bool:
        return "normals" in self.channels

    @property
    def needs_depth(self) -> bool:
        """Whether any channel is computed from depth."""
        return "depth" in self.channels or self.needs_normals

    def __call__(
        self, rgb: torch.Tensor, depth: torch.Tensor, normals: torch.Tensor | None = None, out: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Stacks the input planes.

        Args:
            rgb: (B, 3, S, S) colour in [0, 1].
            depth: (B, 1, S, S) normalised depth in [0, 1].
            normals: optional (B, 3, S, S) precomputed normals of ``depth``; computed when needed
                and not given.
            out: optional (B, C, S, S) tensor to write into (e.g. a slice of a batch buffer, of
                any floating dtype and memory layout), which saves stacking the planes and
                copying the stack.

        Returns:
            (B, C, S, S) input: ``out`` when given (in its dtype), else a float32 tensor.
        """
        planes = {"rgb": 3, "depth": 1, "normals": 3}
        total = sum(planes[c] for c in self.channels)
        if out is None:
            out = torch.empty((rgb.shape[0], total, *rgb.shape[-2:]), device=rgb.device)
        elif out.shape[1] != total:
            raise ValueError(f"out has {out.shape[1]} planes, the channels {list(self.channels)} make {total}")
        at = 0
        for c in self.channels:  # each part written straight into its planes: no temporaries, no stacking
            dst = out[:, at : at + planes[c]]
            if c == "rgb":
                normalize_rgb(rgb.float(), self.rgb_norm, out=dst)
            elif c == "depth":
                dst.copy_(depth)
            else:  # normals; names were checked in __post_init__
                if normals is None:
                    from tripose.data.normals import normals_from_depth

                    normals = normals_from_depth(depth, self.cube)
                dst.copy_(normals)
            at += planes[c]
        return out


def to_input(rgb: torch.Tensor, depth: torch.Tensor, channels: Sequence[str], rgb_norm: str = "patch", cube: float = 0.4) -> torch.Tensor:
    """Shorthand for ``InputFormat(channels, rgb_norm, cube)(rgb, depth)``."""
    return InputFormat(tuple(channels), rgb_norm, cube)(rgb, depth)
