"""Descriptors of many patches: the network in eval mode over chunks, no gradients."""
from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence

import torch
from torch import nn

from tripose.augment.inplane import rotate_patches


@torch.no_grad()
def embed(net: nn.Module, batches: Iterable[torch.Tensor], bf16: bool = False) -> torch.Tensor:
    """Concatenated descriptors of ``batches`` of (b, C, S, S) inputs; (N, D) float32.

    Args:
        net: the descriptor network (put in eval mode here).
        batches: network inputs, chunk by chunk.
        bf16: run under bfloat16 autocast, as training's ``precision: bf16-mixed`` does, so
            that evaluation reproduces the training run's test figures.

    The inputs are moved to the network's device (``device=cuda`` puts it on the GPU); the
    descriptors come back on the CPU, where the index lives.
    """
    net.eval()
    device = next(net.parameters()).device  # the inputs go where the network is
    out = []
    for x in batches:
        with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            out.append(net(x.to(device, non_blocking=True)).float().cpu())
    if not out:
        raise ValueError("embed: no input batches")
    return torch.cat(out)


def embed_rolled(
    net: nn.Module, fmt: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], rgb: torch.Tensor, depth: torch.Tensor,
    mask: torch.Tensor, degrees: Sequence[float], bf16: bool = False, chunk: int = 512,
) -> list[tuple[float, torch.Tensor]]:
    """Descriptors of patches rolled in-plane, one set per angle (test-time in-plane variants).

    Args:
        net: the descriptor network; fmt: raw colour (B, 3, S, S) in [0, 1] and depth (B, 1, S, S)
            -> network input (:class:`tripose.data.patches.InputFormat`).
        rgb: (N, 3, S, S) uint8 colour; depth: (N, 1, S, S) normalised depth; mask: (N, 1, S, S) bool.
        degrees: the rolls. The corners a roll brings in are black and far (nothing is filled there).

    Returns:
        (angle in radians, (N, D) descriptors) per roll.
    """
    out = []
    for deg in degrees:
        a = math.radians(float(deg))

        def batches(a: float = a):
            for i in range(0, len(rgb), chunk):
                sl = slice(i, i + chunk)
                r, d, _, _ = rotate_patches(rgb[sl], depth[sl].float(), mask[sl], torch.full((len(rgb[sl]),), a))
                yield fmt(r, d)

        out.append((a, embed(net, batches(), bf16)))
    return out
