"""Colour, brightness, blur and sensor-noise augmentation of training anchors (CPU, kornia).

Templates are clean renders; real photos are darker (about half as bright on LineMOD: real /
render ratio B 0.46, G 0.59, R 0.61, DESIGN.md), blurrier and noisier. Jittering the anchors
over that range teaches the network to map a photo next to the clean template of its pose.
Parameters, the pixel noise included, are drawn from the augmentation's own generator and
applied separately, so ``apply(rgb, params)`` replays a batch exactly.
"""
from __future__ import annotations

from typing import NamedTuple

import kornia
import torch


class PhotometricParams(NamedTuple):
    """Per-sample parameters, (B,) or (B, 3): gain, per-channel gain, contrast, saturation, blur
    sigma (0 = none), noise std; and ``pixel_noise`` (B, 3, H, W), the additive noise itself."""

    gain: torch.Tensor
    channel_gain: torch.Tensor
    contrast: torch.Tensor
    saturation: torch.Tensor
    sigma: torch.Tensor
    noise: torch.Tensor
    pixel_noise: torch.Tensor


class Photometric:
    """Random photometric changes of (B, 3, S, S) colour in [0, 1].

    Args:
        gain: (lo, hi) overall brightness factor.
        channel_gain: per-channel factor spread, each channel times U(1 - x, 1 + x) (white balance).
        contrast: contrast factor spread about the patch mean, U(1 - x, 1 + x).
        saturation: saturation factor spread, U(1 - x, 1 + x).
        p_blur: probability of a Gaussian blur, with sigma U(blur_sigma) pixels.
        blur_sigma: (lo, hi) blur sigma.
        noise: largest std of additive Gaussian pixel noise (drawn U(0, noise) per sample).
        seed: the generator's seed.
    """

    def __init__(
        self,
        gain: tuple[float, float] = (0.4, 1.2),
        channel_gain: float = 0.15,
        contrast: float = 0.3,
        saturation: float = 0.3,
        p_blur: float = 0.3,
        blur_sigma: tuple[float, float] = (0.3, 1.2),
        noise: float = 0.03,
        seed: int = 0,
    ) -> None:
        lo, hi = gain
        if not 0 < lo <= hi:
            raise ValueError(f"augment.color.gain must be (lo, hi) with 0 < lo <= hi, got {gain}")
        for key, v in (("channel_gain", channel_gain), ("contrast", contrast), ("saturation", saturation)):
            if not 0 <= v < 1:
                raise ValueError(f"augment.color.{key} must be in [0, 1), got {v}")
        if not 0 <= p_blur <= 1 or not 0 < blur_sigma[0] <= blur_sigma[1]:
            raise ValueError(f"augment.color.p_blur must be in [0, 1] and blur_sigma (lo, hi) > 0, got {p_blur}, {blur_sigma}")
        if noise < 0:
            raise ValueError(f"augment.color.noise must be >= 0, got {noise}")
        self.gain, self.channel_gain, self.contrast, self.saturation = (float(lo), float(hi)), channel_gain, contrast, saturation
        self.p_blur, self.blur_sigma, self.noise = p_blur, (float(blur_sigma[0]), float(blur_sigma[1])), noise
        self.generator = torch.Generator().manual_seed(seed)

    def _u(self, shape: tuple[int, ...], lo: float, hi: float) -> torch.Tensor:
        return lo + (hi - lo) * torch.rand(shape, generator=self.generator)

    def sample(self, batch: int, size: tuple[int, int]) -> PhotometricParams:
        """Draws the parameters for ``batch`` patches of ``size`` (H, W) pixels."""
        c, s = self.channel_gain, self.saturation
        blur = torch.rand(batch, generator=self.generator) < self.p_blur
        sigma = torch.where(blur, self._u((batch,), *self.blur_sigma), torch.zeros(batch))
        gain = self._u((batch,), *self.gain)
        channel_gain = self._u((batch, 3), 1 - c, 1 + c)
        contrast = self._u((batch,), 1 - self.contrast, 1 + self.contrast)
        saturation = self._u((batch,), 1 - s, 1 + s)
        noise = self._u((batch,), 0.0, self.noise)
        # The pixel noise last: the generator's stream is the one drawn before it was recorded here.
        pixel = torch.randn((batch, 3, *size), generator=self.generator) * noise.view(batch, 1, 1, 1)
        return PhotometricParams(gain, channel_gain, contrast, saturation, sigma, noise, pixel)

    def apply(self, rgb: torch.Tensor, p: PhotometricParams) -> torch.Tensor:
        """Applies drawn parameters; (B, 3, S, S) in [0, 1] -> same shape, clipped to [0, 1]."""
        x = rgb * (p.gain[:, None] * p.channel_gain)[:, :, None, None]
        mean = x.mean(dim=(1, 2, 3), keepdim=True)
        x = (x - mean) * p.contrast[:, None, None, None] + mean
        x = kornia.enhance.adjust_saturation(x.clamp(0, 1), p.saturation)
        blurred = p.sigma > 0
        if blurred.any():
            sig = p.sigma[blurred, None].expand(-1, 2)
            x = x.clone()
            x[blurred] = kornia.filters.gaussian_blur2d(x[blurred], (5, 5), sig)
        return (x + p.pixel_noise).clamp(0, 1)

    def __call__(self, rgb: torch.Tensor) -> torch.Tensor:
        """Draws parameters for ``rgb`` (B, 3, H, W), keeps them in ``last_params``, applies them."""
        self.last_params = self.sample(len(rgb), tuple(rgb.shape[-2:]))
        return self.apply(rgb, self.last_params)

