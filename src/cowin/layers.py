# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Shared nn primitives: the two attention kernels behind one signature, and an MLP.

Both kernels take ``q (B, H, N, D)`` and ``k, v (B, H, S, D)`` (S = N for self-attention; S = T
GGIT tokens for cross-attention) and an optional key mask ``(B, S)`` (True = a real token), and
return ``(B, H, N, D)``. ``B`` is whatever leads: samples, or windows (``BG``) inside the backbone.
Neither modifies its inputs in place. Paper: §3.2 "Linear Attention for Efficient Processing".
"""

import torch
import torch.nn.functional as F
from jaxtyping import Bool, Float
from torch import Tensor, nn

# Guards the linear-attention normaliser against 0 / 0 when every key is masked out.
_EPS = 1e-6


def elu_feature_map(x: Float[Tensor, "..."]) -> Float[Tensor, "..."]:
    """phi(x) = ELU(x) + 1 > 0, the paper's kernel feature map (§3.2; Katharopoulos et al. 2020)."""
    return F.elu(x).add_(1.0)  # in place on ELU's fresh output: one pass fewer


def linear_attention(
    q: Float[Tensor, "B H N D"],
    k: Float[Tensor, "B H _S D"],
    v: Float[Tensor, "B H _S D"],
    mask: Bool[Tensor, "B _S"] | None = None,
) -> Float[Tensor, "B H N D"]:
    """Normalised ELU+1 linear attention: ``phi(Q)(phi(K)^T V) / (phi(Q) . sum_j phi(K_j))``.

    The paper (§3.2) writes the numerator only. Without the normaliser each output is a sum, not
    a weighted mean, over the keys, so its scale grows with the number of keys (window size,
    padding); dividing by ``phi(Q) . sum_j phi(K_j)`` makes the weights ``phi(q_i).phi(k_j)``
    sum to one, the form that trains (Katharopoulos et al. 2020). Cost O((N + S) D^2), not O(N S D).

    A masked key (padding) is removed by zeroing its ``phi(K_j)``: it then adds nothing to
    ``phi(K)^T V`` nor to the normaliser, exactly as if it were absent.
    """
    phi_q, phi_k = elu_feature_map(q), elu_feature_map(k)  # fresh tensors: q, k stay untouched
    if mask is not None:
        phi_k = phi_k.mul_(mask[:, None, :, None])  # (B, S) -> (B, 1, S, 1)
    kv = torch.einsum("bhsd,bhse->bhde", phi_k, v)  # sum_j phi(k_j) v_j^T: (B, H, D, D)
    k_sum = phi_k.sum(dim=2, keepdim=True).transpose(2, 3)  # sum_j phi(k_j): (B, H, D, 1)
    # numerator and normaliser in one product: phi(Q) [kv | k_sum] -> (B, H, N, D + 1)
    both = torch.einsum("bhnd,bhde->bhne", phi_q, torch.cat([kv, k_sum], dim=3))
    return both[..., :-1] / (both[..., -1:] + _EPS)


def softmax_attention(
    q: Float[Tensor, "B H N D"],
    k: Float[Tensor, "B H _S D"],
    v: Float[Tensor, "B H _S D"],
    mask: Bool[Tensor, "B _S"] | None = None,
) -> Float[Tensor, "B H N D"]:
    """Scaled dot-product attention ``softmax(Q K^T / sqrt(D)) V`` (§3.2), masked keys excluded."""
    attn_mask = None if mask is None else mask[:, None, None, :]  # (B, S) -> (B, 1, 1, S)
    return F.scaled_dot_product_attention(q, k, v, attn_mask=attn_mask)


ATTENTION_KERNELS = {"linear": linear_attention, "softmax": softmax_attention}


def attention_flops(kernel: str, *, queries: int, keys: int, dim: int, heads: int) -> int:
    """Multiply-add FLOPs (2 per MAC) of one attention call, projections excluded.

    ``dim`` is the total width ``H * D``. Softmax: ``Q K^T`` and ``A V`` (2 N S C each, 4 N S C).
    Linear: ``phi(K)^T V`` (2 S C D) and ``phi(Q) (.)`` (2 N C D) plus the normaliser
    (``phi(Q) . sum_j phi(K_j)``: 2 N C, and the key sum: S C); what `FlopCounterMode` counts for
    `linear_attention`, except the key sum, which is no matrix product.
    """
    head_dim = dim // heads
    if kernel == "softmax":
        return 4 * queries * keys * dim
    if kernel == "linear":
        return 2 * (queries + keys) * dim * head_dim + 2 * queries * dim + keys * dim
    raise ValueError(f"unknown attention kernel {kernel!r}")


class Mlp(nn.Module):
    """Two-layer perceptron ``Linear -> GELU -> Linear`` (the blocks' FFN, §3.2)."""

    def __init__(self, dim: int, hidden: int, out_dim: int | None = None) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.fc2 = nn.Linear(hidden, out_dim or dim)

    def forward(self, x: Float[Tensor, "*batch C"]) -> Float[Tensor, "*batch _C"]:
        return self.fc2(F.gelu(self.fc1(x)))


def head_split(x: Float[Tensor, "B N C"], heads: int) -> Float[Tensor, "B H N D"]:
    """``(B, N, H*D) -> (B, H, N, D)``."""
    B, N, C = x.shape
    return x.view(B, N, heads, C // heads).transpose(1, 2)


def head_merge(x: Float[Tensor, "B H N D"]) -> Float[Tensor, "B N C"]:
    """``(B, H, N, D) -> (B, N, H*D)``."""
    B, H, N, D = x.shape
    return x.transpose(1, 2).reshape(B, N, H * D)
