"""Typed containers passed between the network's stages (no dict-of-everything; STYLE.md §3.6).

Glossary of the shape letters: `cowin.conventions`.
"""

from dataclasses import dataclass, field

import torch
from jaxtyping import Bool, Float, Int
from torch import Tensor


@dataclass(frozen=True)
class PointBatch:
    """Points of a batch, packed: ``points (N, 4)`` x, y, z, intensity; ``batch_index (N,)``."""

    points: Float[Tensor, "N 4"]
    batch_index: Int[Tensor, " N"]
    batch_size: int

    @classmethod
    def from_list(cls, clouds: list[Float[Tensor, "_ 4"]]) -> "PointBatch":
        """Pack per-sample clouds; an empty sample (no point at all) is allowed."""
        device = clouds[0].device if clouds else torch.device("cpu")
        points = torch.cat(clouds) if clouds else torch.zeros((0, 4), device=device)
        index = (
            torch.cat(
                [
                    torch.full((len(c),), b, dtype=torch.int64, device=device)
                    for b, c in enumerate(clouds)
                ]
            )
            if clouds
            else torch.zeros((0,), dtype=torch.int64, device=device)
        )
        return cls(points=points.float(), batch_index=index, batch_size=len(clouds))

    def to(self, device: torch.device | str) -> "PointBatch":
        return PointBatch(self.points.to(device), self.batch_index.to(device), self.batch_size)


@dataclass(frozen=True)
class EncoderOutput:
    """What an encoder hands to the backbone: the BEV map and (AFN only) the GGIT tokens (§3.1)."""

    bev: Float[Tensor, "B C Y X"]
    ggit: Float[Tensor, "B T C2"] | None


@dataclass(frozen=True)
class FeatureSpec:
    """One backbone output level's contract: channels and stride w.r.t. the BEV map."""

    channels: int
    stride: int


@dataclass(frozen=True)
class Predictions:
    """Decoder outputs after one layer; the last layer's carries the others in ``aux`` (§3.3).

    ``class_logits``: ``(B, Q, K+1)`` with index K = no object; ``mask_logits``: ``(B, Q, Y, X)`` at
    the BEV map's resolution (pre-sigmoid).
    """

    class_logits: Float[Tensor, "B Q K1"]
    mask_logits: Float[Tensor, "B Q Y X"]
    aux: list["Predictions"] = field(default_factory=list)


@dataclass(frozen=True)
class Targets:
    """Ground truth of one sample: ``labels (M,)`` class indices and ``masks (M, Y, X)``."""

    labels: Int[Tensor, " M"]
    masks: Bool[Tensor, "M Y X"]

    def to(self, device: torch.device | str) -> "Targets":
        return Targets(self.labels.to(device), self.masks.to(device))
