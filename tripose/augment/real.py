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
        centre = torch.zeros(batch, 2)
        surface = torch.zeros(batch)
        for i in range(batch):
            valid = self._valid[int(img[i])]
            flat = int(valid[min(int(pick[i] * len(valid)), len(valid) - 1)])
            h, w = self.depth[int(img[i])].shape
            centre[i] = torch.tensor([flat % w, flat // w], dtype=torch.float32)
            surface[i] = float(self.depth[int(img[i])].flat[flat])
        gap = torch.rand(batch, generator=g) * self.max_gap
        return {
            "image": img, "centre": centre, "z_obj": (surface - self.cube / 2 - gap).clamp(min=self.cube),
            "flip": torch.rand(batch, generator=g) < 0.5,
        }

    def draw(self, params, x):
        b, size = x.shape[0], x.shape[-1]
        rgb_out = np.zeros((b, 3, size, size), np.float32)
        depth_out = np.ones((b, 1, size, size), np.float32)
        for i in range(b):
            k = int(params["image"][i])
            u, v = params["centre"][i].tolist()
            z_obj = float(params["z_obj"][i])
            scale = self.fx * self.cube / z_obj / size  # source pixels per patch pixel
            sx = -scale if bool(params["flip"][i]) else scale
            c = (size - 1) / 2
            M = np.array([[sx, 0, u - sx * c], [0, scale, v - scale * c]], np.float32)  # patch -> source
            flags = cv2.WARP_INVERSE_MAP
            rgb = cv2.warpAffine(self.rgb[k], M, (size, size), flags=flags | cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            z = cv2.warpAffine(self.depth[k], M, (size, size), flags=flags | cv2.INTER_NEAREST, borderMode=cv2.BORDER_REFLECT)
            d = (z - (z_obj - self.cube / 2)) / self.cube
            rgb_out[i] = rgb.transpose(2, 0, 1)
            depth_out[i, 0] = np.where(z > 0, np.clip(d, 0, 1), 1.0)
        return torch.from_numpy(rgb_out), torch.from_numpy(depth_out)
