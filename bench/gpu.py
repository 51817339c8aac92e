"""``make bench-gpu``: the GPU check, sized for under 5 minutes on one GPU (never run on one yet).

What a GPU changes for tripose, measured the way the CPU benchmarks measure it:

- the training step (forward, triplet + pair loss, backward, Adam) of the paper's network and the
  wide one on a 300-triplet batch, bf16 autocast, channels-last, patches/s;
- batch generation (on the CPU, as training does it) against that faster step: its share of a
  step, the figure the CPU budget keeps at <= 15%;
- the Predictor's network and search for one detection and for a frame's batch of them, against
  4,984 templates (LM-O's 8 objects), on the GPU: the templates' descriptors searched with torch
  there (faiss-gpu is not a dependency: faiss-cpu would search on the CPU).

It needs torch with CUDA; batch generation also needs the rest of tripose's dependencies (kornia,
trimesh, pyrender, ...): on a machine without them it is reported as not measured, with the reason.
Results: ``bench/results/gpu.json`` and the "GPU" section printed as markdown (paste it into
docs/benchmarks.md). Without a GPU, ``--device cpu`` runs the same code on the CPU (a check of the
script, not a figure to report).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from bench.timing import bare_step, median_time

ROOT = Path(__file__).resolve().parents[1]


def _median_ms(fn, device: torch.device, repeats: int, warmup: int = 3) -> float:
    """Median milliseconds (:func:`bench.timing.median_time`), the device synchronised around each call."""
    sync = (lambda: torch.cuda.synchronize(device)) if device.type == "cuda" else None
    return 1e3 * median_time(fn, repeats, warmup, sync)


def _batch(n: int, channels: int, size: int, device: torch.device, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    q = torch.nn.functional.normalize(torch.randn(2 * n, 4, generator=g), dim=1)
    return {
        "x": torch.rand(3 * n, channels, size, size, generator=g).to(device).contiguous(memory_format=torch.channels_last),
        "q_anchor": q[:n].to(device), "q_pusher": q[n:].to(device),
        "obj_anchor": torch.randint(8, (n,), generator=g).to(device), "obj_pusher": torch.randint(8, (n,), generator=g).to(device),
    }


def training_step(device: torch.device, batch: int = 300, size: int = 64, repeats: int = 20) -> list[dict]:
    """Patches/s of a full step, per network, bf16 autocast (the trainer's bf16-mixed)."""
    from tripose.losses.triplet import TripletPairLoss
    from tripose.models.convnet import ConvNet
    from tripose.models.descriptor import DescriptorNet

    rows = []
    for name, make in (("paper (wohlhart), rgb+depth", lambda: DescriptorNet(4, 32, size)),
                       ("wide, rgb", lambda: ConvNet(3, 32, size, widths=(32, 64, 128)))):
        net = make().to(device).to(memory_format=torch.channels_last)
        x = _batch(batch, net.in_channels, size, device)
        loss = TripletPairLoss("dynamic", 4.0, margin_scale=0.1)
        opt = torch.optim.Adam(net.parameters(), 1e-3)
        ms = _median_ms(bare_step(net, loss, opt, x, True, device.type), device, repeats)
        rows.append({"network": name, "ms": ms, "patches_per_s": 3 * batch / ms * 1e3})
    return rows


def batch_generation(batch: int = 300, repeats: int = 10) -> dict:
    """CPU batch generation as training does it (fractal noise, roll, rgb), ms per batch; or why not."""
    try:
        from bench.fake import fake_set
        from tripose.augment.inplane import InplaneJitter
        from tripose.augment.noises import FractalNoise
        from tripose.data.datamodule import TripletBatches
        from tripose.data.patches import InputFormat
        from tripose.data.triplets import TripletSampler
    except ImportError as e:  # the GPU image lacks some of tripose's dependencies unless carried
        return {"measured": False, "why": f"{type(e).__name__}: {e}"}
    db, train = fake_set(8 * 623, 8, 64, 0), fake_set(8 * 2359, 8, 64, 1)
    sampler = TripletSampler(train.obj, train.q, db.obj, db.q, seed=0)
    ds = TripletBatches(train, db, sampler, FractalNoise(), InputFormat(("rgb",), "fixed", 0.25), batch, 1,
                        InplaneJitter(7.5), input_dtype=torch.bfloat16)
    ms = _median_ms(ds.make_batch, torch.device("cpu"), repeats, warmup=2)
    return {"measured": True, "ms": ms, "threads": torch.get_num_threads()}


def predictor(device: torch.device, templates: int = 4984, detections: int = 6, repeats: int = 30) -> dict:
    """The Predictor's network + search on the device: one detection, and a frame's batch."""
    from tripose.models.convnet import ConvNet
    from tripose.retrieval.index import Index

    net = ConvNet(3, 32, 64, widths=(32, 64, 128)).to(device).eval()
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        f_db = torch.cat([net(torch.rand(512, 3, 64, 64, generator=g).to(device)) for _ in range(templates // 512 + 1)])[:templates]
    index = Index(f_db, "torch")

    def one(n: int):
        x = torch.rand(n, 3, 64, 64, generator=g).to(device)

        def run() -> None:
            with torch.no_grad(), torch.autocast(device.type, dtype=torch.bfloat16, enabled=device.type == "cuda"):
                f = net(x).float()
            index.search(f, 5)

        return run

    t1 = _median_ms(one(1), device, repeats)
    tb = _median_ms(one(detections), device, repeats)
    return {"templates": templates, "one_ms": t1, "batch": detections, "batch_ms": tb, "per_detection_ms": tb / detections,
            "search": "torch on the device (faiss-gpu is not installed; faiss-cpu searches on the CPU)"}


def report(r: dict) -> str:
    lines = ["## GPU", f"Written by `make bench-gpu` on {r['device_name']} (torch {r['torch']}); medians after warm-up.", "",
             "| training step, 300 triplets, bf16 autocast | ms | patches/s |", "|---|---|---|"]
    lines += [f"| {s['network']} | {s['ms']:.2f} | {s['patches_per_s']:,.0f} |" for s in r["training_step"]]
    b = r["batch_generation"]
    lines.append("")
    if b["measured"]:
        wide = next(s for s in r["training_step"] if s["network"].startswith("wide"))
        share = b["ms"] / (b["ms"] + wide["ms"])
        lines.append(f"Batch generation on the CPU ({b['threads']} threads): {b['ms']:.1f} ms per 300-triplet batch, "
                     f"{100 * share:.0f}% of a step with the wide network on this GPU (CPU target: <= 15%).")
    else:
        lines.append(f"Batch generation: not measured here ({b['why']}); carry tripose's dependencies as wheels "
                     "(`make gpu-wheels`).")
    p = r["predictor"]
    lines += ["", f"Predictor network + search against {p['templates']:,} templates: {p['one_ms']:.2f} ms for one detection, "
              f"{p['batch_ms']:.2f} ms for {p['batch']} ({p['per_detection_ms']:.2f} ms each); search: {p['search']}. "
              "Crop, cut and the translation rounds run on the CPU as on a CPU-only machine (bench.detection_real)."]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda", help="cuda (the check) or cpu (a dry run of the script)")
    args = ap.parse_args()
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise SystemExit("bench.gpu: no CUDA device visible to torch (run it on a GPU machine, or --device cpu for a dry run)")
    if device.type == "cuda":
        torch.backends.cudnn.benchmark = True
    t0 = time.perf_counter()
    r = {"device": str(device), "device_name": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
         "torch": torch.__version__, "training_step": training_step(device), "batch_generation": batch_generation(),
         "predictor": predictor(device)}
    r["seconds"] = time.perf_counter() - t0
    print(report(r))
    if device.type != "cuda":
        print(f"\n({r['seconds']:.0f} s; a dry run on the CPU: nothing written)")
        return
    out = ROOT / "bench" / "results" / "gpu.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(r, indent=2))
    tmp.replace(out)  # whole or not at all
    print(f"\n({r['seconds']:.0f} s; {out})")


if __name__ == "__main__":
    main()
