"""LightningDataModule: prepared sets in memory, online triplet batches, eval loaders.

Everything runs in the main process (``num_workers=0``): sets are rendered once and cached,
and a batch is a few tensor gathers and a background fill, cheaper than a worker hand-off.
"""
from __future__ import annotations

import copy
import logging
from collections.abc import Callable, Iterator
from dataclasses import replace

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, IterableDataset

from tripose.augment.clutter import RealClutter
from tripose.augment.inplane import InplaneJitter, rotate_patches
from tripose.augment.occlusion import Occlusion
from tripose.augment.packed import BackgroundNoise
from tripose.augment.photometric import Photometric
from tripose.data.normals import normals_from_depth
from tripose.data.patches import InputFormat
from tripose.data.real_split import split_real, split_real_by_frames
from tripose.data.samples import EvalSpec, PatchSpec, SampleSet, ViewSpec
from tripose.data.scene_layout import SceneSpec
from tripose.data.scene_set import build_scenes
from tripose.data.sets import build_real, build_sets, summary
from tripose.data.source import KnowsSymmetries, RealFrames
from tripose.data.streams import reseed
from tripose.data.triplets import SamplingSpec, TripletSampler
from tripose.data.tune_split import crop_roles, frame_positions, role_masks
from tripose.geometry.quaternion import matrix_to_quaternion
from tripose.geometry.sampling import coverage_line, hemisphere_viewpoints, inplane_angles
from tripose.render.lighting import LightSpec

log = logging.getLogger(__name__)


