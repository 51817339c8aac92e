"""What matching answers per query (:class:`Matches`): shared by the descriptor's matching
(:mod:`tripose.retrieval.match`) and the gradient verification (:mod:`tripose.retrieval.verify`)."""
from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class Matches:
    """Per query: the answer and its k alternatives.

    Attributes:
        obj: (Q,) predicted object index (the top-1's).
        q: (Q, 4) predicted rotation (w, x, y, z): the top-1's, or the refined average.
        distance: (Q,) squared descriptor distance to the top-1 (lower = more confident).
        neighbours: (Q, k) template indices, nearest first.
        distances: (Q, k) their squared distances.
        best: (Q,) the template the answer comes from: the nearest, or with a vote the nearest
            of the voted object (its pose, and its box for the Predictor's translation).
        roll: (Q,) radians: the answer is ``best``'s pose rolled in-plane by this much (the
            verification's rolls, :mod:`tripose.retrieval.verify`); None: not rolled.
    """

    obj: torch.Tensor
    q: torch.Tensor
    distance: torch.Tensor
    neighbours: torch.Tensor
    distances: torch.Tensor
    best: torch.Tensor | None = None
    roll: torch.Tensor | None = None

    def __post_init__(self) -> None:
        if self.best is None:  # the answer's template: the nearest, unless a vote chose another object
            object.__setattr__(self, "best", self.neighbours[:, 0].clamp(min=0))
