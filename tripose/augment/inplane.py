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
import torch.nn.functional as F
from kornia.geometry import create_meshgrid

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


def _sampling_grid(angle: torch.Tensor, size: int) -> torch.Tensor:
    """(B, S, S, 2) normalised source coordinates of a roll by ``angle`` about the patch centre.

    An output pixel p comes from A^T (p - c) + c, with A the 2-D rotation by ``angle`` (the
    upper-left block of Rz(angle), since image x runs right and y down like the camera's: the
    convention of :func:`rotate_pose`). With corner-aligned normalised coordinates the centre
    is 0 and both axes share one scale, so the map is A^T itself. Built directly rather than
    by ``affine_grid``'s batched product, which cost a third of the whole roll.
    """
    base = create_meshgrid(size, size, normalized_coordinates=True)[0]  # (S, S, 2) as (x, y)
    x, y = base[..., 0], base[..., 1]
    c, s = torch.cos(angle).float()[:, None, None], torch.sin(angle).float()[:, None, None]
    return torch.stack([c * x + s * y, c * y - s * x], dim=-1)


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
    grid = _sampling_grid(angle, rgb.shape[-1])  # one grid for both passes
    rgb_r = F.grid_sample(rgb.float(), grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    # Nearest-neighbour fields in one pass. Depth and mask share a plane, (1 - depth) + 2 mask:
    # padding (0) then means far background, and depth keeps float32's spacing in [2, 3], 2.4e-7
    # of the cube (0.1 um in a 40 cm cube).
    field = (1 - depth.float()).add_(mask, alpha=2)
    fields = field if normals is None else torch.cat([field, normals.float()], dim=1)
    out = F.grid_sample(fields, grid, mode="nearest", padding_mode="zeros", align_corners=True)
    mask_r = out[:, :1] > 1.5
    depth_r = (1 - out[:, :1]).add_(mask_r, alpha=2)
    normals_r = None
    if normals is not None:
        n = out[:, 1:4]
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
