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
        object_gain: optional (lo, hi): before the background fill, each rendered anchor's object
            pixels alone are scaled by U(lo, hi) (:meth:`scale_objects`). A scan's texture is
            not the photo's exposure of the object, while its surroundings are the photo's own;
            the gain above scales object and background together. None: off (nothing drawn).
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
        object_gain: tuple[float, float] | None = None,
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
        if object_gain is not None and not 0 < object_gain[0] <= object_gain[1]:
            raise ValueError(f"augment.color.object_gain must be null or (lo, hi) with 0 < lo <= hi, got {list(object_gain)}")
        self.object_gain = None if object_gain is None else (float(object_gain[0]), float(object_gain[1]))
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

    def scale_objects(self, rgb: torch.Tensor, mask: torch.Tensor, eligible: torch.Tensor) -> torch.Tensor:
        """Scales the object pixels of the ``eligible`` patches by a gain U(object_gain) each.

        Args:
            rgb: (B, 3, S, S) colour in [0, 1]; mask: (B, 1, S, S) bool object pixels;
            eligible: (B,) bool (rendered anchors: a photo's object has its own exposure).

        Returns:
            (B, 3, S, S) clipped to [0, 1]; ``rgb`` itself when ``object_gain`` is None.
        """
        if self.object_gain is None:
            return rgb
        gain = self._u((len(rgb),), *self.object_gain)
        gain = torch.where(eligible, gain, torch.ones_like(gain)).view(-1, 1, 1, 1)
        return torch.where(mask, (rgb * gain).clamp_(0, 1), rgb)

    def __call__(self, rgb: torch.Tensor) -> torch.Tensor:
        """Draws parameters for ``rgb`` (B, 3, H, W), keeps them in ``last_params``, applies them."""
        self.last_params = self.sample(len(rgb), tuple(rgb.shape[-2:]))
        return self.apply(rgb, self.last_params)

