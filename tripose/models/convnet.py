"""A wider descriptor CNN (option ``model=wide``) for real photos in clutter.

The paper's network has 16 and 7 feature maps; separating a real object from the clutter around
it needs more. Same contract as :class:`tripose.models.descriptor.DescriptorNet`, trained from
scratch (nothing can be downloaded): a strided 5x5 stem, then stages of conv 3x3 -> BatchNorm
-> max-pool 2 -> ReLU (the same function as ReLU then pool). The strided stem keeps the cost
near the paper network's.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn


class ConvNet(nn.Module):
    """Stem conv 5x5 / 2 (``widths[0]`` maps), then a conv 3x3 stage per further width; each
    stage ends with a max-pool 2; FC 256 -> D.

    Args:
        in_channels: input planes.
        descriptor_dim: D.
        patch_size: input side S (divisible by 2 ** (len(widths) + 1)).
        widths: feature maps of the stem and of each stage.
    """

    def __init__(
        self, in_channels: int = 3, descriptor_dim: int = 32, patch_size: int = 64, widths: Sequence[int] = (32, 64, 128)
    ) -> None:
        super().__init__()
        if in_channels < 1 or descriptor_dim < 1:
            raise ValueError(f"model.in_channels and model.descriptor_dim must be >= 1, got {in_channels}, {descriptor_dim}")
        n = len(widths) + 1  # halvings: the stem's stride, then one pool per width
        if len(widths) < 1 or patch_size % (2 ** n) or patch_size // (2 ** n) < 1:
            raise ValueError(f"patch.size={patch_size} must be a positive multiple of {2 ** n} for model.widths={list(widths)}")
        self.in_channels, self.descriptor_dim, self.patch_size = in_channels, descriptor_dim, patch_size
        layers: list[nn.Module] = []
        c = in_channels
        for i, w in enumerate(widths):
            conv = nn.Conv2d(c, w, 5, stride=2, padding=2, bias=False) if i == 0 else nn.Conv2d(c, w, 3, padding=1, bias=False)
            # Pool before the ReLU: max and ReLU commute (both monotone), so outputs and gradients
            # are bit-identical to conv -> BN -> ReLU -> pool, and the ReLU and its backward touch
            # a quarter of the pixels (the fp32 step on 2 cores: about 3% faster).
            layers += [conv, nn.BatchNorm2d(w), nn.MaxPool2d(2), nn.ReLU(inplace=True)]
            c = w
        side = patch_size // (2 ** n)
        self.features = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(c * side * side, 256), nn.ReLU(inplace=True), nn.Linear(256, descriptor_dim))
        self.to(memory_format=torch.channels_last)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Maps patches (B, C, S, S) to descriptors (B, D)."""
        if x.ndim != 4 or x.shape[1] != self.in_channels or x.shape[-2:] != (self.patch_size, self.patch_size):
            raise ValueError(f"ConvNet expects (B, {self.in_channels}, {self.patch_size}, {self.patch_size}), got {tuple(x.shape)}")
        return self.head(self.features(x.contiguous(memory_format=torch.channels_last)))