class TripletBatches(IterableDataset):
    """``steps`` online batches per epoch of ``batch`` triplets, anchors on filled backgrounds.

    Every epoch starts by reseeding the sampler's, the noise's and the jitter's generators from
    their base seeds, the epoch and the rank (:mod:`tripose.data.streams`): ``position`` says
    which ``(epoch, rank)`` this is (the trainer's), else epochs are counted from 0 on rank 0.
    """

    #: Set by :class:`tripose.lit.callbacks.TrainingTriplets`: keep the next batch's raw patches
    #: (``make_batch(return_raw=True)`` draws exactly as a plain batch) in ``last_raw``.
    want_raw: bool = False
    last_raw: dict[str, torch.Tensor] | None = None

    def __init__(
        self, train: SampleSet, db: SampleSet, sampler: TripletSampler, background: BackgroundNoise | None, fmt: InputFormat,
        batch: int, steps: int, inplane: InplaneJitter | None = None, color: Photometric | None = None,
        clutter: RealClutter | None = None, base_seeds: dict[str, int] | None = None,
        position: Callable[[], tuple[int, int]] | None = None, input_dtype: torch.dtype = torch.float32,
        occlusion: Occlusion | None = None, p_real_swap: float = 0.0,
    ) -> None:
        self.train, self.db, self.sampler = train, db, sampler
        # Real anchors whose surroundings may be swapped: only where the set knows their silhouettes.
        self.p_real_swap = float(p_real_swap) if train.silhouette is not None and train.real.any() else 0.0
        self.input_dtype = input_dtype
        gens = {"sampler": sampler.generator, "background": getattr(background, "generator", None),
                "color": getattr(color, "generator", None), "occlusion": getattr(occlusion, "generator", None)}
        base_seeds = base_seeds or {}
        self._streams = [(g, base_seeds.get(k, g.initial_seed())) for k, g in gens.items() if g is not None]
        self.position, self._epochs_run = position, 0
        self.background, self.fmt, self.batch, self.steps, self.inplane = background, fmt, batch, steps, inplane
        self.color = color
        self.clutter = clutter
        real_idx = train.real.nonzero().squeeze(1)
        self.occlusion = occlusion
        if occlusion is not None:
            # The occluders' silhouettes: up to 4096 rendered training views (a fixed, seeded pick),
            # painted with their own colours or the real crops' clutter.
            rendered = (~train.own_surroundings).nonzero().squeeze(1)
            pick = rendered[torch.randperm(len(rendered), generator=torch.Generator().manual_seed(0))[:4096]]
            self._occluders = (train.rgb[pick].contiguous(), train.depth[pick], train.mask[pick])
            self._clutter = train.rgb[real_idx].contiguous() if len(real_idx) else None
        # The training colour, channels-last in memory: anchors are then gathered pixel-interleaved,
        # the layout the in-plane roll's OpenCV warps take, saving a transposition per batch. The
        # caller's set is left as it is (the datamodule stores its own channels-last already, so
        # this is no copy there).
        self._rgb_hwc = train.rgb.contiguous(memory_format=torch.channels_last).permute(0, 2, 3, 1)
        # Templates never change, so their input planes are built once, 2 bytes per plane and
        # pixel: bfloat16 when the batches are (copied in as they are), else float16.
        normals = normals_from_depth(db.depth.float(), fmt.cube) if fmt.needs_normals else None
        store = torch.bfloat16 if input_dtype == torch.bfloat16 else torch.float16
        self.db_x = torch.cat([
            fmt(db.rgb[i: i + 1024].float() / 255, db.depth[i: i + 1024].float(),
                None if normals is None else normals[i: i + 1024]).to(store)
            for i in range(0, len(db), 1024)
        ])

    def __len__(self) -> int:
        return self.steps

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        # Runs at the first batch of an epoch (a generator's body starts on the first next()).
        epoch, rank = self.position() if self.position is not None else (self._epochs_run, 0)
        self._epochs_run += 1
        reseed(self._streams, epoch, rank)
        if self.background is not None:
            self.background.reset()  # e.g. the fractal noise's field bank: an epoch draws from its seed alone
        for _ in range(self.steps):
            if self.want_raw:  # a batch for the TensorBoard grid: the same draws, its raw patches kept
                batch, self.last_raw = self.make_batch(return_raw=True)
                self.want_raw = False
                yield batch
            else:
                yield self.make_batch()

    def make_batch(self, return_raw: bool = False):
        """One batch: ``x`` (3B, C, S, S) = anchors, pullers, pushers (in ``input_dtype``); plus
        objects and poses.

        With ``return_raw``, also the patches before normalisation (for previews):
        ``rgb_<role>`` (B, 3, S, S) and ``depth_<role>`` (B, 1, S, S) for anchor, puller, pusher.
        """
        g = self.sampler.generator
        roll = self.inplane(self.batch, g) if self.inplane is not None else None
        a, p, k, _, q_a = self.sampler.sample(self.batch, roll)
        tr, db = self.train, self.db
        # index_select copies whole rows; plain indexing went through a per-element kernel (3x slower).
        # uint8 (the roll moves a quarter of the bytes), (B, 3, S, S) stored channels-last.
        rgb_a = torch.index_select(self._rgb_hwc, 0, a).permute(0, 3, 1, 2)
        depth_a, mask_a = torch.index_select(tr.depth, 0, a).float(), torch.index_select(tr.mask, 0, a)
        rendered = ~tr.own_surroundings[a]
        filled = rendered  # anchors whose surroundings are drawn, not a photo's or a scene's
        if self.p_real_swap > 0:
            swap = tr.real[a] if self.p_real_swap >= 1 else tr.real[a] & (torch.rand(len(a), generator=g) < self.p_real_swap)
            rows = swap.nonzero().squeeze(1)
            mask_a[rows] &= torch.index_select(tr.silhouette, 0, a[rows])
            filled = filled | swap
        if roll is not None:  # roll before filling, so the corners it uncovers get background too
            rgb_a, depth_a, mask_a, _ = rotate_patches(rgb_a, depth_a, mask_a, roll)
        else:
            rgb_a = rgb_a.float().div_(255)
        if self.color is not None:  # before the fill: the object alone (off unless augment.color.object_gain)
            rgb_a = self.color.scale_objects(rgb_a, mask_a, rendered)
        if self.background is not None:
            rgb_a, depth_a = self.background.fill_batch(rgb_a, depth_a, mask_a)
        if self.clutter is not None:
            rgb_a, depth_a = self.clutter(rgb_a, depth_a, mask_a, filled, g)
        if self.occlusion is not None:  # in front of object and background alike; photos have their own
            rgb_a, depth_a, mask_a, _ = self.occlusion(rgb_a, depth_a, mask_a, filled, *self._occluders, self._clutter)
        if self.color is not None:  # after the fill: a photo's exposure covers its background too
            rgb_a = self.color(rgb_a)
        # One output buffer in the network's input dtype (bfloat16 under the CPU trainer's
        # bf16-mixed, which would cast the batch to it in every step anyway). The anchors' planes
        # are written straight in, the templates' copied in (converted from float16 for float32).
        # Channels-last, the network's layout, would save it one more pass but cost as much here:
        # the planes' writes become strided.
        n = len(a)
        x = torch.empty((3 * n, *self.db_x.shape[1:]), dtype=self.input_dtype)
        self.fmt(rgb_a, depth_a, out=x[:n])
        raw = {"rgb_anchor": rgb_a, "depth_anchor": depth_a}
        self.copy_templates(x, p, k)
        if return_raw:
            for role, idx in (("puller", p), ("pusher", k)):
                raw.update({f"rgb_{role}": db.rgb[idx].float() / 255, f"depth_{role}": db.depth[idx].float()})
        batch = {
            "x": x,
            "obj_anchor": tr.obj[a], "obj_pusher": db.obj[k],
            "q_anchor": q_a, "q_pusher": db.q[k],
        }
        return (batch, raw) if return_raw else batch

    def copy_templates(self, x: torch.Tensor, p: torch.Tensor, k: torch.Tensor) -> None:
        """Writes the pullers' and pushers' input planes, templates ``p`` and ``k`` (B,), into
        ``x[B:2B]`` and ``x[2B:]`` of a (3B, C, S, S) batch: straight in where the stored planes
        have the batch's dtype (bfloat16), else converted (float16 into float32)."""
        n = len(p)
        for j, idx in ((1, p), (2, k)):
            if self.db_x.dtype == x.dtype:
                torch.index_select(self.db_x, 0, idx, out=x[j * n: (j + 1) * n])
            else:
                x[j * n: (j + 1) * n] = torch.index_select(self.db_x, 0, idx)


