"""Real clutter behind rendered anchors: the surroundings of the real training crops.

Clutter from the dataset's own scenes is closer to the test crops' than any synthetic noise
(``data.p_real_background``). A crop's surroundings are shifted by half its side (+- a quarter,
wrapping) and maybe mirrored, so that its own object moves out of the centre, where the rendered
object stays.
"""
from __future__ import annotations

import torch


class RealClutter:
    """Pastes real crops' surroundings behind a share ``p`` of the rendered anchors of a batch.

    Args:
        rgb: (N, 3, S, S) uint8 colour of the real training crops.
        depth: (N, 1, S, S) normalised depth of the same crops (any float dtype).
        p: probability that a rendered anchor gets them, in [0, 1] (``data.p_real_background``,
            checked with the other config values by :func:`tripose.run.config.validate`).
    """

    def __init__(self, rgb: torch.Tensor, depth: torch.Tensor, p: float) -> None:
        if len(rgb) == 0 or len(rgb) != len(depth):
            raise ValueError(f"real clutter needs crops with colour and depth, got {len(rgb)} and {len(depth)}")
        self.rgb, self.depth, self.p = rgb, depth, float(p)

    def __call__(
        self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor, rendered: torch.Tensor, generator: torch.Generator
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Fills the background of some rendered patches; the inputs are left as they are.

        Args:
            rgb: (B, 3, S, S) float colour in [0, 1].
            depth: (B, 1, S, S) normalised depth.
            mask: (B, 1, S, S) bool object pixels.
            rendered: (B,) bool, the anchors that may get clutter (real crops have their own).
            generator: the draws' generator (the batch stream's, so a batch replays from its seed).

        Returns:
            (rgb, depth): new tensors where any patch changed, else the inputs themselves.
        """
        s = rgb.shape[-1]
        use = rendered & (torch.rand(len(rgb), generator=generator) < self.p)
        rows = use.nonzero().squeeze(1)
        if len(rows) == 0:
            return rgb, depth
        src = torch.randint(len(self.rgb), (len(rows),), generator=generator)
        shifts = s // 2 + torch.randint(-(s // 4), s // 4 + 1, (len(rows), 2), generator=generator)
        flips = torch.rand(len(rows), generator=generator) < 0.5
        # All rows at once: each background is its crop rolled by (dy, dx) and maybe mirrored, a
        # pure re-indexing, so one gather of (row, column) indices per row does it (the per-row
        # torch.roll loop cost ~10 ms a batch in Python and small-tensor overhead).
        k = torch.arange(s)
        ys = (k[None, :] - shifts[:, :1]) % s  # (n, S): out row y comes from row y - dy
        xs = (k[None, :] - shifts[:, 1:]) % s
        xs = torch.where(flips[:, None], xs.flip(1), xs)
        pixel = (ys[:, :, None] * s + xs[:, None, :]).flatten(1)  # (n, S * S) source pixels
        n = len(rows)

        def background(source: torch.Tensor) -> torch.Tensor:  # (n, C, S, S) float, the sources rolled
            bg = torch.index_select(source, 0, src).flatten(2)
            return torch.gather(bg, 2, pixel[:, None, :].expand(-1, bg.shape[1], -1)).view(n, -1, s, s).float()

        m = torch.index_select(mask, 0, rows)
        rgb = rgb.index_copy(0, rows, torch.where(m, torch.index_select(rgb, 0, rows), background(self.rgb) / 255))
        depth = depth.index_copy(0, rows, torch.where(m, torch.index_select(depth, 0, rows), background(self.depth)))
        return rgb, depth
