"""Occluders pasted over rendered training anchors (``augment.occlusion``).

A template is the object alone; the test objects of LM-O stand among others and are up to 30%
hidden (visib >= 0.7). Each rendered anchor gets, with probability ``p``, an occluder in front of
it: the silhouette of another rendered training view, scaled and moved off the centre, painted
with its own colours or, with probability ``p_clutter``, with a real crop's clutter. The covered
share of the anchor's object is kept within [``min_fraction``, ``max_fraction``]: ``tries``
placements are drawn and the first within the bounds is pasted; with none, the anchor stays as
it is. Parameters come from the augmentation's own generator (reseeded per epoch like the other
batch streams).
"""
from __future__ import annotations

import torch
import torch.nn.functional as F


def scale_shift_grid(a: torch.Tensor, tx: torch.Tensor, ty: torch.Tensor, size: int) -> torch.Tensor:
    """``F.affine_grid`` of the maps ``[[a, 0, tx], [0, a, ty]]`` (align_corners=False), built
    from one row per axis.

    Args:
        a, tx, ty: (N,) scale and shifts, normalised coordinates.
        size: the square grid's side S.

    Returns:
        (N, S, S, 2) sampling grid, (x, y) last.
    """
    # affine_grid's batched product of every pixel with a 2x3 map took 7 ms for the ~120
    # placements of a batch; with no rotation, x depends on the column alone and y on the row.
    # The same arithmetic (pixel centre times scale, plus shift) gives its values bit for bit.
    n = len(a)
    base = torch.linspace(-1, 1, size) * (size - 1) / size  # pixel centres, as affine_grid's
    gx = (base * a[:, None] + tx[:, None])[:, None, :].expand(n, size, size)
    gy = (base * a[:, None] + ty[:, None])[:, :, None].expand(n, size, size)
    return torch.stack([gx, gy], -1)


