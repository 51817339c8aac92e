"""Online batch generation vs a training step, per background noise (issue 3's speed budget).

Times ``TripletBatches.make_batch`` (sampling, in-plane roll, background fill, normalisation) for
a ``batch``-triplet batch against one optimiser step of the network on that batch (forward,
loss, backward, Adam) in the CPU trainer's precision on this machine (bf16 autocast where the CPU
has bf16 units, else fp32: :func:`tripose.run.config.cpu_precision`). Rendered sets are random arrays of
the real sizes: only tensor work is timed here, not rendering.

``python -m bench.batch_generation [--batch 300] [--repeats 20]``
"""
from __future__ import annotations

import argparse
from functools import lru_cache
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from bench.fake import fake_set
from bench.timing import bare_step, interleaved_times
from tripose.augment.inplane import InplaneJitter, rotate_patches
from tripose.augment.packed import BackgroundNoise, NoBackground
from tripose.data.datamodule import TripletBatches
from tripose.data.patches import InputFormat
from tripose.data.samples import SampleSet
from tripose.data.triplets import TripletSampler
from tripose.losses.triplet import TripletPairLoss
from tripose.models.descriptor import DescriptorNet
from tripose.run.builders import input_dtype
from tripose.run.config import cpu_precision
from tripose.run.runtime import keep_freed_memory

CONF = Path(__file__).resolve().parents[1] / "conf" / "noise"


@lru_cache(maxsize=1)
def _sets() -> tuple[SampleSet, SampleSet]:
    """Stand-ins of the toy sets' sizes (6 objects: 3,738 templates, 14,154 training views), made
    once for every call here (2 s each time; nothing here writes to them)."""
    return fake_set(6 * 623, 6, 64, 0), fake_set(6 * 2359, 6, 64, 1)


def configured_noise(name: str, seed: int = 0) -> BackgroundNoise:
    """The noise as ``noise=<name>`` builds it (conf/noise/<name>.yaml, its defaults included)."""
    cfg = OmegaConf.load(CONF / f"{name}.yaml")
    cfg.seed = seed
    return instantiate(cfg)


def main(batch: int = 300, repeats: int = 20, channels: tuple[str, ...] = ("rgb", "depth"),
         noises: tuple[str, ...] = ("none", "white", "fractal", "shapes")) -> list[dict]:
    keep_freed_memory()  # as the training entry point does
    torch.manual_seed(0)
    db, train = _sets()
    sampler = TripletSampler(train.obj, train.q, db.obj, db.q, seed=0)
    fmt = InputFormat(channels, "fixed", 0.4)
    net = DescriptorNet(sum({"rgb": 3, "depth": 1, "normals": 3}[c] for c in channels), 32, 64)
    loss = TripletPairLoss("dynamic", 4.0, margin_scale=0.1)
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    dt = input_dtype(cpu_precision())  # the CPU trainer's batches on this machine (bfloat16 under bf16-mixed)
    probe = TripletBatches(train, db, sampler, NoBackground(), fmt, batch, 1, input_dtype=dt)
    x = probe.make_batch()

    step = bare_step(net, loss, opt, x, dt == torch.bfloat16)

    makers = [TripletBatches(train, db, sampler, configured_noise(n), fmt, batch, 1, InplaneJitter(7.5), input_dtype=dt).make_batch
              for n in noises]
    # Every noise's batch and one step in turn: this VM's speed drifts by 20-30% over tens of
    # seconds, and timing them in separate windows made their ratio swing by as much. The step
    # is the same for every noise (the same network on batches of one shape), so one step per
    # round serves them all: a quarter of the steps of a pair per noise, the bulk of the time.
    *t_batches, t_step = interleaved_times([*makers, step], repeats)
    return [{"noise": n, "batch_ms": 1e3 * t, "step_ms": 1e3 * t_step, "ratio": t / t_step} for n, t in zip(noises, t_batches)]


