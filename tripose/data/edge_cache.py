"""The templates' gradient features (:class:`~tripose.retrieval.verify.EdgeTemplates`), cached.

Cutting them means rolling every template by every verification roll and taking its gradients:
about 10 s for LM-O's 4,984 templates at five rolls on two cores, most of a verifying
Predictor's start-up. They depend only on the templates' pixels and the feature settings, so the
key is a digest of the colour and silhouettes themselves (whatever rendered them) and the
settings that shape the features; an entry is written atomically beside the sets it comes from.
"""
from __future__ import annotations

import hashlib
from collections.abc import Sequence

import numpy as np
import torch

from tripose.data.cache import load_or_build
from tripose.retrieval import verify

#: Bump when the features' extraction changes in a way the key does not see.
EDGE_VERSION = 1


def templates_digest(rgb: torch.Tensor, mask: torch.Tensor) -> str:
    """A digest of (N, 3, S, S) uint8 colour and (N, 1, S, S) bool silhouettes."""
    h = hashlib.blake2b(digest_size=16)
    for t in (rgb, mask):
        a = np.ascontiguousarray(t.numpy())
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def cached_edge_templates(rgb: torch.Tensor, mask: torch.Tensor, rolls_deg: Sequence[float], shift: int,
                          cache_dir: str | None, n_features: int = 64) -> verify.EdgeTemplates:
    """:meth:`EdgeTemplates.from_patches` of the (N, 3, S, S) uint8 templates and their
    (N, 1, S, S) silhouettes, through the cache in ``cache_dir`` (None: computed, not cached)."""
    if cache_dir is None:
        return verify.EdgeTemplates.from_patches(rgb, mask, rolls_deg, n_features, shift=shift)
    verify.check_shift(shift, rgb.shape[-1])  # as from_patches would, before the digest
    spec = {"set": "edges", "templates": templates_digest(rgb, mask), "rolls": sorted({0.0, *map(float, rolls_deg)}),
            "n_features": n_features, "bins": verify.N_BINS, "min_gradient": verify.MIN_GRADIENT, "edge_version": EDGE_VERSION}
    arrays, _ = load_or_build(cache_dir, "edges", spec,
                              lambda: verify.EdgeTemplates.from_patches(rgb, mask, rolls_deg, n_features, shift=shift).to_arrays())
    return verify.EdgeTemplates.from_arrays(arrays, shift)
