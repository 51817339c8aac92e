"""Online triplet sampling: anchor from S_train, puller and pusher from S_db."""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import torch

from tripose.geometry.quaternion import quaternion_angle, rotate_pose


@dataclass(frozen=True)
class SamplingSpec:
    """How training batches are drawn: the ``data`` group's sampling keys, read in one place
    (their ranges are checked with the other config values, :func:`tripose.run.config.validate`).

    Attributes:
        batch_size: triplets per step; steps_per_epoch: online batches per epoch.
        p_same_object: probability that a pusher shows the anchor's object.
        near_k, p_near: near-pose pushers (see :class:`TripletSampler`).
        real_train_fraction: for sources with real frames, the fraction of real crops (those
            nearest a template) that joins S_train; the rest is the test set.
        real_split: how the real crops are split: ``poses`` (by ``real_train_fraction``, the
            paper's) or ``frames`` (the crops of half of the frames train, and no test crop's
            frame does: :mod:`tripose.data.tune_split`).
        p_real: probability that an anchor is a real crop (None: uniform over S_train).
        p_real_background: probability that a rendered anchor gets a real training crop's
            surroundings as background (:class:`tripose.augment.clutter.RealClutter`; 0: off).
        p_real_swap: probability that a real anchor with a silhouette (BOP's crops) loses its
            photo's surroundings: they are filled as a rendered anchor's are (noise, real
            clutter, occluders), so that the scene around an object cannot stand in for it.
        p_scene: probability that an anchor is a rendered scene crop (``scenes.p``,
            :mod:`tripose.data.scene_set`); drawn besides ``p_real``, the rest are renders on black.
    """

    batch_size: int = 100
    steps_per_epoch: int = 100
    p_same_object: float = 0.5
    near_k: int = 0
    p_near: float = 0.5
    real_train_fraction: float = 0.5
    real_split: str = "poses"
    p_real: float | None = None
    p_real_background: float = 0.0
    p_real_swap: float = 0.0
    p_scene: float = 0.0

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> SamplingSpec:
        """The fields found in ``values`` (e.g. the ``data`` config group); the others default.
        A new sampling key is a new field here and a line in the data configs, nothing else."""
        return cls(**{f.name: values[f.name] for f in fields(cls) if f.name in values})


class Triplets(NamedTuple):
    """Indices of one batch of triplets, all (B,).

    Attributes:
        anchor: into S_train; puller, pusher: into S_db.
        angle: in-plane roll applied to each anchor, radians (zeros when not rolled).
        q_anchor: (B, 4) the anchors' poses after the roll.
    """

    anchor: torch.Tensor
    puller: torch.Tensor
    pusher: torch.Tensor
    angle: torch.Tensor
    q_anchor: torch.Tensor


def nearest_templates(
    train_obj: torch.Tensor, train_q: torch.Tensor, db_obj: torch.Tensor, db_q: torch.Tensor, k: int = 1
) -> torch.Tensor:
    """For every training sample, the indices of the ``k`` same-object templates nearest in pose.

    Args:
        train_obj: (N,) object indices; train_q: (N, 4) quaternions.
        db_obj: (M,) object indices; db_q: (M, 4) quaternions.
        k: neighbours, nearest first (clipped to the object's template count).

    Returns:
        (N, k) indices into the templates.
    """
    counts = torch.bincount(db_obj)
    kk = min(k, int(counts[counts > 0].min()))
    out = torch.empty((len(train_obj), kk), dtype=torch.long)
    for o in train_obj.unique().tolist():
        ti = (train_obj == o).nonzero().squeeze(1)
        di = (db_obj == o).nonzero().squeeze(1)
        if len(di) == 0:
            raise ValueError(f"object {o} has training samples but no templates")
        ang = quaternion_angle(train_q[ti, None, :], db_q[None, di, :])  # (n_o, m_o)
        out[ti] = di[ang.topk(kk, dim=1, largest=False).indices]
    return out


