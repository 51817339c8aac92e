"""Training step speed: patches/s through Lightning against the bare network on the same batch.

Issue 5's target: >= 1,000 patches/s forward+backward for a 300-triplet (900-patch) batch. The
Lightning figure is the median duration between ``on_train_batch_start`` and
``on_train_batch_end`` (forward, loss, logging, backward, Adam) on a fixed batch, so batch
generation is left out (``bench.batch_generation`` times it); the bare figure is the same
forward, loss, backward and Adam step without Lightning. ``bf16-mixed`` is timed only where the
CPU runs bfloat16 on its own units (:func:`tripose.run.config.cpu_has_bf16`, as the trainer
chooses): elsewhere oneDNN emulates it (the paper network's step took 8.8 s against 975 ms in
fp32 on an AVX2-only EPYC), no run would use it, and its 40 Lightning and 21 bare steps took
about 9 minutes of that ``make bench``. Now 25 Lightning steps (the last 20 timed) and 21
bare ones.

``python -m bench.training``
"""
from __future__ import annotations

import statistics
import time
from functools import partial

import lightning as L
import torch
from torch.utils.data import DataLoader, IterableDataset

from bench.fake import fake_set
from bench.timing import bare_step, median_time
from tripose.augment.noises import FractalNoise
from tripose.data.datamodule import TripletBatches
from tripose.data.patches import InputFormat
from tripose.data.triplets import TripletSampler
from tripose.lit.module import TriposeModule
from tripose.losses.triplet import TripletPairLoss
from tripose.models.descriptor import DescriptorNet
from tripose.run.builders import input_dtype
from tripose.run.config import cpu_has_bf16
from tripose.run.runtime import keep_freed_memory


class _Fixed(IterableDataset):
    def __init__(self, batch: dict, steps: int) -> None:
        self.batch, self.steps = batch, steps

    def __iter__(self):
        for _ in range(self.steps):
            yield self.batch


class _StepTimer(L.Callback):
    def __init__(self) -> None:
        self.times: list[float] = []

    def on_train_batch_start(self, *args) -> None:
        self._t = time.perf_counter()

    def on_train_batch_end(self, *args) -> None:
        self.times.append(time.perf_counter() - self._t)


def precisions() -> tuple[str, ...]:
    """The precisions to time: fp32 always, bf16 autocast where the CPU has bf16 units."""
    return ("bf16-mixed", "32-true") if cpu_has_bf16() else ("32-true",)


def main(batch: int = 300, steps: int = 25) -> dict:  # 20 timed after 5 warm-up steps (40 before 21773a5, 2026-12-18)
    keep_freed_memory()
    torch.manual_seed(0)
    db, train = fake_set(6 * 623, 6, 64, 0), fake_set(6 * 2359, 6, 64, 1)
    sampler = TripletSampler(train.obj, train.q, db.obj, db.q, seed=0)
    fmt = InputFormat(("rgb", "depth"), "fixed", 0.4)
    out = {}
    for precision in precisions():
        # The batch as tripose.train makes it for this precision (bfloat16 for bf16-mixed).
        x = TripletBatches(train, db, sampler, FractalNoise(), fmt, batch, 1, input_dtype=input_dtype(precision)).make_batch()
        net = DescriptorNet(4, 32, 64)
        loss = TripletPairLoss("dynamic", 4.0, margin_scale=0.1)
        module = TriposeModule(net, loss, partial(torch.optim.Adam, lr=1e-3), names=[f"o{i}" for i in range(6)])
        timer = _StepTimer()
        trainer = L.Trainer(accelerator="cpu", devices=1, precision=precision, max_steps=steps, logger=False,
                            enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                            limit_val_batches=0, callbacks=[timer], log_every_n_steps=10)
        trainer.fit(module, train_dataloaders=DataLoader(_Fixed(x, steps), batch_size=None))
        t_lit = statistics.median(timer.times[5:])
        opt = torch.optim.Adam(net.parameters(), 1e-3)
        t_bare = median_time(bare_step(net, loss, opt, x, precision.startswith("bf16")), 20)
        out[precision] = {"lightning_ms": 1e3 * t_lit, "bare_ms": 1e3 * t_bare,
                          "lightning_patches_per_s": 3 * batch / t_lit, "bare_patches_per_s": 3 * batch / t_bare,
                          "overhead": t_lit / t_bare}
    return out


def report(r: dict, batch: int = 300) -> str:
    lines = [f"{batch} triplets = {3 * batch} patches of 4 x 64 x 64 per step, the paper's network", "",
             "| precision | Lightning step (ms) | patches/s | bare step (ms) | patches/s | Lightning / bare |", "|---|---|---|---|---|---|"]
    for p, v in r.items():
        lines.append(f"| {p} | {v['lightning_ms']:.0f} | {v['lightning_patches_per_s']:,.0f} | {v['bare_ms']:.0f} | "
                     f"{v['bare_patches_per_s']:,.0f} | {v['overhead']:.2f} |")
    if "bf16-mixed" not in r:
        lines += ["", ("bf16-mixed: not timed, this CPU has no bfloat16 units (oneDNN would emulate it; the trainer "
                       "runs `32-true` here, `trainer.precision`).")]
    return "\n".join(lines)


if __name__ == "__main__":
    print(report(main()))
