"""Procedural background noises: white noise, fractal (multi-octave gradient) noise, and the
smooth colour used behind the rendered val/test sets. Each fills packed patches
(:mod:`tripose.augment.packed`) from its own seeded parameters, so a batch replays exactly."""
from __future__ import annotations

import math
import warnings

import torch

from tripose.augment.packed import BackgroundNoise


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


_F2, _G2 = (math.sqrt(3) - 1) / 2, (3 - math.sqrt(3)) / 6  # 2-D simplex skew and unskew factors
#: Simplex lattice cells per Perlin cell at the same feature size. A simplex corner reaches only
#: sqrt(0.5) lattice units (Perlin's, 1) on a lattice whose triangles are smaller than its
#: squares, so at equal cells it is busier; at 0.55x the cells the two fractal noises' radially
#: averaged power spectra agree within a total-variation distance of 0.011 and their mean
#: neighbour differences within 2% (bench/noise_basis.py; 0.5x: 0.007 and 11%).
SIMPLEX_CELLS = 0.55


def _simplex_weights(n: int, cells: float) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Sparse (n*n, L*L) maps from lattice gradients (cos, sin parts) to 2-D simplex noise.

    Each pixel, at (x, y) in lattice units, lies in one triangle of the skewed lattice; each of
    its 3 corners k contributes max(0, 0.5 - |d_k|^2)^4 (g_k . d_k), with d_k the pixel's offset
    from the corner and g_k = (cos theta_k, sin theta_k) the corner's gradient (Perlin 2001,
    Gustavson 2005). Those weights depend on the pixel and the lattice alone, so an octave is
    two sparse products with the gradients' cosines and sines. L is the lattice side.
    """
    t = (torch.arange(n, dtype=torch.float64) + 0.5) * cells / n
    y, x = torch.meshgrid(t, t, indexing="ij")
    x, y = x.reshape(-1), y.reshape(-1)
    skew = (x + y) * _F2
    i, j = torch.floor(x + skew), torch.floor(y + skew)
    unskew = (i + j) * _G2
    x0, y0 = x - (i - unskew), y - (j - unskew)
    upper = (x0 > y0).double()  # the lower or upper triangle of the cell
    corners = [(0.0, 0.0), (upper, 1 - upper), (1.0, 1.0)]
    side = int(cells + math.ceil(2 * cells * _F2)) + 2
    rows, cols, wx, wy = [], [], [], []
    pix = torch.arange(n * n)
    for k, (di, dj) in enumerate(corners):
        dx = x0 - di + k * _G2
        dy = y0 - dj + k * _G2
        w = (0.5 - dx * dx - dy * dy).clamp(min=0) ** 4 * 70.0  # 70: about [-1, 1] overall
        rows.append(pix)
        cols.append(((i + di) * side + (j + dj)).long())
        wx.append(w * dx)
        wy.append(w * dy)
    idx = torch.stack([torch.cat(rows), torch.cat(cols)])
    shape = (n * n, side * side)
    with warnings.catch_warnings():  # "sparse CSR support is in beta": used here as plain products
        warnings.simplefilter("ignore", UserWarning)
        ax = torch.sparse_coo_tensor(idx, torch.cat(wx).float(), shape).coalesce().to_sparse_csr()
        ay = torch.sparse_coo_tensor(idx, torch.cat(wy).float(), shape).coalesce().to_sparse_csr()
    return ax, ay, side


def simplex_noise(shape: tuple[int, int, int, int], cells: float, generator: torch.Generator,
                  weights: tuple[torch.Tensor, torch.Tensor, int] | None = None) -> torch.Tensor:
    """2-D simplex noise (the paper's "fractal noise" basis): random unit gradients on a skewed
    triangular lattice; about [-1, 1].

    Args:
        shape: (B, C, S, S) output shape.
        cells: lattice cells across the patch (> 0; fractional allowed).
        weights: :func:`_simplex_weights` ``(S, cells)``, when already built.

    Returns:
        (B, C, S, S) float32 noise.
    """
    b, c, h, w = shape
    if h != w:
        raise ValueError(f"simplex noise fills square patches, got {h}x{w}")
    ax, ay, side = weights if weights is not None else _simplex_weights(h, cells)
    theta = torch.rand((side * side, b * c), generator=generator) * (2 * math.pi)
    out = torch.sparse.mm(ax, torch.cos(theta)) + torch.sparse.mm(ay, torch.sin(theta))  # (S*S, B*C)
    return out.T.reshape(b, c, h, w)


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
        basis: ``perlin`` (gradient noise on a square lattice, the default: separable, so fast) or
            ``simplex`` (gradient noise on a triangular lattice, the basis the paper names; the
            same octaves and stretch, several times slower: docs/design-decisions.md compares
            the two).
        gemm_dtype: ``float32``, ``bfloat16``, or ``auto`` (bfloat16 where oneDNN runs it natively,
            as on these AVX-512 CPUs: the octaves' GEMMs then take ~3 ms instead of ~6 of a
            300-triplet batch). bfloat16 moved background values by 0.0004 of their [0, 1] range
            on average and 0.0056 at most (1.4 8-bit levels; 300 x 4 planes of 64 px), noise
            on noise.
    """

    draws_in_unit_range = True  # each plane stretched onto a sub-range of [0, 1] (up to rounding)

    def __init__(
        self, base_cells: int = 2, octaves: int = 4, gain: float = 0.5, min_span: float = 0.05, seed: int = 0,
        bank: int = 0, refresh: float = 0.25, gemm_dtype: str = "float32", basis: str = "perlin",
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
        if basis not in ("perlin", "simplex"):
            raise ValueError(f"noise.basis must be perlin or simplex, got {basis!r}")
        self.basis = basis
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
        if self.basis == "simplex":
            return self._simplex_sum(batch, size)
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

    def _simplex_sum(self, batch: int, size: int) -> torch.Tensor:
        """(batch, 4, S, S) float32 sums of the octaves' simplex noise, before the stretch."""
        key = ("simplex", size)
        if key not in self._cached:
            self._cached[key] = [(c, _simplex_weights(size, c)) for c in
                                 (SIMPLEX_CELLS * min(self.base_cells * 2**o, size) for o in range(self.octaves))]
        out = torch.zeros((batch, 4, size, size))
        for o, (c, w) in enumerate(self._cached[key]):
            out.add_(simplex_noise((batch, 4, size, size), c, self.generator, w), alpha=self.gain**o)
        return out

    def draw(self, params, x):
        v = params["values"]
        return v[:, :3], v[:, 3:]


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