class EvalBatches(Dataset):
    """A sample set in chunks of ``batch``: ``x`` (b, C, S, S), ``obj`` (b,), ``q`` (b, 4),
    ``aspect`` (b,) their boxes' ``log(w/h)`` (:meth:`SampleSet.box_aspect`, for the retrieval's
    box-shape gate), ``index`` (b,), the samples' positions in the set, and ``rgb`` (b, 3, S, S)
    uint8 and ``mask`` (b, 1, S, S) bool object pixels, for the retrieval's gradient verification.

    With ``world > 1`` this process gets the ``rank``-th of ``world`` contiguous, near-equal
    shards of the set (without the padding a ``DistributedSampler`` would repeat): the queries'
    shards are gathered again, by ``index``, before the figures are computed.
    """

    def __init__(self, samples: SampleSet, fmt: InputFormat, batch: int = 512, rank: int = 0, world: int = 1) -> None:
        if not 0 <= rank < world:
            raise ValueError(f"rank {rank} outside a world of {world} processes")
        if len(samples) < world:
            raise ValueError(f"{len(samples)} evaluation samples cannot be shared by {world} processes")
        self.s, self.fmt, self.batch = samples, fmt, batch
        self.start, self.stop = rank * len(samples) // world, (rank + 1) * len(samples) // world
        self.aspect = samples.box_aspect()

    def __len__(self) -> int:
        return (self.stop - self.start + self.batch - 1) // self.batch

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        if not 0 <= i < len(self):  # also ends plain iteration, which falls back to indexing
            raise IndexError(f"batch {i} of {len(self)}")
        lo = self.start + i * self.batch
        sl = slice(lo, min(lo + self.batch, self.stop))
        x = self.fmt(self.s.rgb[sl].float() / 255, self.s.depth[sl].float())
        return {"x": x, "obj": self.s.obj[sl], "q": self.s.q[sl], "aspect": self.aspect[sl],
                "index": torch.arange(sl.start, sl.stop), "rgb": self.s.rgb[sl], "mask": self.s.object_mask()[sl]}