def stages(batch: int = 300, repeats: int = 20) -> list[dict]:
    """Median ms of each stage of a fractal ``[rgb, depth]`` batch, called in turn in ``make_batch``'s order.

    Shows what bounds the batch time; the stages are the same public calls ``make_batch`` makes.
    """
    keep_freed_memory()
    db, train = _sets()
    sampler = TripletSampler(train.obj, train.q, db.obj, db.q, seed=0)
    fmt, noise, jitter = InputFormat(("rgb", "depth"), "fixed", 0.4), configured_noise("fractal"), InplaneJitter(7.5)
    ds = TripletBatches(train, db, sampler, noise, fmt, batch, 1, jitter, input_dtype=input_dtype(cpu_precision()))
    roll = jitter(batch, sampler.generator)
    a, p, k, _, _ = sampler.sample(batch, roll)
    rgb = torch.index_select(train.rgb, 0, a)  # uint8, as make_batch hands it to the roll
    depth, mask = torch.index_select(train.depth, 0, a).float(), torch.index_select(train.mask, 0, a)
    rgb_r, depth_r, mask_r, _ = rotate_patches(rgb, depth, mask, roll)
    filled = noise.fill_batch(rgb_r, depth_r, mask_r)

    def pack_out() -> None:
        x = torch.empty((3 * batch, 2 + 2, 64, 64), dtype=ds.input_dtype)
        fmt(*filled, out=x[:batch])
        ds.copy_templates(x, p, k)

    calls = [
        ("triplet sampling (nearest template to the rolled pose)", lambda: sampler.sample(batch, roll)),
        ("gather anchors (uint8 colour, float16 depth -> float32)", lambda: (torch.index_select(train.rgb, 0, a),
                                                                             torch.index_select(train.depth, 0, a).float())),
        ("in-plane roll (OpenCV warps per patch: uint8 colour bilinear, depth/mask nearest; colour -> float32)",
         lambda: rotate_patches(rgb, depth, mask, roll)),
        (f"fractal noise: 4 octaves x 4 planes, {str(noise.gemm_dtype)[6:]} GEMMs", lambda: noise.sample(batch, 64)),
        ("fill (the noise, then a lerp per plane group; no packing)", lambda: noise.fill_batch(rgb_r, depth_r, mask_r)),
        (f"format anchors + copy 600 template patches ({str(ds.input_dtype)[6:]})", pack_out),
    ]
    times = interleaved_times([fn for _, fn in calls], repeats)
    return [{"stage": name, "ms": 1e3 * t} for (name, _), t in zip(calls, times)]


#: Batch generation's budget: at most this share of a training step, for every noise (issues 3 and 37).
TARGET = 0.15


def verdicts(rows: list[dict], target: float = TARGET) -> str:
    """Each noise's batch share of the step against ``target``, e.g. ``none 3.8% (met), shapes 17.4% (NOT met)``."""
    return ", ".join(f"{r['noise']} {100 * r['ratio']:.1f}% ({'met' if r['ratio'] <= target else 'NOT met'})" for r in rows)


def report(rows: list[dict], batch: int, channels, repeats: int = 20) -> str:
    lines = [(f"Batch generation, {batch} triplets, channels {list(channels)}, in-plane roll +-7.5 deg, medians of {repeats} "
              f"calls (torch {torch.__version__}, {torch.get_num_threads()} threads)"),
             "", "| noise | make_batch (ms) | training step (ms) | batch / step |", "|---|---|---|---|"]
    lines += [f"| {r['noise']} | {r['batch_ms']:.1f} | {r['step_ms']:.1f} | {100 * r['ratio']:.1f}% |" for r in rows]
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--channels", default="rgb,depth")
    a = ap.parse_args()
    ch = tuple(a.channels.split(","))
    print(report(main(a.batch, a.repeats, ch), a.batch, ch, a.repeats))
