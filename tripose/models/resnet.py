"""A small residual descriptor CNN (option ``model=resnet``) for real photos in clutter.

``model=wide`` has three convolutions; telling a real object from its neighbours, under the
photo's light and texture, may need more depth at the same cost. This network keeps the wide
network's strided stem and its resolutions (64 -> 32 -> 16 -> 8 -> 4 for a 64-pixel patch) and
puts a residual block (two 3x3 convolutions with BatchNorm, a 1x1 projection where the shape
changes) at each stage: seven convolutions for about the compute of the wide network's three.
The head either flattens the last maps (``pool=flatten``, which keeps where things are in the
patch, as the paper's network does) or averages them (``pool=global``).
Same contract as :class:`tripose.models.descriptor.DescriptorNet`, trained from scratch.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

POOLS = ("flatten", "global")


class ResidualBlock(nn.Module):
    """conv 3x3 (stride) -> BN -> ReLU -> conv 3x3 -> BN, plus the input (projected by a strided
    1x1 conv and BN where the width or the side changes), then ReLU."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True),
            nn.Conv2d(c_out, c_out, 3, padding=1, bias=False), nn.BatchNorm2d(c_out),
        )
        self.skip = (nn.Identity() if stride == 1 and c_in == c_out else
                     nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride=stride, bias=False), nn.BatchNorm2d(c_out)))
        # The last BN of each block starts at zero: a block is the identity at first, which
        # steadies the start of training from scratch (Goyal et al., 2017).
        nn.init.zeros_(self.body[-1].weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.relu(self.body(x) + self.skip(x))


class ResNet(nn.Module):
    """Stem conv 5x5 / 2 (``widths[0]`` maps) and max-pool 2; a residual block per width (the
    first at the stem's width and side, each further one halving the side); FC 256 -> D.

    Args:
        in_channels: input planes.
        descriptor_dim: D.
        patch_size: input side S (divisible by 2 ** (len(widths) + 1)).
        widths: feature maps of the stem and of each block.
        pool: ``flatten`` (the last maps, in place, into the FC layer) or ``global`` (their
            average per map).
    """

    def __init__(
        self, in_channels: int = 3, descriptor_dim: int = 32, patch_size: int = 64, widths: Sequence[int] = (32, 64, 128),
        pool: str = "flatten",
    ) -> None:
        super().__init__()
        if in_channels < 1 or descriptor_dim < 1:
            raise ValueError(f"model.in_channels and model.descriptor_dim must be >= 1, got {in_channels}, {descriptor_dim}")
        if pool not in POOLS:
            raise ValueError(f"model.pool: unknown {pool!r}; choose from {list(POOLS)}")
        n = len(widths) + 1  # halvings: the stem's stride and pool, then one per further block
        if len(widths) < 1 or patch_size % (2 ** n) or patch_size // (2 ** n) < 1:
            raise ValueError(f"patch.size={patch_size} must be a positive multiple of {2 ** n} for model.widths={list(widths)}")
        self.in_channels, self.descriptor_dim, self.patch_size = in_channels, descriptor_dim, patch_size
        w0 = widths[0]
        layers: list[nn.Module] = [nn.Conv2d(in_channels, w0, 5, stride=2, padding=2, bias=False), nn.BatchNorm2d(w0),
                                   nn.ReLU(inplace=True), nn.MaxPool2d(2), ResidualBlock(w0, w0)]
        for c_in, c_out in zip(widths[:-1], widths[1:]):
            layers.append(ResidualBlock(c_in, c_out, stride=2))
        self.features = nn.Sequential(*layers)
        c, side = widths[-1], patch_size // (2 ** n)
        flat = c * side * side if pool == "flatten" else c
        squeeze: list[nn.Module] = [nn.Flatten()] if pool == "flatten" else [nn.AdaptiveAvgPool2d(1), nn.Flatten()]
        self.head = nn.Sequential(*squeeze, nn.Linear(flat, 256), nn.ReLU(inplace=True), nn.Linear(256, descriptor_dim))
        self.to(memory_format=torch.channels_last)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Maps patches (B, C, S, S) to descriptors (B, D)."""
        if x.ndim != 4 or x.shape[1] != self.in_channels or x.shape[-2:] != (self.patch_size, self.patch_size):
            raise ValueError(f"ResNet expects (B, {self.in_channels}, {self.patch_size}, {self.patch_size}), got {tuple(x.shape)}")
        return self.head(self.features(x.contiguous(memory_format=torch.channels_last)))
