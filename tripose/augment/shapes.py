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
    def _inside(p: dict[str, torch.Tensor], prefix: str, size: int) -> torch.Tensor:
        """(B, n, S, S) bool: pixels inside each shape."""
        c = torch.linspace(0, 1, size)
        ys, xs = torch.meshgrid(c, c, indexing="ij")
        centre, radius, angle, sides = (p[f"{prefix}_{k}"] for k in ("centre", "radius", "angle", "sides"))
        dx = xs - centre[..., 0, None, None]
        dy = ys - centre[..., 1, None, None]
        ca, sa = torch.cos(angle)[..., None, None], torch.sin(angle)[..., None, None]
        u, v = ca * dx + sa * dy, -sa * dx + ca * dy
        ellipse = (u / radius[..., 0, None, None]) ** 2 + (v / radius[..., 1, None, None]) ** 2 <= 1
        # Regular polygon of circumradius radius[0]: inside if the distance along the polar angle
        # stays under the polygon's edge at that angle.
        k = sides.clamp(min=3)[..., None, None]
        phi = torch.atan2(v, u) % (2 * math.pi / k)
        edge = radius[..., 0, None, None] * torch.cos(math.pi / k) / torch.cos(phi - math.pi / k)
        polygon = torch.sqrt(u * u + v * v) <= edge
        return torch.where(sides[..., None, None] == 0, ellipse, polygon)

    def _paint(self, rgb, depth, p, prefix, size, depth_of, only=None):
        inside = self._inside(p, prefix, size)
        if only is not None:
            inside = inside & only[:, None, None, None]
        colour, d = p[f"{prefix}_colour"], depth_of(p[f"{prefix}_depth"])
        weight = inside.to(rgb.dtype)
        rgb, depth = rgb.clone(), depth.clone()  # the inputs may be expanded views or the caller's
        for i in range(inside.shape[1]):  # painter's order: later shapes cover earlier ones
            m = weight[:, i : i + 1]
            rgb.lerp_(colour[:, i, :, None, None].expand_as(rgb), m)
            depth.lerp_(d[:, i, None, None, None].expand_as(depth), m)
        return rgb, depth

    def draw(self, params, x):
        size = x.shape[-1]
        obj_depth = _object_depth(x)
        spread = self.depth_spread
        behind = lambda u: obj_depth[:, None] - spread / 2 + 1.5 * spread * u  # noqa: E731
        base = params["base"]
        bg_rgb = base[:, :3, None, None].expand(-1, -1, size, size)
        bg_depth = (obj_depth[:, None, None, None] + spread * base[:, 3, None, None, None]).expand(-1, -1, size, size)
        bg_rgb, bg_depth = self._paint(bg_rgb, bg_depth, params, "back", size, behind)
        return bg_rgb, bg_depth

    def apply_transform(self, input, params, flags, transform=None):
        out = super().apply_transform(input, params, flags, transform)
        if self.p_foreground == 0 or self.foreground == 0:
            return out
        rgb, depth, mask = unpack(out)
        obj_depth = _object_depth(input)
        spread = self.depth_spread
        in_front = lambda u: (obj_depth[:, None] - spread * (0.5 + 0.5 * u)).clamp(min=0)  # noqa: E731
        rgb, depth = self._paint(rgb, depth, params, "front", input.shape[-1], in_front, only=params["front_on"])
        return pack(rgb, depth, mask)
