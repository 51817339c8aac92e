"""Fractal noise on a Perlin or a simplex basis: value histograms, radially averaged power
spectra and time per batch (docs/design-decisions.md, "Fractal noise: Perlin or simplex").

``python -m bench.noise_basis``: prints a markdown table.
"""
from __future__ import annotations

import time

import torch

from tripose.augment.noises import FractalNoise


def spectrum(x: torch.Tensor, bands: int = 8) -> torch.Tensor:
    """Radially averaged power of (N, S, S) planes (mean removed) in ``bands`` equal frequency
    bands up to Nyquist, as fractions of the total power; (bands,)."""
    s = x.shape[-1]
    p = torch.fft.fftshift(torch.fft.fft2(x - x.mean(dim=(-2, -1), keepdim=True)), dim=(-2, -1)).abs().pow(2).mean(0)
    f = torch.fft.fftshift(torch.fft.fftfreq(s))
    r = torch.sqrt(f[:, None] ** 2 + f[None, :] ** 2)
    band = (r / 0.5 * bands).long().clamp(max=bands - 1)
    out = torch.zeros(bands).index_add_(0, band.flatten(), p.flatten())
    return out / out.sum()


def measure(basis: str, batch: int = 300, size: int = 64, draws: int = 8) -> dict:
    noise = FractalNoise(seed=0, basis=basis, gemm_dtype="float32")
    planes = torch.cat([noise.sample(batch, size)["values"].float().reshape(-1, size, size) for _ in range(draws)])
    noise.sample(batch, size)  # warm
    t0 = time.perf_counter()
    for _ in range(3):
        noise.sample(batch, size)
    ms = (time.perf_counter() - t0) / 3 * 1000
    grad = (planes[:, :, 1:] - planes[:, :, :-1]).abs().mean()
    return {"basis": basis, "spectrum": spectrum(planes), "mean": float(planes.mean()), "std": float(planes.std()),
            "mean_abs_gradient": float(grad), "ms_per_batch": ms, "planes": len(planes)}


def main() -> None:
    torch.set_num_threads(2)
    rows = [measure("perlin"), measure("simplex")]
    bands = len(rows[0]["spectrum"])
    print(f"{rows[0]['planes']} planes of 64 px per basis (300-anchor batches, 4 octaves, after the contrast stretch)\n")
    print("| basis | mean | std | mean abs. neighbour difference | " + " | ".join(f"band {i + 1}" for i in range(bands))
          + " | ms per 300-anchor batch |")
    print("|---" * (bands + 5) + "|")
    for r in rows:
        print(f"| {r['basis']} | {r['mean']:.3f} | {r['std']:.3f} | {r['mean_abs_gradient']:.4f} | "
              + " | ".join(f"{v:.3f}" for v in r["spectrum"].tolist()) + f" | {r['ms_per_batch']:.1f} |")
    diff = (rows[0]["spectrum"] - rows[1]["spectrum"]).abs().sum() / 2
    print(f"\ntotal-variation distance between the two spectra: {float(diff):.3f}")


if __name__ == "__main__":
    main()
