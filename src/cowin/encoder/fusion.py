# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Geometric Axis Fusion (GAF) of the three plane features at every voxel (§3.1).

``GAF(F^XZ, F^YZ, F^XY) = S(sum_i w_i F^i) * C`` with

* ``w_i = softmax_i(-Var(F^i) + log alpha_i)``: the paper's ``e^{-Var} alpha_i / sum_j ...`` in its
  stable form; alpha_i > 0 learnable (stored as log alpha_i, initialised to alpha_i = 1). Var is
  taken per cell (over the channels of each voxel: the weights vary in space) or per map (over all
  voxels and channels of a sample: one weight per plane and sample), a config choice (paper-notes);
* ``S``: LayerNorm over channels (the paper's "statistical fusion function", read as a norm);
* ``C = (1 + mean_{i<j} cos(F^i, F^j)) / 2`` per voxel: the mean pairwise cosine similarity lies in
  [-1, 1] and would flip the features' sign when negative, so it is mapped to [0, 1] (paper-notes).
"""

from typing import Literal

import torch
import torch.nn.functional as F
from jaxtyping import Float, Int
from torch import Tensor, nn

VarianceScope = Literal["per_cell", "per_map"]


def plane_variance(
    planes: Float[Tensor, "3 V C"], batch_index: Int[Tensor, " V"], batch_size: int,
    scope: VarianceScope,
) -> Float[Tensor, "3 V"]:  # fmt: skip
    """Var(F^i) at every voxel: over its channels, or over its sample's whole plane."""
    planes = planes.float()
    if scope == "per_cell":
        # by hand: Tensor.var over a short last axis is several times slower on CPU
        return (planes - planes.mean(2, keepdim=True)).square().mean(2)
    C = planes.shape[2]
    per_voxel = torch.stack([planes.sum(2), planes.square().sum(2)], dim=-1)  # (3, V, 2)
    sums = planes.new_zeros(3, batch_size, 2).index_add_(1, batch_index, per_voxel)
    counts = torch.bincount(batch_index, minlength=batch_size).clamp_min(1) * C  # (B,)
    mean, mean_square = (sums / counts.view(1, -1, 1)).unbind(-1)  # (3, B) each
    return (mean_square - mean.square()).clamp_min(0.0)[:, batch_index]


def gaf_weights(
    variance: Float[Tensor, "3 V"], log_importance: Float[Tensor, " 3"]
) -> Float[Tensor, "3 V"]:
    """``w_i = e^{-Var_i} alpha_i / sum_j e^{-Var_j} alpha_j``, as a softmax over the planes."""
    return torch.softmax(-variance + log_importance.float().unsqueeze(1), dim=0)


def consistency_factor(planes: Float[Tensor, "3 V C"]) -> Float[Tensor, " V"]:
    """``(1 + C) / 2`` with C the mean of the three pairwise cosine similarities (§3.1)."""
    unit = F.normalize(planes.float(), dim=2, eps=1e-6)
    pairs = ((0, 1), (0, 2), (1, 2))
    similarity = torch.stack([(unit[i] * unit[j]).sum(1) for i, j in pairs]).mean(0)
    return 0.5 * (1.0 + similarity)


class GeometricAxisFusion(nn.Module):
    """Fuse the XZ, YZ and XY features of each voxel into one ``(V, C)`` feature (§3.1)."""

    def __init__(self, channels: int, variance_scope: VarianceScope) -> None:
        super().__init__()
        self.log_importance = nn.Parameter(torch.zeros(3))
        self.norm = nn.LayerNorm(channels)
        self.variance_scope: VarianceScope = variance_scope

    def forward(
        self, planes: list[Float[Tensor, "V C"]], batch_index: Int[Tensor, " V"], batch_size: int
    ) -> Float[Tensor, "V C"]:
        stacked = torch.stack(planes)  # 3 x (V, C) -> (3, V, C), order XZ, YZ, XY
        variance = plane_variance(stacked, batch_index, batch_size, self.variance_scope)
        weights = gaf_weights(variance, self.log_importance)
        fused = self.norm((weights.unsqueeze(2) * stacked).sum(0))  # (V, C)
        return fused * consistency_factor(stacked).unsqueeze(1)
