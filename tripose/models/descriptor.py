"""The Wohlhart-Lepetit descriptor network (CVPR 2015), as used by Zakharov et al. (IROS 2017)."""
from __future__ import annotations

import torch
from torch import nn


def conv_out_side(size: int) -> int:
    """Spatial side after conv 8 -> pool 2 -> conv 5 -> pool 2 (valid convolutions)."""
    return ((size - 7) // 2 - 4) // 2


class DescriptorNet(nn.Module):
    """conv 16@8x8 -> max-pool 2 -> ReLU -> conv 7@5x5 -> max-pool 2 -> ReLU -> FC 256 -> ReLU -> FC D.

    Args:
        in_channels: input planes (3 for rgb, 4 for rgb+depth, ...).
        descriptor_dim: D, the descriptor length.
        patch_size: input side S; the first FC layer's width depends on it.
    """

    def __init__(self, in_channels: int = 4, descriptor_dim: int = 32, patch_size: int = 64) -> None:
        super().__init__()
        if in_channels < 1:
            raise ValueError(f"model.in_channels must be >= 1, got {in_channels}")
        if descriptor_dim < 1:
            raise ValueError(f"model.descriptor_dim must be >= 1, got {descriptor_dim}")
        side = conv_out_side(patch_size)
        if side < 1:
            raise ValueError(f"patch.size={patch_size} is too small for the network (needs >= 20 px)")
        self.in_channels, self.descriptor_dim, self.patch_size = in_channels, descriptor_dim, patch_size
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, 16, 8), nn.MaxPool2d(2), nn.ReLU(inplace=True),
            nn.Conv2d(16, 7, 5), nn.MaxPool2d(2), nn.ReLU(inplace=True),
        )
        self.head = nn.Sequential(
            nn.Flatten(), nn.Linear(7 * side * side, 256), nn.ReLU(inplace=True), nn.Linear(256, descriptor_dim)
        )
        # channels_last runs these small convolutions ~2x faster on CPU (docs/design-decisions.md, Speed).
        self.to(memory_format=torch.channels_last)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Maps patches (B, C, S, S) to descriptors (B, D)."""
        if x.ndim != 4 or x.shape[1] != self.in_channels or x.shape[-1] != self.patch_size or x.shape[-2] != self.patch_size:
            raise ValueError(
                f"DescriptorNet expects (B, {self.in_channels}, {self.patch_size}, {self.patch_size}), got {tuple(x.shape)}"
            )
        return self.head(self.features(x.contiguous(memory_format=torch.channels_last)))