class TripletSampler:
    """Draws (anchor, puller, pusher) index triplets.

    The puller is the same-object template nearest to the anchor's pose; the pusher is, with
    probability ``p_same_object``, another template of the same object (a different pose), else
    a template of another object. Same-object pushers drawn uniformly are almost always far in
    pose and teach nothing about fine pose; with ``near_k > 0``, a fraction ``p_near`` of them
    is drawn from the ``near_k`` templates nearest to the anchor's pose instead (the puller
    excluded), where the dynamic margin's small angles matter.

    Args:
        train_obj, train_q: the training samples' objects (N,) and quaternions (N, 4).
        db_obj, db_q: the templates' objects (M,) and quaternions (M, 4).
        p_same_object: probability that the pusher shows the anchor's object.
        near_k: size of the near-pose pusher pool (0: uniform same-object pushers only).
        p_near: fraction of same-object pushers drawn from that pool.
        seed: generator seed.
        real: optional (N,) bool, which training samples are real photos.
        p_real: with ``real``, the probability that an anchor is a real sample (None: anchors
            uniform over all of S_train, where a few hundred photos among thousands of renders
            would hardly ever be drawn).
        scene: optional (N,) bool, which training samples are rendered scene crops.
        p_scene: with ``scene``, the probability that an anchor is one of them.
    """

    def __init__(
        self,
        train_obj: torch.Tensor,
        train_q: torch.Tensor,
        db_obj: torch.Tensor,
        db_q: torch.Tensor,
        p_same_object: float = 0.5,
        near_k: int = 0,
        p_near: float = 0.5,
        seed: int = 0,
        real: torch.Tensor | None = None,
        p_real: float | None = None,
        scene: torch.Tensor | None = None,
        p_scene: float = 0.0,
    ) -> None:
        if not 0.0 <= p_same_object <= 1.0:
            raise ValueError(f"data.p_same_object must be in [0, 1], got {p_same_object}")
        if near_k < 0 or not 0.0 <= p_near <= 1.0:
            raise ValueError(f"data.near_k must be >= 0 and data.p_near in [0, 1], got {near_k}, {p_near}")
        self.train_obj, self.train_q, self.db_obj, self.db_q = train_obj, train_q, db_obj, db_q
        near = nearest_templates(train_obj, train_q, db_obj, db_q, k=near_k + 1)
        self.puller = near[:, 0]
        self.near = near[:, 1:] if near.shape[1] > 1 else None
        self.p_near = p_near
        self.p_same = p_same_object if len(db_obj.unique()) > 1 else 1.0
        self.generator = torch.Generator().manual_seed(seed)
        if p_real is not None and not 0.0 <= p_real <= 1.0:
            raise ValueError(f"data.p_real must be in [0, 1] or null, got {p_real}")
        self.p_real = p_real
        self._real_idx = self._synth_idx = None
        if not 0.0 <= p_scene <= 1.0 or p_scene + (p_real or 0.0) > 1.0:
            raise ValueError(f"scenes.p must be in [0, 1 - data.p_real], got {p_scene} (data.p_real={p_real})")
        self._scene_idx = None
        if p_scene > 0 and scene is not None and scene.any():
            # Three pools: real crops (p_real), scene crops (p_scene), renders on black (the rest;
            # with p_real None the real crops are drawn uniformly among them, as without scenes).
            real = torch.zeros_like(scene) if real is None or p_real is None else real
            self.p_real = 0.0 if p_real is None else p_real
            self.p_scene = p_scene
            self._real_idx, self._scene_idx = real.nonzero().squeeze(1), scene.nonzero().squeeze(1)
            self._synth_idx = (~real & ~scene).nonzero().squeeze(1)
        elif p_real is not None and real is not None and real.any() and (~real).any():
            self._real_idx, self._synth_idx = real.nonzero().squeeze(1), (~real).nonzero().squeeze(1)
        # Templates grouped by object, for drawing pushers with plain tensor ops.
        self._order = torch.argsort(db_obj, stable=True)
        self._counts = torch.bincount(db_obj)
        self._starts = torch.cumsum(self._counts, 0) - self._counts
        # Each object's template quaternions in one zero-padded row, (n_obj, W, 4), W the largest
        # count, and their indices (-1 past the count): the template nearest to a rolled anchor
        # is then an argmax over its object's templates alone, not over all of S_db.
        slot = torch.arange(int(self._counts.max()))
        valid = slot[None] < self._counts[:, None]
        idx = self._order[(self._starts[:, None] + slot[None]).clamp(max=len(db_obj) - 1)]
        self._obj_q = torch.where(valid[..., None], db_q[idx], 0.0)
        self._obj_idx = torch.where(valid, idx, -1)

    def nearest(self, obj: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """Index of the template of object ``obj`` nearest to pose ``q``; (B,), (B, 4) -> (B,)."""
        # The angle 2 acos|q . d| falls as |q . d| grows. Padding slots dot to 0 and come after
        # the object's templates, so argmax (the first maximum) never picks one.
        dots = torch.bmm(self._obj_q[obj], q[:, :, None]).squeeze(2).abs_()  # (B, W)
        return self._obj_idx[obj, dots.argmax(dim=1)]

    def _anchors(self, batch: int) -> torch.Tensor:
        # Drawn with replacement, as every step is a fresh online draw: a data.batch_size larger
        # than S_train (a few objects at a coarse train_level) is allowed, not an error. The
        # repeats differ anyway (their own pushers, background fill, in-plane roll, colour
        # jitter), and a batch keeps the size the optimiser's settings were chosen for.
        g = self.generator
        if self._scene_idx is not None:
            u = torch.rand(batch, generator=g)
            s = self._synth_idx[torch.randint(len(self._synth_idx), (batch,), generator=g)]
            c = self._scene_idx[torch.randint(len(self._scene_idx), (batch,), generator=g)]
            out = torch.where(u < self.p_real + self.p_scene, c, s)
            if len(self._real_idx):
                r = self._real_idx[torch.randint(len(self._real_idx), (batch,), generator=g)]
                out = torch.where(u < self.p_real, r, out)
            return out
        if self._real_idx is None:
            return torch.randint(len(self.train_obj), (batch,), generator=g)
        use_real = torch.rand(batch, generator=g) < self.p_real
        r = self._real_idx[torch.randint(len(self._real_idx), (batch,), generator=g)]
        s = self._synth_idx[torch.randint(len(self._synth_idx), (batch,), generator=g)]
        return torch.where(use_real, r, s)

    def sample(self, batch: int, angle: torch.Tensor | None = None) -> Triplets:
        """Draws a batch of triplets.

        Args:
            batch: number of triplets B.
            angle: optional (B,) in-plane rolls (radians) for the anchors; the pullers are then
                the templates nearest to the rolled poses.
        """
        g = self.generator
        anchor = self._anchors(batch)
        obj = self.train_obj[anchor]
        if angle is None:
            angle = torch.zeros(batch)
            q_anchor = self.train_q[anchor]
            puller = self.puller[anchor]
        else:
            q_anchor = rotate_pose(self.train_q[anchor], angle)
            puller = self.nearest(obj, q_anchor)
        same = torch.rand(batch, generator=g) < self.p_same
        n_obj = len(self._counts)
        # Another object: shift by 1..n_obj-1 so it never equals the anchor's.
        other = (obj + torch.randint(1, max(n_obj, 2), (batch,), generator=g)) % n_obj
        push_obj = torch.where(same, obj, other)
        cnt = self._counts[push_obj]
        pos = (torch.rand(batch, generator=g) * cnt).long().clamp(max=cnt - 1)
        pusher = self._order[self._starts[push_obj] + pos]
        # A same-object pusher must not be the puller itself: step to the next template of that object.
        clash = pusher == puller
        pos = torch.where(clash, (pos + 1) % cnt, pos)
        pusher = self._order[self._starts[push_obj] + pos]
        if self.near is not None:
            use_near = same & (torch.rand(batch, generator=g) < self.p_near)
            j = torch.randint(self.near.shape[1], (batch,), generator=g)
            near = self.near[anchor, j]
            # With rolled anchors the pool's entry can be the new puller: keep the uniform pusher then.
            pusher = torch.where(use_near & (near != puller), near, pusher)
        return Triplets(anchor, puller, pusher, angle, q_anchor)
