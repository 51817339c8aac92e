"""Background noises for synthetic patches, as kornia augmentations on the CPU.

The patches of a batch travel packed in one tensor, so that colour, depth and mask stay
consistent through kornia: ``(B, 5, S, S)`` = colour (3 planes, [0, 1]), normalised depth
(1 plane, 1 = far) and the object mask (1 plane, 0/1); see :func:`pack` and :func:`unpack`.
Every noise fills the pixels where the mask is 0 (normals, derived from depth later, follow
the filled depth). Parameters are drawn by ``generate_parameters`` from the noise's own seeded
generator and applied by ``apply_transform``, so ``noise(x, params=noise._params)`` replays a
batch exactly.
"""
from __future__ import annotations

import math
from typing import Any

import torch
from kornia.augmentation import AugmentationBase2D


def pack(rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, 3, S, S) colour, (B, 1, S, S) depth, (B, 1, S, S) bool mask -> (B, 5, S, S) float32."""
    return torch.cat([rgb.float(), depth.float(), mask.float()], dim=1)


def unpack(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Inverse of :func:`pack`: (colour, depth, bool mask)."""
    return x[:, :3], x[:, 3:4], x[:, 4:5] > 0.5


def fill(
    rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor, bg_rgb: torch.Tensor, bg_depth: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Pastes backgrounds behind the object: (B, 3|1, S, S) each, ``mask`` bool; returns (rgb, depth)."""
    # lerp with a 0/1 weight returns either end exactly, and on the CPU it is about 3x faster
    # than a where() broadcasting a one-plane mask over the planes.
    m = mask.to(rgb.dtype)
    return torch.lerp(bg_rgb, rgb, m), torch.lerp(bg_depth, depth, m)


def _fade(t: torch.Tensor) -> torch.Tensor:
    return t * t * t * (t * (t * 6 - 15) + 10)


def _axis_weights(n: int, cells: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-axis interpolation matrices of gradient noise, (n, cells + 1) each.

    ``W[p, i]`` is the fade weight of lattice line ``i`` at pixel ``p``; ``Wg[p, i]`` the same weight
    times the pixel's offset from that line (the factor a gradient along this axis multiplies).
    """
    t = (torch.arange(n) + 0.5) * cells / n
    i0 = t.floor().long().clamp(max=cells - 1)
    f = t - i0
    s = _fade(f)
    rows = torch.arange(n)
    W = torch.zeros(n, cells + 1)
    Wg = torch.zeros(n, cells + 1)
    W[rows, i0], W[rows, i0 + 1] = 1 - s, s
    Wg[rows, i0], Wg[rows, i0 + 1] = (1 - s) * f, s * (f - 1)
    return W, Wg


def gradient_noise(shape: tuple[int, int, int, int], cells: int, generator: torch.Generator) -> torch.Tensor:
    """Gradient (Perlin) noise: random unit gradients on a lattice, quintic-faded; about [-1, 1].

    The value at a pixel is the fade-weighted sum, over its cell's 4 corners, of each corner's
    gradient dotted with the pixel's offset from it. That sum separates into x and y factors, so
    a whole octave is two small batched matrix products instead of per-pixel gathers.

    Args:
        shape: (B, C, S, S) output shape.
        cells: lattice cells across the patch (>= 1).

    Returns:
        (B, C, S, S) noise.
    """
    b, c, h, w = shape
    theta = torch.rand((b, c, cells + 1, cells + 1), generator=generator) * (2 * math.pi)
    gx, gy = torch.cos(theta), torch.sin(theta)  # indexed [.., y, x]
    Wy, Wgy = _axis_weights(h, cells)
    Wx, Wgx = _axis_weights(w, cells)
    return (Wy @ gx @ Wgx.T + Wgy @ gy @ Wx.T) * math.sqrt(2)


def _gemm_dtype(name: str) -> torch.dtype:
    """``noise.gemm_dtype``: float32, bfloat16, or auto (bfloat16 where oneDNN supports it)."""
    if name == "auto":
        return torch.bfloat16 if torch.ops.mkldnn._is_mkldnn_bf16_supported() else torch.float32
    if name not in ("float32", "bfloat16"):
        raise ValueError(f"noise.gemm_dtype must be float32, bfloat16 or auto, got {name!r}")
    return getattr(torch, name)


def _stretch(x: torch.Tensor, generator: torch.Generator, min_span: float) -> torch.Tensor:
    """Maps each (sample, plane) of ``x`` onto a random sub-range [lo, lo + span] of [0, 1]:
    float32, in place when ``x`` is float32."""
    b, c = x.shape[:2]
    span = min_span + (1 - min_span) * torch.rand((b, c, 1, 1), generator=generator)
    lo = torch.rand((b, c, 1, 1), generator=generator) * (1 - span)
    # amin and amax over (2, 3): ten times faster here than aminmax over flattened planes.
    mn, mx = x.amin(dim=(2, 3), keepdim=True).float(), x.amax(dim=(2, 3), keepdim=True).float()
    # One multiply-add over the planes: lo + span (x - mn) / (mx - mn) = x * scale + shift.
    scale = span / (mx - mn + 1e-6)
    shift = lo - mn * scale
    if x.dtype != torch.float32:  # a bfloat16 product: float32 out of the same pass
        return torch.addcmul(shift, x, scale)
    return x.mul_(scale).add_(shift)  # in place: x is a fresh product


class BackgroundNoise(AugmentationBase2D):
    """Base class: fills the background of packed patches (see the module note).

    Subclasses implement :meth:`sample` (parameters for a batch, from ``self.generator``) and
    :meth:`draw` (the colour and depth backgrounds those parameters describe).

    Args:
        seed: seed of the noise's own generator.
    """

    #: Whether :meth:`draw` always returns values in [0, 1]: the filled planes then need no
    #: clamping (a full pass over the batch), the patches' own values being in [0, 1] too.
    draws_in_unit_range = False
    #: Whether :meth:`draw` reads only the parameters and the patches' shape, not their values:
    #: :meth:`fill_batch` then fills the unpacked planes directly, without packing them and
    #: without kornia's dispatch (the same draws and the same result, tested).
    draws_from_params = True

    def __init__(self, seed: int = 0) -> None:
        super().__init__(p=1.0, same_on_batch=False, keepdim=False)
        self.generator = torch.Generator().manual_seed(int(seed))

    def sample(self, batch: int, size: int) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def draw(self, params: dict[str, torch.Tensor], x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        raise NotImplementedError

    def reset(self) -> None:
        """Drops any state carried from call to call (called at each epoch's start, with the
        generator's reseeding, so that an epoch's draws depend on its seed alone)."""

    def generate_parameters(self, batch_shape: tuple[int, ...]) -> dict[str, torch.Tensor]:
        if len(batch_shape) != 4 or batch_shape[1] != 5:
            raise ValueError(f"background noises take packed (B, 5, S, S) patches, got {tuple(batch_shape)}")
        return self.sample(batch_shape[0], batch_shape[-1])

    def apply_transform(
        self, input: torch.Tensor, params: dict[str, torch.Tensor], flags: dict[str, Any], transform: torch.Tensor | None = None
    ) -> torch.Tensor:
        rgb, depth, mask = unpack(input)
        bg_rgb, bg_depth = self.draw(params, input)
        # Written straight into the packed output (no unpack-fill-pack copies); clamping the
        # filled planes clamps just the background, the patches' own values being in [0, 1].
        out = torch.empty_like(input)
        m = mask.to(input.dtype)
        torch.lerp(bg_rgb, rgb, m, out=out[:, :3])
        torch.lerp(bg_depth, depth, m, out=out[:, 3:4])
        if not self.draws_in_unit_range:
            out[:, :4].clamp_(0, 1)
        out[:, 4:] = input[:, 4:]
        return out

    def fill_batch(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Fills unpacked patches, as a call on ``pack(rgb, depth, mask)`` would.

        Args:
            rgb: (B, 3, S, S) float colour in [0, 1].
            depth: (B, 1, S, S) normalised depth.
            mask: (B, 1, S, S) bool object pixels.

        Returns:
            (rgb, depth), new tensors; the parameters drawn are kept in ``self._params`` as a
            kornia call keeps them.
        """
        if not self.draws_from_params:
            out = self(pack(rgb, depth, mask))
            return out[:, :3], out[:, 3:4]
        # Packing the planes and back cost about 3 ms of a 300-triplet batch's ~40.
        b, _, h, w = rgb.shape
        self._params = params = self.forward_parameters((b, 5, h, w))
        bg_rgb, bg_depth = self.draw(params, rgb)  # draw reads rgb's shape only
        rgb_out, depth_out = fill(rgb, depth, mask, bg_rgb, bg_depth)
        if not self.draws_in_unit_range:
            rgb_out.clamp_(0, 1), depth_out.clamp_(0, 1)
        return rgb_out, depth_out


class NoBackground(BackgroundNoise):
    """``noise=none``: leaves the renders' black background (colour 0, depth far)."""

    draws_from_params = False  # draw returns the patches' own planes

    def sample(self, batch: int, size: int) -> dict[str, torch.Tensor]:
        return {}

    def draw(self, params, x):
        return x[:, :3], x[:, 3:4]

    def fill_batch(self, rgb: torch.Tensor, depth: torch.Tensor, mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Leaves the patches as they are (black colour, far depth around the object): returns
        ``rgb`` and ``depth`` themselves."""
        return rgb, depth


class WhiteNoise(BackgroundNoise):
    """``noise=white``: uniform [0, 1] per pixel, per colour plane, and for depth."""

    draws_in_unit_range = True  # torch.rand

    def sample(self, batch: int, size: int) -> dict[str, torch.Tensor]:
        return {"values": torch.rand((batch, 4, size, size), generator=self.generator)}

    def draw(self, params, x):
        v = params["values"]
        return v[:, :3], v[:, 3:]


class FractalNoise(BackgroundNoise):
    """``noise=fractal``: octaves of gradient noise, each twice the frequency of the last.

    Each sample's colour planes and depth are then stretched to a random offset and contrast,
    so that nearly flat colours, gentle gradients and busy textures all occur.

    Args:
        base_cells: lattice cells of the first octave.
        octaves: number of octaves.
        gain: amplitude factor from one octave to the next.
        min_span: smallest value range of a plane after stretching.
        bank: 0 (the default, as in the paper) draws every background's octaves afresh (about
            a quarter of a batch's time); ``n`` keeps ``n`` batches' worth of octave fields and redraws a ``refresh``
            share of a batch each call. Each background is then a random field of the bank in
            one of its 8 flips/transposes and 24 channel orders, with its own contrast
            stretch, so no two backgrounds repeat, and no field lives longer than a few
            steps (bank / refresh calls on average). Emptied at each epoch's start. Faster,
            but it changes training (on the toy set the static margin then reached 0.98
            validation classification in 11 epochs, and not within 15 with fresh fields).
        refresh: share of a batch's fields redrawn per call when ``bank > 0``.
        gemm_dtype: ``float32``, ``bfloat16``, or ``auto`` (bfloat16 where oneDNN runs it natively,
            as on these AVX-512 CPUs: the octaves' GEMMs then take ~3 ms instead of ~6 of a
            300-triplet batch). bfloat16 moved background values by 0.0004 of their [0, 1] range
            on average and 0.0056 at most (1.4 8-bit levels; 300 x 4 planes of 64 px), noise
            on noise.
    """

    draws_in_unit_range = True  # each plane stretched onto a sub-range of [0, 1] (up to rounding)

    def __init__(
        self, base_cells: int = 2, octaves: int = 4, gain: float = 0.5, min_span: float = 0.05, seed: int = 0,
        bank: int = 0, refresh: float = 0.25, gemm_dtype: str = "float32",
    ) -> None:
        super().__init__(seed)
        if base_cells < 1:
            raise ValueError(f"noise.base_cells must be >= 1, got {base_cells}")
        if octaves < 1:
            raise ValueError(f"noise.octaves must be >= 1, got {octaves}")
        if not 0 < gain <= 1:
            raise ValueError(f"noise.gain must be in (0, 1], got {gain}")
        if not 0 < min_span <= 1:
            raise ValueError(f"noise.min_span must be in (0, 1], got {min_span}")
        if bank < 0 or not 0 < refresh <= 1:
            raise ValueError(f"noise.bank must be >= 0 and noise.refresh in (0, 1], got {bank}, {refresh}")
        self.base_cells, self.octaves, self.gain, self.min_span = base_cells, octaves, gain, min_span
        self.bank, self.refresh = bank, refresh
        self.gemm_dtype = _gemm_dtype(gemm_dtype)
        self._cached: dict[int, tuple] = {}
        self._fields: torch.Tensor | None = None

    def reset(self) -> None:
        self._fields = None

    def _weights(self, size: int) -> tuple[list[int], list[tuple[torch.Tensor, torch.Tensor]], torch.Tensor]:
        """Lattice sizes and the octaves' interpolation weights for ``size``-pixel patches, built once.

        Returns (cells per octave, per octave the y-side weights (W^T * gain, Wg^T * gain), each
        (c + 1, S), and the x-side weights [Wg | W]^T * sqrt(2), (2N, S), N = sum of (c + 1)),
        in ``gemm_dtype``.
        """
        if size not in self._cached:
            cells = [min(self.base_cells * 2**o, size) for o in range(self.octaves)]
            Ws, Wgs = zip(*(_axis_weights(size, c) for c in cells))
            left = [((W * self.gain**o).T.contiguous(), (Wg * self.gain**o).T.contiguous())
                    for o, (W, Wg) in enumerate(zip(Ws, Wgs))]
            right = torch.cat([torch.cat(Wgs, dim=1), torch.cat(Ws, dim=1)], dim=1).T * math.sqrt(2)
            dt = self.gemm_dtype
            self._cached[size] = (cells, [(a.to(dt), b.to(dt)) for a, b in left], right.to(dt).contiguous())
        return self._cached[size]

    def sample(self, batch: int, size: int) -> dict[str, torch.Tensor]:
        if not self.bank:
            return {"values": _stretch(self._octave_sum(batch, size), self.generator, self.min_span)}
        g, n = self.generator, self.bank * batch
        if self._fields is None or self._fields.shape[0] != n or self._fields.shape[-1] != size:
            self._fields = self._octave_sum(n, size)
        else:
            k = max(1, round(self.refresh * batch))
            self._fields[torch.randperm(n, generator=g)[:k]] = self._octave_sum(k, size)
        # A field, a channel order and one of the 8 flips/transposes per background: gathered
        # plane by plane, one group of backgrounds per flip (each plane is copied once).
        pick = torch.randint(n, (batch, 1), generator=g) * 4 + torch.argsort(torch.rand((batch, 4), generator=g), dim=1)
        code = torch.randint(8, (batch,), generator=g)  # bit 0: flip x, bit 1: flip y, bit 2: transpose
        planes = self._fields.view(n * 4, size, size)
        v = torch.empty((batch, 4, size, size), dtype=self._fields.dtype)
        for c in range(8):
            rows = (code == c).nonzero().squeeze(1)
            if len(rows) == 0:
                continue
            w = torch.index_select(planes, 0, pick[rows].flatten()).view(len(rows), 4, size, size)
            w = w.flip(-1) if c & 1 else w
            w = w.flip(-2) if c & 2 else w
            v.index_copy_(0, rows, w.transpose(-1, -2) if c & 4 else w)
        return {"values": _stretch(v, g, self.min_span)}

    def _octave_sum(self, batch: int, size: int) -> torch.Tensor:
        """(batch, 4, S, S) sums of the octaves' gradient noise, before the contrast stretch.

        Per plane and octave the noise is W_y g_x Wg_x^T + Wg_y g_y W_x^T (see
        :func:`gradient_noise`). The y-side products of all planes and octaves fill one buffer
        T (2N, 4B, S) = [W_y g_x | Wg_y g_y]^T (one GEMM per octave and term, the batch folded
        into its rows, no block-diagonal zeros); one GEMM with the x-side weights then gives
        every plane: T^T (4B S, 2N) [Wg_x | W_x]^T (2N, S), written in (B, 4, S, S) order.
        """
        cells, left, right = self._weights(size)
        n, dt = sum(c + 1 for c in cells), self.gemm_dtype
        t_buf = torch.empty((2 * n, batch * 4, size), dtype=dt)  # [x lattice line, plane, y pixel]
        at = 0
        for c, (w_t, wg_t) in zip(cells, left):
            # Drawn [plane, y line, x line], as gradient_noise draws them, then laid out
            # [x line, plane, y line] so that each GEMM's output rows are contiguous in T.
            theta = torch.rand((batch, 4, c + 1, c + 1), generator=self.generator).mul_(2 * math.pi)
            theta = theta.permute(3, 0, 1, 2)
            torch.mm(torch.cos(theta).reshape(-1, c + 1).to(dt), w_t, out=t_buf[at: at + c + 1].view(-1, size))
            torch.mm(torch.sin(theta).reshape(-1, c + 1).to(dt), wg_t, out=t_buf[n + at: n + at + c + 1].view(-1, size))
            at += c + 1
        # T^T is a transposed view, which the GEMM reads as such (no copy).
        return torch.mm(t_buf.view(2 * n, -1).T, right).view(batch, 4, size, size)  # in gemm_dtype

    def draw(self, params, x):
        v = params["values"]
        return v[:, :3], v[:, 3:]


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


class SmoothColour(BackgroundNoise):
    """``noise=smooth``: a random colour with gentle variation and a tilted depth plane.

    Used for the rendered val/test sets: a background family the training fills never use.
    """

    def sample(self, batch: int, size: int) -> dict[str, torch.Tensor]:
        g = self.generator
        cells = int(torch.randint(2, 6, (1,), generator=g))
        return {
            "base": torch.rand((batch, 3, 1, 1), generator=g),
            "variation": gradient_noise((batch, 3, size, size), cells, g),
            "plane": torch.rand((batch, 3), generator=g),
        }

    def draw(self, params, x):
        size = x.shape[-1]
        rgb = params["base"] + 0.175 * params["variation"]
        c = torch.linspace(-0.5, 0.5, size)
        ys, xs = torch.meshgrid(c, c, indexing="ij")
        a, bx, by = params["plane"].unbind(-1)
        depth = (0.55 + 0.45 * a)[:, None, None] + ((bx - 0.5) * 0.6)[:, None, None] * xs + ((by - 0.5) * 0.6)[:, None, None] * ys
        return rgb, depth[:, None]


#: ``noise.kind`` names.
KINDS = {"none": NoBackground, "white": WhiteNoise, "fractal": FractalNoise, "shapes": Shapes, "smooth": SmoothColour}


def make_background(kind: str, **kwargs: Any) -> BackgroundNoise:
    """Background noise by name (``noise.kind``); ``real`` lives in :mod:`tripose.augment.real`."""
    if kind == "real":
        from tripose.augment.real import RealBackgrounds

        return RealBackgrounds(**kwargs)
    if kind not in KINDS:
        raise ValueError(f"noise.kind: unknown background {kind!r}; choose from {sorted([*KINDS, 'real'])}")
    return KINDS[kind](**kwargs)
