# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Attention cost of the SPCN backbone against global attention, per stage (§3.2, complexity).

The paper's claim ``K * O(M^4) = O(HW * M^2)`` vs ``O((HW)^2)``, "400x at H = W = 200, M = 10",
is the ratio of window to global softmax FLOPs, ``HW / M^2``. This module reports what our
implementation actually does: padded windows, the clamped window sizes of later stages, and the
configured kernel (ELU+1 linear attention costs O(W D^2) per window instead of O(W^2 D)).
FLOPs count 2 per multiply-add and cover the attention core only (no q/k/v projections).
"""

from cowin.backbone.spcn import SpcnConfig, stage_shapes, validate_spcn
from cowin.backbone.windows import window_count
from cowin.layers import attention_flops


def stage_attention_cost(
    *, kernel: str, shape: tuple[int, int], window: int, dim: int, heads: int
) -> dict[str, int | float | str | list[int]]:
    """FLOPs of one block's window attention on a ``shape`` map, and of global softmax there."""
    Y, X = shape
    tokens, windows, per_window = Y * X, window_count(Y, X, window), window * window
    ours = windows * attention_flops(
        kernel, queries=per_window, keys=per_window, dim=dim, heads=heads
    )
    window_softmax = windows * attention_flops(
        "softmax", queries=per_window, keys=per_window, dim=dim, heads=heads
    )
    global_softmax = attention_flops("softmax", queries=tokens, keys=tokens, dim=dim, heads=heads)
    return {
        "map": [Y, X],
        "window": window,
        "tokens": tokens,
        "windows": windows,
        "padded_tokens": windows * per_window - tokens,
        "kernel": kernel,
        "flops_kernel": ours,
        "flops_window_softmax": window_softmax,
        "flops_global_softmax": global_softmax,
        "ratio_global_over_window_softmax": global_softmax / window_softmax,
        "ratio_global_over_kernel": global_softmax / ours,
    }


def attention_cost(cfg: SpcnConfig, bev_shape: tuple[int, int]) -> dict[str, object]:
    """Per stage (one block) and summed over all blocks: our kernel vs global softmax attention.

    ``bev_shape`` is the BEV map entering the backbone; stage l works at ``bev_shape / 2^l``.
    """
    validate_spcn(cfg, bev_shape)
    stages = [
        stage_attention_cost(kernel=cfg.attention, shape=shape, window=window, dim=dim, heads=heads)
        for shape, window, dim, heads in zip(
            stage_shapes(bev_shape), cfg.stage_windows, cfg.stage_dims, cfg.heads, strict=True
        )
    ]
    total_kernel = sum(s["flops_kernel"] * d for s, d in zip(stages, cfg.depths, strict=True))
    total_global = sum(
        s["flops_global_softmax"] * d for s, d in zip(stages, cfg.depths, strict=True)
    )
    return {
        "bev_shape": list(bev_shape),
        "kernel": cfg.attention,
        "stages": stages,
        "total_flops_kernel": total_kernel,
        "total_flops_global_softmax": total_global,
        "total_ratio_global_over_kernel": total_global / total_kernel,
    }
