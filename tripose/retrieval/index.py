"""k-NN index over template descriptors: faiss (flat L2) with a torch fallback."""
from __future__ import annotations

import torch

try:
    import faiss  # type: ignore

    HAVE_FAISS = True
except ImportError:  # faiss-cpu is a dependency, but the index still works without it
    HAVE_FAISS = False


class Index:
    """Exact squared-L2 nearest neighbours.

    Args:
        descriptors: (N, D) template descriptors.
        backend: ``auto`` (faiss when installed), ``faiss`` or ``torch``.
    """

    def __init__(self, descriptors: torch.Tensor, backend: str = "auto") -> None:
        if descriptors.ndim != 2 or len(descriptors) == 0:
            raise ValueError(f"Index needs (N, D) descriptors with N >= 1, got {tuple(descriptors.shape)}")
        if backend not in ("auto", "faiss", "torch"):
            raise ValueError(f"retrieval backend must be auto, faiss or torch, got {backend!r}")
        if backend == "faiss" and not HAVE_FAISS:
            raise ImportError("retrieval backend 'faiss' requested but faiss is not installed (pip install faiss-cpu)")
        self.backend = "faiss" if backend in ("auto", "faiss") and HAVE_FAISS else "torch"
        self.db = descriptors.detach().float().cpu().contiguous()
        if self.backend == "faiss":
            self._index = faiss.IndexFlatL2(self.db.shape[1])
            self._index.add(self.db.numpy())

    def __len__(self) -> int:
        return len(self.db)

    def search(self, queries: torch.Tensor, k: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        """The k nearest templates of each query.

        Args:
            queries: (Q, D) descriptors.
            k: neighbours per query (clipped to the index size).

        Returns:
            (distances (Q, k) squared L2, indices (Q, k) int64), nearest first.
        """
        q = queries.detach().float().cpu().contiguous()
        if q.ndim != 2 or q.shape[1] != self.db.shape[1]:
            raise ValueError(f"queries must be (Q, {self.db.shape[1]}), got {tuple(q.shape)}")
        k = min(k, len(self.db))
        if self.backend == "faiss":
            d, i = self._index.search(q.numpy(), k)
            return torch.from_numpy(d), torch.from_numpy(i).long()
        d = torch.cdist(q, self.db).pow(2)
        d, i = torch.topk(d, k, dim=1, largest=False)
        return d, i
