"""The paper's split of the real crops between S_train and S_test (``data.protocol=paper``)."""
from __future__ import annotations

import numpy as np
import torch

from tripose.data.triplets import nearest_templates
from tripose.geometry.quaternion import quaternion_angle


def split_real(
    obj: torch.Tensor, q: torch.Tensor, db_obj: torch.Tensor, db_q: torch.Tensor, fraction: float, seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor]:
    """The paper's split of real samples: per object, the ``fraction`` nearest in pose to a
    template join S_train, the rest is S_test.

    Ties (equal distances) are broken by a seeded random order.

    Args:
        obj: (N,) object indices; q: (N, 4) poses of the real samples.
        db_obj: (M,) and db_q: (M, 4) the templates.
        fraction: in [0, 1] (``data.real_train_fraction``, checked by
            :func:`tripose.run.config.validate`); 0 makes every real sample a test sample.

    Returns:
        (train indices, test indices), both sorted.
    """
    near = nearest_templates(obj, q, db_obj, db_q, k=1)[:, 0]
    dist = quaternion_angle(q, db_q[near]).double()
    jitter = torch.rand(len(obj), generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    train = []
    for o in obj.unique().tolist():
        idx = (obj == o).nonzero().squeeze(1)
        # Sort by distance to the nearest template; equal distances by the seeded random key.
        order = np.lexsort((jitter[idx].numpy(), dist[idx].numpy()))
        train.append(idx[torch.from_numpy(order[: int(round(fraction * len(idx)))])])
    tr = torch.cat(train).sort().values if train else torch.empty(0, dtype=torch.long)
    keep = torch.ones(len(obj), dtype=torch.bool)
    keep[tr] = False
    return tr, keep.nonzero().squeeze(1)


def split_real_by_frames(roles: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """``data.real_split=frames``: the crops of the frames whose role is ``train``
    (:func:`tripose.data.tune_split.crop_roles` with ``real_split=frames``) join S_train, the
    others are S_test, so no test crop shares its frame with a training crop.

    Args:
        roles: (N,) each real crop's role (``tune``, ``report`` or ``train``).

    Returns:
        (train indices, test indices), both sorted.
    """
    train = torch.from_numpy(np.asarray(roles) == "train")
    return train.nonzero().squeeze(1), (~train).nonzero().squeeze(1)
