"""In-plane rotation of patches: image, depth, mask, normals and the pose, kept consistent.

A patch is centred on the object's projection on the optical axis, so turning the image about
its centre by ``a`` is exactly what a camera rolled about its optical axis by ``a`` would see:
the object-to-camera rotation becomes ``Rz(a) R``. Surface normals, being camera-frame vectors,
turn with it. Pixels that come from outside the patch are background (mask 0, depth far) and
get filled by the background generators afterwards.
"""
from __future__ import annotations

import math

import torch
from kornia.geometry.transform import warp_affine

from tripose.geometry.quaternion import quaternion_multiply


def z_quaternion(angle: torch.Tensor) -> torch.Tensor:
    """Rotation about the camera's optical axis (z) by ``angle`` radians; (B,) -> (B, 4) (w, x, y, z)."""
    h = angle / 2
    z = torch.zeros_like(h)
    return torch.stack([torch.cos(h), z, z, torch.sin(h)], dim=-1)


def rotate_pose(q: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Object-to-camera rotations after rolling the camera: ``Rz(angle) R``.

    Args:
        q: (B, 4) quaternions (w, x, y, z).
        angle: (B,) radians.

    Returns:
        (B, 4) quaternions.
    """
    return quaternion_multiply(z_quaternion(angle.to(q.dtype)), q)


def _affine(angle: torch.Tensor, size: int) -> torch.Tensor:
    """(B, 2, 3) pixel maps p' = A (p - c) + c with A the 2-D rotation by ``angle`` about the centre.

    Image x runs right and y down like the camera's x and y, so this A is the upper-left block
    of Rz(angle): the same convention as :func:`rotate_pose`.
    """
    c, s = torch.cos(angle), torch.sin(angle)
    ctr = (size - 1) / 2
    row0 = torch.stack([c, -s, ctr - c * ctr + s * ctr], dim=-1)
    row1 = torch.stack([s, c, ctr - s * ctr - c * ctr], dim=-1)
    return torch.stack([row0, row1], dim=1).float()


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

    Args:
        rgb: (B, 3, S, S) colour in [0, 1].
        depth: (B, 1, S, S) normalised depth (1 = far).
        mask: (B, 1, S, S) bool object pixels.
        angle: (B,) radians.
        normals: optional (B, 3, S, S) camera-frame unit normals (0 where unknown).

    Returns:
        (rgb, depth, mask, normals) rotated; normals None when not given.
    """
    size = rgb.shape[-1]
    M = _affine(angle, size)
    rgb_r = warp_affine(rgb.float(), M, (size, size), mode="bilinear", padding_mode="zeros")
    # Nearest-neighbour fields in one pass; depth is carried as (1 - depth) so padding means far.
    fields = [1 - depth.float(), mask.float()] + ([normals.float()] if normals is not None else [])
    out = warp_affine(torch.cat(fields, dim=1), M, (size, size), mode="nearest", padding_mode="zeros")
    depth_r = 1 - out[:, :1]
    mask_r = out[:, 1:2] > 0.5
    normals_r = None
    if normals is not None:
        n = out[:, 2:5]
        c, s = torch.cos(angle)[:, None, None], torch.sin(angle)[:, None, None]
        nx, ny = n[:, 0], n[:, 1]
        normals_r = torch.stack([c * nx - s * ny, s * nx + c * ny, n[:, 2]], dim=1)
    return rgb_r.clamp(0, 1), depth_r, mask_r, normals_r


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