class TriposeDataModule(L.LightningDataModule):
    """Sets, triplets and loaders for one object source.

    Validation and test loaders come in pairs: index 0 gives the templates (S_db) to embed,
    index 1 the queries (val or test samples) to match against them.

    Args:
        objects: an object source with ``names``, ``key()`` and ``meshes()``.
        views, patch, val, test: set specifications.
        fmt: how patches become network input (channels, colour normalisation, cube).
        inplane: random in-plane rolls of the anchors (``augment.inplane_deg``), or None.
        color: photometric jitter of the anchors (``augment.color``), or None.
        background: training background noise (``noise``, :mod:`tripose.augment.noises`, :mod:`tripose.augment.shapes`, :mod:`tripose.augment.real`).
        sampling: how the training batches are drawn (:class:`tripose.data.triplets.SamplingSpec`).
        cache_dir: where prepared sets are cached.
        seed: triplet seed (the noise has its own, ``noise.seed``).
        eval_batch_size: patches per eval batch.
        render_workers: processes that render the sets on a cache miss (same sets for any count).
        real_train_source: another real source of the same objects (BOP's ``train`` or
            ``train_pbr`` split, ``data.train_split``) whose crops all join S_train.
        input_dtype: dtype of the training batches' ``x``: bfloat16 under a bf16 trainer
            (``tripose.train`` sets it from ``trainer.precision``), else float32.
        lighting: sampled lights of the rendered sets (config group ``lighting``), or None.
        occlusion: occluders pasted over rendered anchors (``augment.occlusion``), or None.
        scenes: rendered cluttered scene crops that join S_train (config group ``scenes``,
            drawn as anchors with ``scenes.p``), or None.
    """

    def __init__(
        self,
        objects,
        views: ViewSpec,
        patch: PatchSpec,
        val: EvalSpec,
        test: EvalSpec,
        fmt: InputFormat,
        background: BackgroundNoise | None,
        inplane: InplaneJitter | None = None,
        color: Photometric | None = None,
        sampling: SamplingSpec = SamplingSpec(),
        cache_dir: str = ".cache/tripose",
        seed: int = 0,
        eval_batch_size: int = 512,
        render_workers: int = 1,
        input_dtype: torch.dtype = torch.float32,
        lighting: LightSpec | None = None,
        occlusion: Occlusion | None = None,
        real_train_source=None,
        scenes: SceneSpec | None = None,
    ) -> None:
        super().__init__()
        self.scenes = scenes
        self.lighting, self.occlusion = lighting, occlusion
        # Real frames of another split (BOP's train / train_pbr) whose crops all join S_train.
        self.real_train_source = real_train_source
        self.input_dtype = input_dtype
        if render_workers < 1:
            raise ValueError(f"render_workers must be >= 1, got {render_workers}")
        self.render_workers = render_workers
        self.objects, self.views, self.patch, self.val_spec, self.test_spec = objects, views, patch, val, test
        self.fmt, self.background, self.inplane, self.color = fmt, background, inplane, color
        self.sampling = sampling
        self.cache_dir, self.seed, self.eval_batch_size = cache_dir, seed, eval_batch_size
        self.sets: dict[str, SampleSet] | None = None
        self.real_test_info: dict | None = None
        # Real test sets only: per role of tripose.data.tune_split (tune, report), the (Q,) mask
        # of the test crops that have it; the figures are given for each besides the whole set.
        self.test_subsets: dict[str, torch.Tensor] = {}
        self.real_train_crops: SampleSet | None = None  # the real crops the split gave S_train
        self.symmetries: list[torch.Tensor] | None = None
        self.cache_hits: dict[str, bool] = {}
        self._sampler: TripletSampler | None = None
        # Base seeds of the batch streams, read before any draw (they are reseeded per epoch).
        self._base_seeds = {"sampler": seed}
        for key, aug in (("background", background), ("color", color), ("occlusion", occlusion)):
            if getattr(aug, "generator", None) is not None:
                self._base_seeds[key] = aug.generator.initial_seed()

    def _rank_world(self) -> tuple[int, int]:
        """This process's rank and the number of processes (0, 1 outside a distributed trainer)."""
        t = self.trainer
        return (t.global_rank, t.world_size) if t is not None else (0, 1)

    def _position(self) -> tuple[int, int]:
        t = self.trainer
        return (t.current_epoch, t.global_rank) if t is not None else (0, 0)

    @property
    def names(self) -> list[str]:
        return list(self.objects.names)

    def setup(self, stage: str | None = None) -> None:
        """Prepares the sets: all of them for ``fit`` (or None); S_db and the test set for
        ``test`` (evaluating a trained network renders no training views); S_db alone for
        ``predict`` (the templates a :class:`tripose.predictor.Predictor` matches against)."""
        eval_only = stage in ("test", "predict")
        if self.sets is not None and (eval_only or "train" in self.sets):
            return
        has_real = isinstance(self.objects, RealFrames) and stage != "predict"
        # Real frames are the test set where a source has them: no rendered test set then.
        names = ("db",) if eval_only else ("db", "train", "val")
        if not has_real and stage != "predict":
            names += ("test",)
        meshes = self.objects.meshes()
        self.sets, self.cache_hits = build_sets(
            meshes, self.objects.key(), self.views, self.patch, self.val_spec, self.test_spec,
            self.cache_dir, names, self.render_workers, self.lighting,
        )
        if has_real:
            self._add_real()
        if not eval_only and self.scenes is not None and self.scenes.per_object > 0:
            arrays, self.cache_hits["scenes"] = build_scenes(
                meshes, self.objects.key(), self.views, self.patch, self.scenes, self.cache_dir, self.render_workers)
            self.sets["train"] = SampleSet.cat([self.sets["train"], SampleSet.from_arrays(arrays, scene=True)])
        if isinstance(self.objects, KnowsSymmetries):
            self.symmetries = [torch.from_numpy(matrix_to_quaternion(S)).float() for S in self.objects.symmetries()]
        log.info("sets\n" + summary(self.sets, self.names, self.cache_hits))
        if eval_only:
            return
        v = self.views
        log.info(coverage_line(v.hemisphere, v.up_axis, len(hemisphere_viewpoints(v.db_level, v.hemisphere)),
                               len(inplane_angles(v.inplane_max, v.inplane_step))))
        db, tr = self.sets["db"], self.sets["train"]
        # The training colour channels-last, once, in the set this datamodule owns: the batches
        # gather anchors in that layout (TripletBatches copies a set that is not).
        tr = self.sets["train"] = replace(tr, rgb=tr.rgb.contiguous(memory_format=torch.channels_last))
        sp = self.sampling
        self._sampler = TripletSampler(
            tr.obj, tr.q, db.obj, db.q, sp.p_same_object, sp.near_k, sp.p_near, self.seed, tr.real, sp.p_real,
            tr.scene, sp.p_scene,
        )

    def _add_real(self) -> None:
        """Cuts the source's real GT crops and splits them between S_train and S_test."""
        arrays, self.cache_hits["test"] = build_real(self.objects, self.patch, self.cache_dir)
        if self.fmt.needs_depth and not arrays["has_depth"].all():
            i = int((~arrays["has_depth"]).nonzero()[0][0])
            n = int((~arrays["has_depth"]).sum())
            where = self.objects.depth_path(int(arrays["scene"][i]), int(arrays["frame"][i]))
            raise ValueError(
                f"patch.channels={list(self.fmt.channels)} need depth, but {n} of {len(arrays['obj'])} real "
                f"crops have none (first: {where} missing or zero around the object). Use patch.channels=[rgb] "
                "for colour-only frames."
            )
        real = SampleSet.from_arrays(arrays, real=True)
        db = self.sets["db"]
        fraction, how = self.sampling.real_train_fraction, self.sampling.real_split
        # Every posed frame of the source decides the frames' roles, not just those with crops,
        # so a frame's role does not move with data.min_visib or data.obj_ids.
        frames = self.objects.frames() if hasattr(self.objects, "frames") else zip(arrays["scene"], arrays["frame"])
        roles = crop_roles(arrays["scene"], arrays["frame"], frame_positions(frames), how)
        if how == "frames":
            tr, te = split_real_by_frames(roles)
        else:
            tr, te = split_real(real.obj, self._split_poses(real, arrays), db.obj, db.q, fraction, self.seed)
        if len(te) == 0:
            raise ValueError(f"data.real_train_fraction={fraction} leaves no real sample for the test set")
        if "train" in self.sets:
            extra = []
            if self.real_train_source is not None:
                more, self.cache_hits["real_train"] = build_real(self.real_train_source, self.patch, self.cache_dir)
                extra.append(SampleSet.from_arrays(more, real=True))
            self.sets["train"] = SampleSet.cat([self.sets["train"], real.subset(tr), *extra])
        self.sets["test"] = real.subset(te)
        self.real_test_info = {k: arrays[k][te.numpy()] for k in ("scene", "frame", "inst", "visib")}
        self.real_test_info["role"] = roles[te.numpy()]
        self.test_subsets = role_masks(roles[te.numpy()])
        self.real_train_crops = real.subset(tr)  # the split's training half (tripose-diagnose reads it)

    def _split_poses(self, real: SampleSet, arrays: dict) -> torch.Tensor:
        """(N, 4) the poses the paper's split ranks the real crops by: the crops' own, or with
        ``data.box_jitter`` those of the unjittered boxes' crops (a box crop's pose includes the
        turn onto its box centre's ray), so that jittered boxes test the same instances."""
        if not getattr(self.objects, "box_jitter", 0):
            return real.q
        plain_source = copy.copy(self.objects)
        plain_source.box_jitter = 0.0
        plain, _ = build_real(plain_source, self.patch, self.cache_dir)
        for k in ("scene", "frame", "inst"):
            if not np.array_equal(plain[k], arrays[k]):
                raise RuntimeError(f"the jittered and plain real crops list other instances ({k} differs)")
        return torch.from_numpy(plain["q"])

    def embed(self, net: torch.nn.Module, name: str, bf16: bool = False) -> torch.Tensor:
        """(N, D) descriptors of the prepared set ``name`` (``db``, ``test``, ...) by ``net``, in
        evaluation batches (:func:`tripose.retrieval.embed.embed`)."""
        from tripose.retrieval.embed import embed

        return embed(net, (b["x"] for b in EvalBatches(self.sets[name], self.fmt, self.eval_batch_size)), bf16)

    def train_dataloader(self) -> DataLoader:
        tr = self.sets["train"]
        clutter = None
        sp = self.sampling
        if sp.p_real_background > 0 and tr.real.any():
            clutter = RealClutter(tr.rgb[tr.real], tr.depth[tr.real], sp.p_real_background)
        ds = TripletBatches(
            tr, self.sets["db"], self._sampler, self.background, self.fmt,
            sp.batch_size, sp.steps_per_epoch, self.inplane, self.color, clutter,
            base_seeds=self._base_seeds, position=self._position if self.trainer is not None else None,
            input_dtype=self.input_dtype, occlusion=self.occlusion, p_real_swap=sp.p_real_swap,
        )
        return DataLoader(ds, batch_size=None, num_workers=0)

    def _pair(self, query: str) -> list[DataLoader]:
        """Templates (whole, on every rank: each rank matches against all of them) and this
        rank's shard of the queries."""
        rank, world = self._rank_world()
        return [
            DataLoader(EvalBatches(self.sets["db"], self.fmt, self.eval_batch_size), batch_size=None, num_workers=0),
            DataLoader(EvalBatches(self.sets[query], self.fmt, self.eval_batch_size, rank, world), batch_size=None,
                       num_workers=0),
        ]

    def val_dataloader(self) -> list[DataLoader]:
        return self._pair("val")

    def test_dataloader(self) -> list[DataLoader]:
        return self._pair("test")
