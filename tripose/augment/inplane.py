"""In-plane rotation of patches: image, depth, mask, normals and the pose, kept consistent.

A patch is centred on the object's projection on the optical axis, so turning the image about
its centre by ``a`` is exactly what a camera rolled about its optical axis by ``a`` would see:
the object-to-camera rotation becomes ``Rz(a) R``. Surface normals, being camera-frame vectors,
turn with it. Pixels that come from outside the patch are background (mask 0, depth far) and
get filled by the background generators afterwards.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
import torch


def _inverse_maps(angle: torch.Tensor, size: int) -> np.ndarray:
    """(B, 2, 3) affine maps output pixel -> source pixel of a roll by ``angle`` about the centre.

    An output pixel p comes from A^T (p - c) + c, with A the 2-D rotation by ``angle`` (the
    upper-left block of Rz(angle), since image x runs right and y down like the camera's: the
    convention of :func:`tripose.geometry.quaternion.rotate_pose`) and c = ((S - 1) / 2, (S - 1) / 2) the patch centre.
    """
    a = angle.double().numpy()
    c, s = np.cos(a), np.sin(a)
    c0 = (size - 1) / 2
    return np.stack([np.stack([c, s, c0 - (c + s) * c0], -1), np.stack([-s, c, c0 - (c - s) * c0], -1)], 1)


def _warp(planes: np.ndarray, maps: np.ndarray, flags: int) -> np.ndarray:
    """Warps each (S, S[, C]) image of ``planes`` (B, S, S[, C <= 4]) by its inverse map; zeros outside."""
    # Split over two Python threads (OpenCV releases the GIL) this was 1.2-1.6x faster alone but
    # no faster inside make_batch, where the step's OpenMP threads hold the cores: one loop.
    out = np.empty_like(planes)
    size, warp, flags = planes.shape[1], cv2.warpAffine, flags | cv2.WARP_INVERSE_MAP
    for i in range(len(planes)):
        warp(planes[i], maps[i], (size, size), out[i], flags, cv2.BORDER_CONSTANT, 0)
    return out


def rotate_patches(
    rgb: torch.Tensor,
    depth: torch.Tensor,
    mask: torch.Tensor,
    angle: torch.Tensor,
    normals: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Rolls patches in-plane by ``angle`` (see the module note for the convention).

    Colour is resampled bilinearly; depth, mask and normals with nearest neighbours, so that
    no depth value or normal is invented by blending the object with the background.

    OpenCV warps each patch, all of a pixel's channels at once with fixed-point coordinates,
    colour as uint8: about 1.5x faster than one batched ``grid_sample``, which computed
    interpolation weights per pixel and plane (one tiled ``remap`` per channel and a tiled
    channels-last ``remap`` were both slower: transposition and allocation ate their gain).

    Args:
        rgb: (B, 3, S, S) colour, uint8 or float in [0, 1] (uint8 is rolled as such: a quarter
            of the bytes to move, and no precision lost that the stored patches have).
        depth: (B, 1, S, S) normalised depth (1 = far).
        mask: (B, 1, S, S) bool object pixels.
        angle: (B,) radians.
        normals: optional (B, 3, S, S) camera-frame unit normals (0 where unknown).

    Returns:
        (rgb float32 in [0, 1], depth, mask, normals) rotated, contiguous; normals None when
        not given.
    """
    b, _, size, _ = rgb.shape
    maps = _inverse_maps(angle, size)
    src = rgb if rgb.dtype == torch.uint8 else rgb.float()
    rolled = torch.from_numpy(_warp(src.permute(0, 2, 3, 1).contiguous().numpy(), maps, cv2.INTER_LINEAR))
    rgb_r = torch.empty((b, 3, size, size), dtype=torch.float32)
    if rgb.dtype == torch.uint8:  # to float, channels first and scaled in one pass
        torch.div(rolled.permute(0, 3, 1, 2), 255, out=rgb_r)
    else:
        rgb_r.copy_(rolled.permute(0, 3, 1, 2)).clamp_(0, 1)
    # Nearest-neighbour fields in one pass. Depth and mask share a plane, (1 - depth) + 2 mask:
    # the zero border then means far background, and depth keeps float32's spacing in [2, 3],
    # 2.4e-7 of the cube (0.1 um in a 40 cm cube).
    field = (1 - depth.float()).add_(mask, alpha=2)
    if normals is None:
        out = torch.from_numpy(_warp(field[:, 0].contiguous().numpy(), maps, cv2.INTER_NEAREST))[:, None]
    else:
        fields = torch.cat([field, normals.float()], dim=1).permute(0, 2, 3, 1).contiguous()
        out = torch.from_numpy(_warp(fields.numpy(), maps, cv2.INTER_NEAREST)).permute(0, 3, 1, 2).contiguous()
    mask_r = out[:, :1] > 1.5
    depth_r = (1 - out[:, :1]).add_(mask_r, alpha=2)
    normals_r = None
    if normals is not None:
        n = out[:, 1:4]
        c, s = torch.cos(angle)[:, None, None], torch.sin(angle)[:, None, None]
        nx, ny = n[:, 0], n[:, 1]
        normals_r = torch.stack([c * nx - s * ny, s * nx + c * ny, n[:, 2]], dim=1)
    return rgb_r, depth_r.contiguous(), mask_r.contiguous(), normals_r


def roll_masks(mask: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rolls masks alone as :func:`rotate_patches` rolls a patch's: (B, 1, S, S) bool, (B,)
    radians -> (B, 1, S, S) bool (nearest neighbour; what comes from outside is empty)."""
    planes = mask[:, 0].to(torch.uint8).contiguous().numpy()
    return torch.from_numpy(_warp(planes, _inverse_maps(angle, mask.shape[-1]), cv2.INTER_NEAREST))[:, None] > 0


class InplaneJitter:
    """Uniform random in-plane angles in [-max_deg, max_deg] (config ``augment.inplane_deg``).

    The rendered training views step in-plane by 15 degrees while test poses are continuous;
    +-7.5 degrees fills the gaps. With ``views.inplane=false`` a wider range can stand in for
    the rendered in-plane angles.
    """

    def __init__(self, max_deg: float = 7.5) -> None:
        if not 0 <= max_deg <= 180:
            raise ValueError(f"augment.inplane_deg must be in [0, 180], got {max_deg}")
        self.max_rad = math.radians(max_deg)

    def __call__(self, batch: int, generator: torch.Generator) -> torch.Tensor | None:
        """(batch,) angles in radians, or None when off."""
        if self.max_rad == 0:
            return None
        return (torch.rand(batch, generator=generator) * 2 - 1) * self.max_rad
