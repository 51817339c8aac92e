"""``noise=real``: random metric crops of real RGB-D scenes behind the object.

Crops are metric: a crop centred at a background pixel of depth ``z`` puts the object's cube
just in front of that surface, at distance ``z_obj``, and covers the cube's ``fx * cube / z_obj``
pixels, resized to the patch; depth is normalised in that cube (far or missing = 1). The images
come as arrays (:class:`~tripose.augment.background_folder.BackgroundImages`); reading a folder
is :mod:`tripose.augment.background_folder`'s job.
"""
from __future__ import annotations

from collections.abc import Mapping

import cv2
import numpy as np
import torch

from tripose.augment.background_folder import BackgroundImages, load_backgrounds
from tripose.augment.packed import BackgroundNoise


class RealBackgrounds(BackgroundNoise):
    """Crops of real RGB-D backgrounds (see the module note).

    Args:
        images: the backgrounds (:meth:`from_folder` reads them from a folder).
        fx: focal length of the background images, pixels (Kinect-like ~525).
        cube: the patch cube side, metres.
        max_gap: the object's cube sits up to this far (metres) in front of the surface.
        seed: generator seed.
    """

    def __init__(
        self, images: BackgroundImages, fx: float = 525.0, cube: float = 0.4, max_gap: float = 0.2, seed: int = 0,
    ) -> None:
        super().__init__(seed)
        if not images.rgb:
            raise ValueError("noise=real needs at least one background image")
        self.cube, self.fx, self.max_gap = float(cube), float(fx), float(max_gap)
        self.rgb, self.depth, self.names = images.rgb, images.depth, images.names
        # Valid-depth pixels per image, to centre crops on real surfaces.
        self._valid = [np.flatnonzero(z > 0) for z in self.depth]
        self._counts = np.array([len(v) for v in self._valid])
        self._widths = np.array([z.shape[1] for z in self.depth])

    @classmethod
    def from_folder(
        cls, root: str, depth: Mapping[str, float | str] | None = None, default_scale: float | None = 0.001,
        fx: float = 525.0, cube: float = 0.4, max_gap: float = 0.2, seed: int = 0,
    ) -> RealBackgrounds:
        """The backgrounds of a folder (:func:`tripose.augment.background_folder.load_backgrounds`):
        what ``noise=real`` builds."""
        return cls(load_backgrounds(root, depth, default_scale), fx=fx, cube=cube, max_gap=max_gap, seed=seed)

    def __len__(self) -> int:
        return len(self.rgb)

    def sample(self, batch: int, size: int) -> dict[str, torch.Tensor]:
        g = self.generator
        img = torch.randint(len(self.rgb), (batch,), generator=g)
        pick = torch.rand(batch, generator=g)
        # The per-crop work in NumPy, not torch scalars (a few ms a batch of Python overhead);
        # the pick times the count is rounded to float32, as the tensor product was.
        k = img.numpy()
        counts = self._counts[k]
        at = np.minimum((pick.numpy() * counts.astype(np.float32)).astype(np.int64), counts - 1)
        flat = np.array([self._valid[i][j] for i, j in zip(k, at)], np.int64)
        width = self._widths[k]
        centre = torch.from_numpy(np.stack([flat % width, flat // width], 1).astype(np.float32))
        surface = torch.from_numpy(np.array([self.depth[i].flat[j] for i, j in zip(k, flat)], np.float32))
        gap = torch.rand(batch, generator=g) * self.max_gap
        return {
            "image": img, "centre": centre, "z_obj": (surface - self.cube / 2 - gap).clamp(min=self.cube),
            "flip": torch.rand(batch, generator=g) < 0.5,
        }

    def draw(self, params, x):
        b, size = x.shape[0], x.shape[-1]
        rgb_out = np.empty((b, size, size, 3), np.float32)  # the images' float32 colour, pixel-interleaved
        z = np.empty((b, size, size), np.float32)
        # Patch -> source maps for all crops at once, in float64 as the per-crop arithmetic was.
        z_obj = params["z_obj"].numpy().astype(np.float64)
        u, v = params["centre"].numpy().astype(np.float64).T
        scale = self.fx * self.cube / z_obj / size  # source pixels per patch pixel
        sx = np.where(params["flip"].numpy(), -scale, scale)
        c = (size - 1) / 2
        maps = np.zeros((b, 2, 3), np.float32)
        maps[:, 0, 0], maps[:, 0, 2], maps[:, 1, 1], maps[:, 1, 2] = sx, u - sx * c, scale, v - scale * c
        flags = cv2.WARP_INVERSE_MAP
        for i, k in enumerate(params["image"].tolist()):
            cv2.warpAffine(self.rgb[k], maps[i], (size, size), dst=rgb_out[i], flags=flags | cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REFLECT)
            cv2.warpAffine(self.depth[k], maps[i], (size, size), dst=z[i], flags=flags | cv2.INTER_NEAREST,
                           borderMode=cv2.BORDER_REFLECT)
        near = (z_obj - self.cube / 2).astype(np.float32)[:, None, None]  # the cube's front, float32 as before
        d = (z - near) / np.float32(self.cube)
        depth = np.where(z > 0, np.clip(d, 0, 1), np.float32(1.0))
        # Planar, as the fill and the colour jitter after it expect (their results then match
        # bit for bit; a channels-last view changed the last digit of their arithmetic).
        return torch.from_numpy(rgb_out).permute(0, 3, 1, 2).contiguous(), torch.from_numpy(depth).unsqueeze(1)