class Occlusion:
    """Random occluders over (B, ., S, S) anchors.

    Args:
        p: probability that an eligible anchor gets an occluder (0 = off).
        max_fraction, min_fraction: bounds of the covered share of the anchor's object pixels.
        scale: (lo, hi) occluder size relative to its own patch.
        offset: (lo, hi) distance of the occluder's centre from the patch centre, in half patch sides.
        p_clutter: probability that the occluder is painted with a real crop's pixels instead of
            its own colours (when real crops are given).
        tries: placements tried per anchor.
        seed: the generator's seed.
    """

    def __init__(
        self, p: float = 0.5, max_fraction: float = 0.3, min_fraction: float = 0.05, scale: tuple[float, float] = (0.5, 1.0),
        offset: tuple[float, float] = (0.5, 1.2), p_clutter: float = 0.5, tries: int = 4, seed: int = 0,
    ) -> None:
        if not 0 <= p <= 1:
            raise ValueError(f"augment.occlusion.p must be in [0, 1], got {p}")
        if not 0 <= min_fraction <= max_fraction <= 1:
            raise ValueError(f"augment.occlusion needs 0 <= min_fraction <= max_fraction <= 1, got {min_fraction}, {max_fraction}")
        if not 0 < scale[0] <= scale[1]:
            raise ValueError(f"augment.occlusion.scale must be (lo, hi) with 0 < lo <= hi, got {list(scale)}")
        if not 0 <= offset[0] <= offset[1]:
            raise ValueError(f"augment.occlusion.offset must be (lo, hi) with 0 <= lo <= hi, got {list(offset)}")
        if not 0 <= p_clutter <= 1:
            raise ValueError(f"augment.occlusion.p_clutter must be in [0, 1], got {p_clutter}")
        if tries < 1:
            raise ValueError(f"augment.occlusion.tries must be >= 1, got {tries}")
        self.p, self.max_fraction, self.min_fraction = float(p), float(max_fraction), float(min_fraction)
        self.scale, self.offset, self.p_clutter, self.tries = tuple(scale), tuple(offset), float(p_clutter), int(tries)
        self.generator = torch.Generator().manual_seed(seed)

    def __call__(
        self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor, eligible: torch.Tensor,
        shapes_rgb: torch.Tensor, shapes_depth: torch.Tensor, shapes_mask: torch.Tensor,
        clutter_rgb: torch.Tensor | None = None,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Pastes occluders.

        Args:
            rgb: (B, 3, S, S) colour in [0, 1]; depth: (B, 1, S, S) normalised depth; mask: (B, 1, S, S)
                bool object pixels of the anchors.
            eligible: (B,) bool, anchors that may be occluded (rendered ones: a photo has its own).
            shapes_rgb: (N, 3, S, S) uint8, shapes_depth: (N, 1, S, S), shapes_mask: (N, 1, S, S) bool:
                the views whose silhouettes are the occluders.
            clutter_rgb: optional (M, 3, S, S) uint8 real crops to paint occluders with.

        Returns:
            (rgb, depth, mask, fraction): the anchors with occluders in front (depth in the cube's
            front half, mask without the covered pixels), and (B,) the covered share of each
            anchor's object (0 where none was pasted).
        """
        g, (b, _, s, _) = self.generator, rgb.shape
        fraction = torch.zeros(b)
        rows = (eligible & (torch.rand(b, generator=g) < self.p)).nonzero().squeeze(1)
        if len(rows) == 0 or len(shapes_mask) == 0:
            return rgb, depth, mask, fraction
        n, t = len(rows), self.tries
        src = torch.randint(len(shapes_mask), (n * t,), generator=g)
        scale = torch.empty(n * t).uniform_(*self.scale, generator=g)
        radius = torch.empty(n * t).uniform_(*self.offset, generator=g)
        angle = torch.rand(n * t, generator=g) * (2 * torch.pi)
        paint_clutter = torch.rand(n * t, generator=g) < self.p_clutter
        clutter_idx = torch.randint(max(1, 0 if clutter_rgb is None else len(clutter_rgb)), (n * t,), generator=g)
        # Output pixel -> occluder pixel: undo the move, then the scaling (normalised coordinates).
        grid = scale_shift_grid(1 / scale, -radius * torch.cos(angle) / scale, -radius * torch.sin(angle) / scale, s)
        # Gathers by index_select (whole rows), not plain indexing's per-element kernel.
        occ = F.grid_sample(torch.index_select(shapes_mask, 0, src).float(), grid, mode="nearest", align_corners=False) > 0.5
        anchor = torch.index_select(mask, 0, rows).repeat_interleave(t, 0)
        area = anchor.flatten(1).sum(1).clamp(min=1)
        cover = (occ & anchor).flatten(1).sum(1) / area
        ok = ((cover >= self.min_fraction) & (cover <= self.max_fraction)).view(n, t)
        has = ok.any(1)
        pick = torch.arange(n) * t + ok.float().argmax(1)  # the first placement within the bounds
        rows, pick = rows[has], pick[has]
        if len(rows) == 0:
            return rgb, depth, mask, fraction
        occ, grid, src = torch.index_select(occ, 0, pick), torch.index_select(grid, 0, pick), src[pick]
        colour = F.grid_sample(torch.index_select(shapes_rgb, 0, src).float() / 255, grid, mode="bilinear", align_corners=False)
        if clutter_rgb is not None and len(clutter_rgb):
            use = paint_clutter[pick]
            colour[use] = torch.index_select(clutter_rgb, 0, clutter_idx[pick][use]).float() / 255
        occ_depth = F.grid_sample(torch.index_select(shapes_depth, 0, src).float(), grid, mode="nearest", align_corners=False)
        rgb = rgb.index_copy(0, rows, torch.where(occ, colour, torch.index_select(rgb, 0, rows)))
        # In front of the anchor's object.
        depth = depth.index_copy(0, rows, torch.where(occ, occ_depth * 0.5, torch.index_select(depth, 0, rows)))
        mask = mask.index_copy(0, rows, torch.index_select(mask, 0, rows) & ~occ)
        fraction[rows] = cover[pick]
        return rgb, depth, mask, fraction
