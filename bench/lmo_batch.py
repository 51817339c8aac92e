"""The LM-O colour preset's batch against its training step, stage by stage.

``bench.batch_generation`` times the paper's set-up (300 triplets, no colour jitter, no
occluders, no real clutter). The real-photo preset (``+experiment=lmo_colour``) draws 100
triplets per step with every augmentation on: fractal fill, real clutter, occluders, colour
jitter, in-plane roll, and steps the wide network. This times its ``make_batch`` and each stage
(the same public calls, in ``make_batch``'s order) against one bare step of that network and
loss, interleaved. Sets are random stand-ins of the real sizes (8 objects, 2,359 training views
and 623 templates each, 256 of the training samples real crops): only tensor work is timed.

``python -m bench.lmo_batch [--repeats 20]``
"""
from __future__ import annotations

import argparse

import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from bench.fake import fake_set
from bench.timing import bare_step, interleaved_times
from tripose.augment.clutter import RealClutter
from tripose.augment.inplane import InplaneJitter, rotate_patches
from tripose.conf import CONF_DIR
from tripose.data.datamodule import TripletBatches
from tripose.data.patches import InputFormat
from tripose.data.triplets import SamplingSpec, TripletSampler
from tripose.run.builders import input_dtype, occlusion
from tripose.run.runtime import keep_freed_memory

OBJECTS, TRAIN_PER_OBJECT, DB_PER_OBJECT, REAL = 8, 2359, 623, 256


def preset_batches(repeats: int = 20) -> tuple[list[dict], dict]:
    """(stage rows {stage, ms}, {batch_ms, step_ms, ratio, triplets}) for the LM-O colour preset."""
    keep_freed_memory()
    torch.manual_seed(0)
    with initialize_config_dir(str(CONF_DIR), version_base=None):
        cfg = compose("train", overrides=["+experiment=lmo_colour", "data.root=/nonexistent"])
    sp = SamplingSpec.from_mapping(cfg.data)
    db = fake_set(OBJECTS * DB_PER_OBJECT, OBJECTS, cfg.patch.size, 0)
    train = fake_set(OBJECTS * TRAIN_PER_OBJECT, OBJECTS, cfg.patch.size, 1)
    train.real[-REAL:] = True
    sampler = TripletSampler(train.obj, train.q, db.obj, db.q, sp.p_same_object, seed=0, real=train.real, p_real=sp.p_real)
    fmt = InputFormat(tuple(cfg.patch.channels), cfg.patch.rgb_norm, cfg.patch.cube)
    noise, color, occ = instantiate(cfg.noise), instantiate(cfg.augment.color), occlusion(cfg)
    jitter = InplaneJitter(cfg.augment.inplane_deg)
    clutter = RealClutter(train.rgb[train.real], train.depth[train.real], sp.p_real_background)
    dt = input_dtype(cfg.trainer.precision)
    ds = TripletBatches(train, db, sampler, noise, fmt, sp.batch_size, 1, jitter, color, clutter, input_dtype=dt,
                        occlusion=occ)
    net = instantiate(cfg.model)
    loss = instantiate(cfg.loss)
    opt = torch.optim.Adam(net.parameters(), 1e-3)
    step = bare_step(net, loss, opt, ds.make_batch(), dt == torch.bfloat16)
    t_batch, t_step = interleaved_times([ds.make_batch, step], repeats)

    # The stages on one drawn batch, as make_batch calls them.
    b, g = sp.batch_size, sampler.generator
    roll = jitter(b, g)
    a, *_ = sampler.sample(b, roll)
    rgb = torch.index_select(ds._rgb_hwc, 0, a).permute(0, 3, 1, 2)
    depth, mask = torch.index_select(train.depth, 0, a).float(), torch.index_select(train.mask, 0, a)
    rendered = ~train.real[a]
    rolled = rotate_patches(rgb, depth, mask, roll)
    filled = noise.fill_batch(*rolled[:3])
    cluttered = clutter(*filled, rolled[2], rendered, g)
    occluded = occ(*cluttered, rolled[2], rendered, *ds._occluders, ds._clutter)
    params = color.sample(b, (cfg.patch.size, cfg.patch.size))
    x = torch.empty((b, *ds.db_x.shape[1:]), dtype=dt)
    calls = [
        ("triplet sampling", lambda: sampler.sample(b, roll)),
        ("in-plane roll (OpenCV warps)", lambda: rotate_patches(rgb, depth, mask, roll)),
        (f"background fill ({cfg.noise._target_.rsplit('.', 1)[-1]})", lambda: noise.fill_batch(*rolled[:3])),
        ("real clutter behind rendered anchors", lambda: clutter(*filled, rolled[2], rendered, g)),
        ("occluders", lambda: occ(*cluttered, rolled[2], rendered, *ds._occluders, ds._clutter)),
        ("colour jitter: draw (pixel noise included)", lambda: color.sample(b, (cfg.patch.size, cfg.patch.size))),
        ("colour jitter: apply (gain, contrast, saturation, blur, noise)", lambda: color.apply(occluded[0], params)),
        ("format anchors", lambda: fmt(occluded[0], occluded[1], out=x)),
    ]
    times = interleaved_times([fn for _, fn in calls], repeats)
    rows = [{"stage": name, "ms": 1e3 * t} for (name, _), t in zip(calls, times)]
    return rows, {"batch_ms": 1e3 * t_batch, "step_ms": 1e3 * t_step, "ratio": t_batch / t_step, "triplets": b}


def report(rows: list[dict], whole: dict) -> str:
    lines = [f"LM-O colour preset: make_batch {whole['batch_ms']:.1f} ms against a bare step of its network "
             f"{whole['step_ms']:.1f} ms ({whole['triplets']} triplets): {100 * whole['ratio']:.1f}% "
             f"(torch {torch.__version__}, {torch.get_num_threads()} threads)", "",
             "| stage | ms |", "|---|---|"]
    lines += [f"| {r['stage']} | {r['ms']:.1f} |" for r in rows]
    return "\n".join(lines)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=20)
    a = ap.parse_args()
    print(report(*preset_batches(a.repeats)))
