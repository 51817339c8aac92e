"""``noise=shapes``: random ellipses and polygons of uniform colour behind (and some in front
of) the object, at depths near its own."""
from __future__ import annotations

import math

import torch

from tripose.augment.packed import BackgroundNoise, pack, unpack


def _object_depth(x: torch.Tensor) -> torch.Tensor:
    """Mean normalised depth of each packed patch's object pixels; 0.5 where there are none. (B,)"""
    _, depth, mask = unpack(x)
    m = mask.float()
    n = m.sum(dim=(1, 2, 3))
    return torch.where(n > 0, (depth * m).sum(dim=(1, 2, 3)) / n.clamp(min=1), torch.full_like(n, 0.5))


class Shapes(BackgroundNoise):
    """``noise=shapes``: random ellipses and polygons of uniform colour at depths near the object's.

    Shapes are painted one over the other on a random uniform base. With probability
    ``p_foreground`` per sample, ``foreground`` more shapes are painted over the object as
    well, in front of it (partial occlusion, as clutter does in real scenes).

    Args:
        count: shapes behind the object per sample.
        min_size, max_size: shape radius as a fraction of the patch side.
        depth_spread: shape depths are the object's mean depth + U(-spread/2, spread), normalised.
        p_foreground: probability that a sample also gets shapes over the object.
        foreground: number of such shapes.
    """

    draws_from_params = False  # shape depths follow the object's mean depth

    def __init__(
        self, count: int = 12, min_size: float = 0.05, max_size: float = 0.35, depth_spread: float = 0.4,
        p_foreground: float = 0.0, foreground: int = 1, seed: int = 0,
    ) -> None:
        super().__init__(seed)
        if count < 1 or foreground < 0:
            raise ValueError(f"noise.count must be >= 1 and noise.foreground >= 0, got {count}, {foreground}")
        if not 0 < min_size <= max_size:
            raise ValueError(f"noise.min_size/max_size must satisfy 0 < min <= max, got {min_size}, {max_size}")
        if not 0 <= p_foreground <= 1:
            raise ValueError(f"noise.p_foreground must be in [0, 1], got {p_foreground}")
        self.count, self.min_size, self.max_size = count, min_size, max_size
        self.depth_spread, self.p_foreground, self.foreground = depth_spread, p_foreground, foreground

    def _shapes(self, batch: int, n: int) -> dict[str, torch.Tensor]:
        g = self.generator
        r = lambda *s: torch.rand((batch, n, *s), generator=g)  # noqa: E731
        return {
            "centre": r(2), "radius": self.min_size + (self.max_size - self.min_size) * r(2), "angle": r() * math.pi,
            # 0 = ellipse, 3..6 = polygon with that many sides
            "sides": torch.where(r() < 0.5, 0, torch.randint(3, 7, (batch, n), generator=g)).float(),
            "colour": r(3), "depth": r(),
        }

    def sample(self, batch: int, size: int) -> dict[str, torch.Tensor]:
        back = self._shapes(batch, self.count)
        front = self._shapes(batch, max(self.foreground, 1))
        return {
            "base": torch.rand((batch, 4), generator=self.generator),
            **{f"back_{k}": v for k, v in back.items()},
            **{f"front_{k}": v for k, v in front.items()},
            "front_on": torch.rand(batch, generator=self.generator) < self.p_foreground,
        }

    @staticmethod
    def _inside(c: torch.Tensor, centre: torch.Tensor, radius: torch.Tensor, angle: torch.Tensor,
                sides: torch.Tensor) -> torch.Tensor:
        """(b, S, S) bool: the pixels inside each of b shapes (one per patch), at pixel coordinates
        ``c`` (S,) in [0, 1]; centre (b, 2), radius (b, 2), angle (b,), sides (b,) as sampled.

        Each test is a sum of a term along x and a term along y, so it is built from (b, S)
        vectors by one broadcast add per pixel: an ellipse (x', y' in its rotated, radius-scaled
        frame) is x'^2 + y'^2 <= 1; a regular k-gon of circumradius r is the k half-planes whose
        normals point at its edges' midpoints, at the apothem r cos(pi / k).
        """
        b, size = len(sides), len(c)
        out = torch.empty((b, size, size), dtype=torch.bool)
        dx = c[None, :] - centre[:, 0, None]  # (b, S) along x
        dy = c[None, :] - centre[:, 1, None]  # (b, S) along y
        ell = (sides == 0).nonzero().squeeze(1)
        if len(ell):
            ca, sa = torch.cos(angle[ell])[:, None], torch.sin(angle[ell])[:, None]
            rx, ry = radius[ell, 0, None], radius[ell, 1, None]
            ex, ey = dx[ell], dy[ell]
            u = (ca * ex / rx)[:, None, :] + (sa * ey / rx)[:, :, None]
            v = (-sa * ex / ry)[:, None, :] + (ca * ey / ry)[:, :, None]
            out[ell] = u * u + v * v <= 1
        for k in range(3, 7):  # the k-gons: k half-planes each
            pol = (sides == k).nonzero().squeeze(1)
            if not len(pol):
                continue
            a, px, py = angle[pol], dx[pol], dy[pol]
            apothem = (radius[pol, 0] * math.cos(math.pi / k))[:, None, None]
            inside = None
            for j in range(k):
                th = a + (2 * j + 1) * math.pi / k
                h = (torch.cos(th)[:, None] * px)[:, None, :] + (torch.sin(th)[:, None] * py)[:, :, None] <= apothem
                inside = h if inside is None else inside.logical_and_(h)
            out[pol] = inside
        return out

    def _cover(self, p: dict[str, torch.Tensor], prefix: str, size: int, only: torch.Tensor | None = None) -> torch.Tensor:
        """(B, S, S) the painter's order of the ``prefix`` shapes: at each pixel, 1 + the last
        shape slot that covers it (0: none). Drawn slot by slot into one index map, a (B, S, S)
        pass per slot rather than a (B, n, S, S) tensor; ``only`` (B,) bool: the samples that get
        shapes at all."""
        c = torch.linspace(0, 1, size)
        centre, radius, angle, sides = (p[f"{prefix}_{k}"] for k in ("centre", "radius", "angle", "sides"))
        batch, n = sides.shape
        top = torch.zeros((batch, size, size), dtype=torch.uint8 if n < 256 else torch.int32)
        for i in range(n):
            inside = self._inside(c, centre[:, i], radius[:, i], angle[:, i], sides[:, i])
            if only is not None:
                inside.logical_and_(only[:, None, None])
            top.masked_fill_(inside, i + 1)
        return top

    @staticmethod
    def _lookup(palette: torch.Tensor, top: torch.Tensor) -> torch.Tensor:
        """(B, C, S, S): each pixel's entry of its sample's (B, m, C) ``palette`` at index ``top`` (B, S, S)."""
        b, m, ch = palette.shape
        size = top.shape[-1]
        # One row lookup into the batch's palettes stacked (B * m, C): cheaper than a gather along
        # an expanded (B, S * S, C) index.
        rows = (top.reshape(b, -1).long() + (torch.arange(b) * m)[:, None]).reshape(-1)
        return palette.reshape(b * m, ch).index_select(0, rows).reshape(b, size * size, ch).transpose(1, 2).reshape(b, ch, size, size)

    def _palette(self, p: dict[str, torch.Tensor], prefix: str, depth_of) -> torch.Tensor:
        """(B, n, 4) the ``prefix`` shapes' colour and depth."""
        return torch.cat([p[f"{prefix}_colour"], depth_of(p[f"{prefix}_depth"])[..., None]], -1)

    def draw(self, params, x):
        size = x.shape[-1]
        obj_depth = _object_depth(x)
        spread = self.depth_spread
        behind = lambda u: obj_depth[:, None] - spread / 2 + 1.5 * spread * u  # noqa: E731
        base = params["base"]
        # Index 0 of the palette is the sample's uniform base, under every shape.
        under = torch.cat([base[:, :3], (obj_depth + spread * base[:, 3])[:, None]], 1)[:, None]
        out = self._lookup(torch.cat([under, self._palette(params, "back", behind)], 1), self._cover(params, "back", size))
        return out[:, :3], out[:, 3:]

    def apply_transform(self, input, params, flags, transform=None):
        out = super().apply_transform(input, params, flags, transform)
        if self.p_foreground == 0 or self.foreground == 0:
            return out
        rgb, depth, mask = unpack(out)
        obj_depth = _object_depth(input)
        spread = self.depth_spread
        in_front = lambda u: (obj_depth[:, None] - spread * (0.5 + 0.5 * u)).clamp(min=0)  # noqa: E731
        top = self._cover(params, "front", input.shape[-1], only=params["front_on"])
        palette = self._palette(params, "front", in_front)
        shown = self._lookup(torch.cat([palette[:, :1], palette], 1), top)  # index 0 unused: kept below
        covered = (top > 0)[:, None]
        rgb = torch.where(covered, shown[:, :3].to(rgb.dtype), rgb)
        depth = torch.where(covered, shown[:, 3:].to(depth.dtype), depth)
        return pack(rgb, depth, mask)
