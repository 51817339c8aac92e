"""Background fills for synthetic patches, applied where the object mask is 0.

Every generator samples colour and depth backgrounds for a batch from a ``torch.Generator``
(same seed, same backgrounds) and :func:`fill` pastes them behind the object.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def fill(
    rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor, bg_rgb: torch.Tensor, bg_depth: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Pastes backgrounds behind the object.

    Args:
        rgb: (B, 3, S, S) colour in [0, 1].
        depth: (B, 1, S, S) normalised depth.
        mask: (B, 1, S, S) bool object pixels.
        bg_rgb: (B, 3, S, S) background colour.
        bg_depth: (B, 1, S, S) background normalised depth.

    Returns:
        The filled (rgb, depth).
    """
    return torch.where(mask, rgb, bg_rgb), torch.where(mask, depth, bg_depth)


def value_noise(
    shape: tuple[int, int, int, int], cells: int, generator: torch.Generator
) -> torch.Tensor:
    """Smooth noise in [0, 1]: uniform values on a ``cells`` x ``cells`` grid, bilinearly upsampled.

    Args:
        shape: (B, C, S, S) output shape.
        cells: grid cells across the patch (>= 1).

    Returns:
        (B, C, S, S) noise.
    """
    b, c, h, w = shape
    grid = torch.rand((b, c, cells + 1, cells + 1), generator=generator)
    return F.interpolate(grid, size=(h, w), mode="bilinear", align_corners=True)


class NoBackground:
    """Leaves the black (colour 0, depth far) background of the renders."""

    def __call__(self, batch: int, size: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor] | None:
        return None


class WhiteNoise:
    """Uniform [0, 1] noise per pixel, per colour channel, and for depth."""

    def __call__(self, batch: int, size: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        return (
            torch.rand((batch, 3, size, size), generator=generator),
            torch.rand((batch, 1, size, size), generator=generator),
        )


class FractalNoise:
    """Octaves of value noise summed with a gain per octave (a fractal, 1/f-like texture).

    Args:
        base_cells: grid cells of the first octave.
        octaves: number of octaves; each doubles the frequency.
        gain: amplitude factor from one octave to the next.
    """

    def __init__(self, base_cells: int = 2, octaves: int = 4, gain: float = 0.5) -> None:
        if base_cells < 1:
            raise ValueError(f"noise.base_cells must be >= 1, got {base_cells}")
        if octaves < 1:
            raise ValueError(f"noise.octaves must be >= 1, got {octaves}")
        if not 0 < gain <= 1:
            raise ValueError(f"noise.gain must be in (0, 1], got {gain}")
        self.base_cells, self.octaves, self.gain = base_cells, octaves, gain

    def __call__(self, batch: int, size: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        total = torch.zeros((batch, 4, size, size))
        weight = 0.0
        for o in range(self.octaves):
            a = self.gain**o
            total += a * value_noise((batch, 4, size, size), min(self.base_cells * 2**o, size), generator)
            weight += a
        total /= weight
        # Stretch each sample's values to a random offset and contrast (per channel), so that
        # nearly flat colours, gentle gradients and busy textures all occur.
        span = 0.05 + 0.95 * torch.rand((batch, 4, 1, 1), generator=generator)
        lo = torch.rand((batch, 4, 1, 1), generator=generator) * (1 - span)
        hi = lo + span
        mn = total.amin(dim=(2, 3), keepdim=True)
        mx = total.amax(dim=(2, 3), keepdim=True)
        total = lo + (hi - lo) * (total - mn) / (mx - mn + 1e-6)
        return total[:, :3], total[:, 3:]


class SmoothColour:
    """A random colour with gentle smooth variation and a tilted depth plane behind the object.

    Used for the rendered test set: a background family unlike the training fills.
    """

    def __call__(self, batch: int, size: int, generator: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
        base = torch.rand((batch, 3, 1, 1), generator=generator)
        cells = int(torch.randint(2, 6, (1,), generator=generator))
        rgb = (base + 0.35 * (value_noise((batch, 3, size, size), cells, generator) - 0.5)).clamp(0, 1)
        ys, xs = torch.meshgrid(torch.linspace(-0.5, 0.5, size), torch.linspace(-0.5, 0.5, size), indexing="ij")
        a = 0.55 + 0.45 * torch.rand((batch, 1, 1, 1), generator=generator)
        bx, by = (torch.rand((2, batch, 1, 1, 1), generator=generator) - 0.5) * 0.6
        depth = (a + bx * xs + by * ys).clamp(0, 1)
        return rgb, depth


def make_background(kind: str, **kwargs: float) -> NoBackground | WhiteNoise | FractalNoise | SmoothColour:
    """Background generator by name (``noise.kind``): none | white | fractal | smooth."""
    kinds = {"none": NoBackground, "white": WhiteNoise, "fractal": FractalNoise, "smooth": SmoothColour}
    if kind not in kinds:
        raise ValueError(f"noise.kind: unknown background {kind!r}; choose from {sorted(kinds)}")
    return kinds[kind](**kwargs)
