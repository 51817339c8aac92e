"""Descriptors of many patches: the network in eval mode over chunks, no gradients."""
from __future__ import annotations

from collections.abc import Iterable

import torch
from torch import nn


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
