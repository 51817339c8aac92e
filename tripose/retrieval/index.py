"""k-NN index over template descriptors: faiss (flat, IVF or HNSW) with a torch fallback."""
from __future__ import annotations

import math

import torch

try:
    import faiss  # type: ignore

    HAVE_FAISS = True
except ImportError:  # faiss-cpu is a dependency, but the index still works without it
    HAVE_FAISS = False

#: Index kinds: exact search, and two approximate ones for large template sets.
KINDS = ("flat", "ivf", "hnsw")


class Index:
    """Squared-L2 nearest neighbours over template descriptors.

    ``flat`` is exact. ``ivf`` (inverted lists over a k-means coarse quantiser, ``nprobe`` lists
    searched) and ``hnsw`` (a navigable small-world graph, ``ef_search`` candidates) trade a
    little recall for speed on 10^5-10^6 templates; both need faiss.

    Args:
        descriptors: (N, D) template descriptors.
        backend: ``auto`` (faiss when installed), ``faiss`` or ``torch``.
        kind: one of :data:`KINDS`.
        nlist: IVF lists (default about 4 sqrt(N)).
        nprobe: IVF lists searched per query.
        hnsw_m: HNSW neighbours per node.
        ef_search: HNSW search breadth.
        seed: k-means seed for IVF training.
    """

    def __init__(
        self, descriptors: torch.Tensor, backend: str = "auto", kind: str = "flat", nlist: int | None = None,
        nprobe: int = 16, hnsw_m: int = 32, ef_search: int = 128, seed: int = 0,
    ) -> None:
        if descriptors.ndim != 2 or len(descriptors) == 0:
            raise ValueError(f"Index needs (N, D) descriptors with N >= 1, got {tuple(descriptors.shape)}")
        if backend not in ("auto", "faiss", "torch"):
            raise ValueError(f"retrieval backend must be auto, faiss or torch, got {backend!r}")
        if kind not in KINDS:
            raise ValueError(f"retrieval index kind must be one of {KINDS}, got {kind!r}")
        if backend == "faiss" and not HAVE_FAISS:
            raise ImportError("retrieval backend 'faiss' requested but faiss is not installed (pip install faiss-cpu)")
        if kind != "flat" and (backend == "torch" or not HAVE_FAISS):
            raise ValueError(f"retrieval index kind {kind!r} needs the faiss backend (pip install faiss-cpu)")
        self.backend = "faiss" if backend in ("auto", "faiss") and HAVE_FAISS else "torch"
        self.kind = kind
        self.db = descriptors.detach().float().cpu().contiguous()
        n, d = self.db.shape
        if self.backend == "torch":
            return
        x = self.db.numpy()
        if kind == "flat":
            self._index = faiss.IndexFlatL2(d)
        elif kind == "hnsw":
            self._index = faiss.IndexHNSWFlat(d, hnsw_m)
            self._index.hnsw.efSearch = ef_search
        else:
            # k-means wants ~39+ points per list; fewer lists on small sets rather than a warning.
            lists = max(1, min(nlist or int(4 * math.sqrt(n)), n // 39 or 1))
            self._index = faiss.IndexIVFFlat(faiss.IndexFlatL2(d), d, lists)
            self._index.cp.seed = seed
            # k-means on at most 64 points per list (faiss: 256): on 2 cores 1M templates built in
            # 20 s against 59, at the same recall (0.9985 at nprobe 16 against flat; 100k: 0.9987).
            self._index.cp.max_points_per_centroid = 64
            self._index.train(x)
            self._index.nprobe = min(nprobe, lists)
        self._index.add(x)

    def __len__(self) -> int:
        return len(self.db)

    def search(self, queries: torch.Tensor, k: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
        """The k nearest templates of each query.

        Args:
            queries: (Q, D) descriptors.
            k: neighbours per query (clipped to the index size).

        Returns:
            (distances (Q, k) squared L2, indices (Q, k) int64), nearest first. An approximate
            index may return fewer than k hits for a query; those slots hold index -1, distance inf.
        """
        q = queries.detach().float().cpu().contiguous()
        if q.ndim != 2 or q.shape[1] != self.db.shape[1]:
            raise ValueError(f"queries must be (Q, {self.db.shape[1]}), got {tuple(q.shape)}")
        if k < 1:
            raise ValueError(f"k must be >= 1, got {k}")
        k = min(k, len(self.db))
        if self.backend == "faiss":
            d, i = self._index.search(q.numpy(), k)
            d, i = torch.from_numpy(d), torch.from_numpy(i).long()
            return torch.where(i < 0, torch.inf, d), i
        return _brute_force(q, self.db, k)


def _brute_force(q: torch.Tensor, db: torch.Tensor, k: int, rows: int = 512, cols: int = 16384) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact k-NN by blocks of (rows queries x cols templates); (Q, D), (M, D) -> (Q, k) each.

    10k queries against 1M templates would be a 40 GB distance matrix; even one 512-query strip
    of it (2 GB) made every pass a trip to memory (101 s for 10k x 1M here, 18 s now). A 32 MB
    block is one fused ``|d|^2 - 2 q.d`` product and one reduction (``min`` for k = 1, else a
    top-k), merged into the running best; the queries' own ``|q|^2`` is added to the k
    survivors only (it does not change their order).
    """
    sq, cols = (db * db).sum(1), max(cols, k)  # every block can then fill the k slots
    ds, js = [], []
    for s in range(0, len(q), rows):
        qc = q[s: s + rows]
        best_d = best_j = None
        for t in range(0, len(db), cols):
            block = torch.addmm(sq[None, t: t + cols], qc, db[t: t + cols].T, alpha=-2)
            if k == 1:  # a plain reduction: ~1.5x faster than a top-1
                dk, jk = block.min(dim=1, keepdim=True)
            else:
                dk, jk = torch.topk(block, min(k, block.shape[1]), dim=1, largest=False)
            jk += t
            if best_d is not None:  # keep the k best of the previous blocks' and this one's
                dk, pos = torch.topk(torch.cat([best_d, dk], 1), k, dim=1, largest=False)
                jk = torch.gather(torch.cat([best_j, jk], 1), 1, pos)
            best_d, best_j = dk, jk
        ds.append((best_d + (qc * qc).sum(1, keepdim=True)).clamp_(min=0))
        js.append(best_j)
    return torch.cat(ds), torch.cat(js)
