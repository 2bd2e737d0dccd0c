# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""SPCN backbone (§3.2): shapes, padding/shift against a per-window loop and against the
partition -> windows -> reverse pipeline, GGIT, gradients."""

import dataclasses

import pytest
import torch

from cowin.backbone.cost import attention_cost
from cowin.backbone.spcn import (
    GgitCrossAttention,
    SpcnBackbone,
    SpcnConfig,
    SubWindowBlock,
    WindowSelfAttention,
    stage_shapes,
    validate_spcn,
)
from cowin.backbone.windows import (
    crop_windows_padding,
    pad_to_windows,
    partition_windows,
    reverse_windows,
    window_key_mask,
)
from cowin.config import build_dataclass
from cowin.errors import ConfigError
from cowin.layers import head_merge, head_split, softmax_attention

TINY = SpcnConfig(embed_dim=8, depths=(1, 1, 2, 1), heads=(1, 2, 2, 4), window=4, min_window=2)


def window_attention(
    attn: WindowSelfAttention, tokens: torch.Tensor, mask: torch.Tensor | None
) -> torch.Tensor:
    """The attention of windows given as token lists ``(BG, W, C)``, spelled out."""
    q, k, v = (head_split(t, attn.heads) for t in attn.qkv(tokens).chunk(3, dim=-1))
    return attn.proj(head_merge(attn.kernel(q, k, v, mask)))


def naive_block(block: SubWindowBlock, x: torch.Tensor) -> torch.Tensor:
    """A python loop over the (clipped) windows of the shifted grid, real tokens only."""
    B, Y, X, C = x.shape
    M, s = block.window, block.shift if min(Y, X) > block.window else 0
    x = block.position(x)  # CPE (or identity) on the whole map, before the windows
    normed = block.norm1(x)
    attended = torch.zeros_like(x)
    for b in range(B):
        for y0 in range(-s, Y, M):
            for x0 in range(-s, X, M):
                ys, xs = slice(max(y0, 0), y0 + M), slice(max(x0, 0), x0 + M)
                window = normed[b, ys, xs]
                tokens = window.reshape(1, -1, C)
                out = window_attention(block.attn, tokens, None).view(window.shape)
                attended[b, ys, xs] = out
    x = x + attended
    return x + block.mlp(block.norm2(x))


@pytest.mark.parametrize("position", ["none", "cpe"])
@pytest.mark.parametrize("attention", ["linear", "softmax"])
@pytest.mark.parametrize(("shape", "shift"), [((8, 8), 0), ((7, 10), 0), ((7, 10), 2)])
def test_block_equals_a_loop_over_windows(attention, shape, shift, position):
    torch.manual_seed(0)
    block = SubWindowBlock(
        dim=8, heads=2, window=4, shift=shift, attention=attention, mlp_ratio=2.0, position=position
    )
    with torch.no_grad():  # LN biases != 0 too, so padded cells are not zero after LN
        for param in block.parameters():
            param.add_(0.1 * torch.randn_like(param))
    x = torch.randn(2, *shape, 8)
    torch.testing.assert_close(block(x), naive_block(block, x), atol=1e-5, rtol=1e-5)


def partition_pipeline(block: SubWindowBlock, x: torch.Tensor, chunk: int) -> torch.Tensor:
    """The block as it ran before issue 11: partition the padded map into windows ``(BG, W, C)``,
    the block on chunks of ``chunk // W`` windows, concatenate, reverse, crop."""
    B, Y, X, _ = x.shape
    M, s = block.window, block.shift if min(Y, X) > block.window else 0
    padded = pad_to_windows(block.position(x), M, s)
    windows = partition_windows(padded, M)
    mask = window_key_mask(Y, X, M, s, B, x.device)
    per_chunk = max(1, chunk // (M * M))
    outputs = []
    for start in range(0, len(windows), per_chunk):
        tokens = windows[start : start + per_chunk]
        keys = None if mask is None else mask[start : start + per_chunk]
        tokens = tokens + window_attention(block.attn, block.norm1(tokens), keys)
        outputs.append(tokens + block.mlp(block.norm2(tokens)))
    restored = reverse_windows(torch.cat(outputs), M, *padded.shape[1:3])
    return crop_windows_padding(restored, Y, X, M, s)


@pytest.mark.parametrize("attention", ["linear", "softmax"])
@pytest.mark.parametrize(
    ("shape", "shift", "chunk"),
    [
        ((8, 8), 0, 4096),  # no padding, one band
        ((7, 10), 2, 4096),  # shifted and padded
        ((17, 13), 0, 16),  # one window row per band: bands < windows of a sample
        ((17, 13), 2, 128),  # two window rows per band: a band spans two samples' maps
    ],
)
def test_block_equals_the_partition_then_reverse_pipeline(attention, shape, shift, chunk):
    # the block keeps the map's layout and partitions only q, k, v (issue 11): the same values
    torch.manual_seed(0)
    block = SubWindowBlock(dim=8, heads=2, window=4, shift=shift, attention=attention,
                           mlp_ratio=2.0, position="cpe", chunk=chunk)  # fmt: skip
    with torch.no_grad():
        for param in block.parameters():
            param.add_(0.1 * torch.randn_like(param))
    x = torch.randn(3, *shape, 8)
    expected = partition_pipeline(block, x, chunk)
    torch.testing.assert_close(block(x), expected, atol=1e-6, rtol=0)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low, low_expected = block(x), partition_pipeline(block, x, chunk)
    assert low.dtype == low_expected.dtype
    torch.testing.assert_close(low, low_expected, atol=1e-6, rtol=0)


def permute_first_window(x: torch.Tensor, order: torch.Tensor) -> torch.Tensor:
    """The tokens of the top-left 4 x 4 window of a ``(B, Y, X, C)`` map reordered by ``order``."""
    out = x.clone()
    window = x[:, :4, :4].reshape(x.shape[0], 16, -1)  # (B, 4, 4, C) -> (B, W, C), row-major
    out[:, :4, :4] = window[:, order].reshape(x.shape[0], 4, 4, -1)
    return out


@pytest.mark.parametrize("attention", ["linear", "softmax"])
def test_only_the_position_encoding_tells_tokens_of_a_window_apart(attention):
    # without a position term, a window's attention is permutation-equivariant: permuting its
    # tokens permutes its output exactly and leaves the other windows alone (§3.2's literal
    # block knows nothing of where a cell sits in its window); the CPE breaks that
    order = torch.randperm(16, generator=torch.Generator().manual_seed(1))
    x = torch.randn(2, 8, 12, 8, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    for position in ("none", "cpe"):
        torch.manual_seed(0)
        block = SubWindowBlock(dim=8, heads=2, window=4, shift=0, attention=attention,
                               mlp_ratio=2.0, position=position).double()  # fmt: skip
        with torch.no_grad():
            permuted_output = permute_first_window(block(x), order)
            output_of_permuted = block(permute_first_window(x, order))
        if position == "none":
            torch.testing.assert_close(output_of_permuted, permuted_output, atol=1e-12, rtol=0)
        else:
            assert (output_of_permuted - permuted_output).abs().max() > 1e-3


def test_ggit_cross_attention_equals_per_window_attention():
    torch.manual_seed(0)
    ggit_attn = GgitCrossAttention(dim=8, ggit_dim=6, heads=2)
    x, tokens = torch.randn(2, 4, 6, 8), torch.randn(2, 3, 6)
    k, v = ggit_attn.key_value(ggit_attn.norm_tokens(tokens)).chunk(2, dim=-1)
    expected = x.clone()
    for b in range(2):
        for y0 in (0, 2):
            for x0 in (0, 2, 4):  # 2 x 2 windows of S_i attend to the sample's tokens
                window = x[b : b + 1, y0 : y0 + 2, x0 : x0 + 2].reshape(1, 4, 8)
                q = head_split(ggit_attn.query(ggit_attn.norm_query(window)), 2)
                out = softmax_attention(q, head_split(k[b : b + 1], 2), head_split(v[b : b + 1], 2))
                update = ggit_attn.proj(head_merge(out)).view(2, 2, 8)
                expected[b, y0 : y0 + 2, x0 : x0 + 2] += update
    torch.testing.assert_close(ggit_attn(x, tokens), expected, atol=1e-6, rtol=1e-5)


def test_stage_shapes_on_a_map_the_windows_do_not_divide():
    model = SpcnBackbone(dataclasses.replace(TINY, shift=True), in_channels=5, ggit_dim=6)
    features = model(torch.randn(2, 5, 50, 37), torch.randn(2, 3, 6))
    expected = [(25, 19), (13, 10), (7, 5), (4, 3)]  # ceil(50 / 2^l), ceil(37 / 2^l)
    assert stage_shapes((50, 37)) == tuple(expected)
    assert [spec.stride for spec in model.feature_specs] == [2, 4, 8, 16]
    assert [spec.channels for spec in model.feature_specs] == [8, 16, 32, 64]
    for feature, spec, (Y, X) in zip(features, model.feature_specs, expected, strict=True):
        assert feature.shape == (2, spec.channels, Y, X)
        assert (
            feature.is_contiguous(memory_format=torch.channels_last)
            and torch.isfinite(feature).all()
        )


def test_an_empty_scan_gives_finite_features():
    model = SpcnBackbone(TINY, in_channels=5, ggit_dim=6)  # an all-zero BEV map: LN sees var 0
    features = model(torch.zeros(1, 5, 32, 32), torch.zeros(1, 3, 6))
    assert all(torch.isfinite(f).all() for f in features)


def test_window_sizes_halve_and_clamp():
    assert SpcnConfig().stage_windows == (10, 5, 5, 5)
    assert SpcnConfig(window=8, min_window=2).stage_windows == (8, 4, 2, 2)


def test_a_map_smaller_than_a_window_raises_before_any_compute():
    model = SpcnBackbone(SpcnConfig(use_ggit=False), in_channels=4, ggit_dim=None)
    called = []
    model.patch_embed.register_forward_hook(lambda *args: called.append(True))
    with pytest.raises(ConfigError, match="stage 3 window 5 is larger than its 3 x 3 map"):
        model(torch.randn(1, 4, 20, 20), None)  # F_3 = 20 / 8 -> 3 x 3 < M_3 = 5
    assert not called
    validate_spcn(SpcnConfig(), (400, 400))  # the KITTI grid is fine


def test_impossible_configs_are_rejected():
    with pytest.raises(ConfigError, match="heads"):
        SpcnConfig(embed_dim=6, heads=(4, 4, 8, 16))
    with pytest.raises(ConfigError, match="min_window"):
        SpcnConfig(window=4, min_window=5)
    with pytest.raises(ConfigError, match="GGIT"):
        SpcnBackbone(SpcnConfig(use_ggit=True), in_channels=4, ggit_dim=None)
    with pytest.raises(ConfigError, match="unknown"):
        build_dataclass(SpcnConfig, {"windw": 8})
    with pytest.raises(ConfigError, match="not one of"):
        build_dataclass(SpcnConfig, {"position": "relative_bias"})
    assert SpcnConfig().position == "cpe"  # on by default; "none" is the literal paper
    literal = SpcnBackbone(SpcnConfig(position="none", use_ggit=False), 4, None)
    assert not any("position" in name for name, _ in literal.named_parameters())
    built = build_dataclass(SpcnConfig, {"depths": [1, 1, 1, 1], "attention": "softmax"})
    assert built.depths == (1, 1, 1, 1) and built.attention == "softmax"


@pytest.mark.parametrize("attention", ["linear", "softmax"])
def test_every_parameter_receives_a_gradient(attention):
    torch.manual_seed(0)
    cfg = dataclasses.replace(TINY, attention=attention, shift=True)
    model = SpcnBackbone(cfg, in_channels=5, ggit_dim=6)
    features = model(torch.randn(2, 5, 34, 30), torch.randn(2, 3, 6))
    sum(f.square().mean() for f in features).backward()
    for name, param in model.named_parameters():
        assert param.grad is not None, name
        assert torch.isfinite(param.grad).all() and param.grad.abs().sum() > 0, name


def test_forward_is_deterministic_under_a_seed():
    def run():
        torch.manual_seed(3)
        model = SpcnBackbone(TINY, in_channels=5, ggit_dim=6)
        return model(torch.randn(1, 5, 32, 32), torch.randn(1, 3, 6))

    for first, second in zip(run(), run(), strict=True):
        assert torch.equal(first, second)


def test_without_ggit_the_tokens_are_ignored():
    torch.manual_seed(0)
    model = SpcnBackbone(dataclasses.replace(TINY, use_ggit=False), in_channels=5, ggit_dim=6)
    bev = torch.randn(1, 5, 32, 32)
    for first, second in zip(model(bev, torch.randn(1, 3, 6)), model(bev, None), strict=True):
        assert torch.equal(first, second)


def test_runs_under_bf16_autocast():
    torch.manual_seed(0)
    model = SpcnBackbone(TINY, in_channels=5, ggit_dim=6)
    bev, ggit = torch.randn(1, 5, 34, 30), torch.randn(1, 3, 6)
    reference = model(bev, ggit)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        features = model(bev, ggit)
    for low, high in zip(features, reference, strict=True):
        assert low.shape == high.shape and torch.isfinite(low).all()
        torch.testing.assert_close(low.float(), high, atol=0.15, rtol=0.1)


def test_attention_cost_reproduces_the_papers_400x():
    cost = attention_cost(SpcnConfig(attention="softmax"), (400, 400))
    first = cost["stages"][0]
    assert first["map"] == [200, 200] and first["window"] == 10 and first["windows"] == 400
    # HW / M^2 = 40,000 / 100 (§3.2, "400x at H = W = 200, M = 10")
    assert first["ratio_global_over_window_softmax"] == pytest.approx(400.0)
    assert first["ratio_global_over_kernel"] == pytest.approx(400.0)
    assert [s["window"] for s in cost["stages"]] == [10, 5, 5, 5]


def test_attention_cost_counts_padding():
    cost = attention_cost(SpcnConfig(window=8, min_window=4), (200, 200))
    first = cost["stages"][0]  # F_1 100 x 100 in 8 x 8 windows: 13 x 13 windows, 104^2 tokens
    assert first["windows"] == 169 and first["padded_tokens"] == 104 * 104 - 100 * 100
    # W = 64 = 2 D: linear's two products cost 2 (W + W) C D = 2 W^2 C, half of softmax's
    # 4 W^2 C, plus its normaliser 3 W C
    assert first["flops_window_softmax"] == 169 * 4 * 64 * 64 * 64
    assert first["flops_kernel"] == 169 * (2 * 64 * 64 * 64 + 3 * 64 * 64)
