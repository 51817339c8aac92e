"""The packed-plane base of the background noises (kornia augmentations on the CPU) and its fast path.

The patches of a batch travel packed in one tensor, so that colour, depth and mask stay
consistent through kornia: ``(B, 5, S, S)`` = colour (3 planes, [0, 1]), normalised depth
(1 plane, 1 = far) and the object mask (1 plane, 0/1); see :func:`pack` and :func:`unpack`.
Every noise fills the pixels where the mask is 0 (normals, derived from depth later, follow
the filled depth). Parameters are drawn by ``generate_parameters`` from the noise's own seeded
generator and applied by ``apply_transform``, so ``noise(x, params=noise._params)`` replays a
batch exactly.
"""
from __future__ import annotations

from typing import Any

import torch
from kornia.augmentation import AugmentationBase2D


def pack(rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, 3, S, S) colour, (B, 1, S, S) depth, (B, 1, S, S) bool mask -> (B, 5, S, S) float32."""
    return torch.cat([rgb.float(), depth.float(), mask.float()], dim=1)


def unpack(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Inverse of :func:`pack`: (colour, depth, bool mask)."""
    return x[:, :3], x[:, 3:4], x[:, 4:5] > 0.5


def fill(
    rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor, bg_rgb: torch.Tensor, bg_depth: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Pastes backgrounds behind the object: (B, 3|1, S, S) each, ``mask`` bool; returns (rgb, depth)."""
    # lerp with a 0/1 weight returns either end exactly, and on the CPU it is about 3x faster
    # than a where() broadcasting a one-plane mask over the planes.
    m = mask.to(rgb.dtype)
    return torch.lerp(bg_rgb, rgb, m), torch.lerp(bg_depth, depth, m)


class BackgroundNoise(AugmentationBase2D):
    """Base class: fills the background of packed patches (see the module note).

    Subclasses implement :meth:`sample` (parameters for a batch, from ``self.generator``) and
    :meth:`draw` (the colour and depth backgrounds those parameters describe).

    Args:
        seed: seed of the noise's own generator.
    """

    #: Whether :meth:`draw` always returns values in [0, 1]: the filled planes then need no
    #: clamping (a full pass over the batch), the patches' own values being in [0, 1] too.
    draws_in_unit_range = False
    #: Whether :meth:`draw` reads only the parameters and the patches' shape, not their values:
    #: :meth:`fill_batch` then fills the unpacked planes directly, without packing them and
    #: without kornia's dispatch (the same draws and the same result, tested).
    draws_from_params = True

    def __init__(self, seed: int = 0) -> None:
        super().__init__(p=1.0, same_on_batch=False, keepdim=False)
        self.generator = torch.Generator().manual_seed(int(seed))

    def sample(self, batch: int, size: int) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def draw(self, params: dict[str, torch.Tensor], x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def reset(self) -> None:
        """Drops any state carried from call to call (called at each epoch's start, with the
        generator's reseeding, so that an epoch's draws depend on its seed alone)."""

    def generate_parameters(self, batch_shape: tuple[int, ...]) -> dict[str, torch.Tensor]:
        if len(batch_shape) != 4 or batch_shape[1] != 5:
            raise ValueError(f"background noises take packed (B, 5, S, S) patches, got {tuple(batch_shape)}")
        return self.sample(batch_shape[0], batch_shape[-1])

    def apply_transform(
        self, input: torch.Tensor, params: dict[str, torch.Tensor], flags: dict[str, Any], transform: torch.Tensor | None = None
    ) -> torch.Tensor:
        rgb, depth, mask = unpack(input)
        bg_rgb, bg_depth = self.draw(params, input)
        # Written straight into the packed output (no unpack-fill-pack copies); clamping the
        # filled planes clamps just the background, the patches' own values being in [0, 1].
        out = torch.empty_like(input)
        m = mask.to(input.dtype)
        torch.lerp(bg_rgb, rgb, m, out=out[:, :3])
        torch.lerp(bg_depth, depth, m, out=out[:, 3:4])
        if not self.draws_in_unit_range:
            out[:, :4].clamp_(0, 1)
        out[:, 4:] = input[:, 4:]
        return out

    def fill_batch(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Fills unpacked patches, as a call on ``pack(rgb, depth, mask)`` would.

        Args:
            rgb: (B, 3, S, S) float colour in [0, 1].
            depth: (B, 1, S, S) normalised depth.
            mask: (B, 1, S, S) bool object pixels.

        Returns:
            (rgb, depth), new tensors; the parameters drawn are kept in ``self._params`` as a
            kornia call keeps them.
        """
        if not self.draws_from_params:
            out = self(pack(rgb, depth, mask))
            return out[:, :3], out[:, 3:4]
        # Packing the planes and back cost about 3 ms of a 300-triplet batch's ~40.
        b, _, h, w = rgb.shape
        self._params = params = self.forward_parameters((b, 5, h, w))
        bg_rgb, bg_depth = self.draw(params, rgb)  # draw reads rgb's shape only
        rgb_out, depth_out = fill(rgb, depth, mask, bg_rgb, bg_depth)
        if not self.draws_in_unit_range:
            rgb_out.clamp_(0, 1), depth_out.clamp_(0, 1)
        return rgb_out, depth_out


class NoBackground(BackgroundNoise):
    """``noise=none``: leaves the renders' black background (colour 0, depth far)."""

    draws_from_params = False  # draw returns the patches' own planes

    def sample(self, batch: int, size: int) -> dict[str, torch.Tensor]:
        return {}

    def draw(self, params, x):
        return x[:, :3], x[:, 3:4]

    def fill_batch(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Leaves the patches as they are (black colour, far depth around the object): returns
        ``rgb`` and ``depth`` themselves."""
        return rgb, depth
