# ruff: noqa: N803, N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Attention kernels against explicit formulas, masks, purity, the MLP's chunking (§3.2)."""

import pytest
import torch
import torch.nn.functional as F

from cowin.layers import attention_flops, linear_attention, softmax_attention


def _qkv(B=2, H=3, N=7, S=7, D=4, seed=0):
    gen = torch.Generator().manual_seed(seed)
    q = torch.randn(B, H, N, D, generator=gen, dtype=torch.float64)
    k = torch.randn(B, H, S, D, generator=gen, dtype=torch.float64)
    v = torch.randn(B, H, S, D, generator=gen, dtype=torch.float64)
    return q, k, v


def quadratic_linear_attention(q, k, v, mask=None):
    """Build the full N x S kernel matrix A_ij = phi(q_i) . phi(k_j) and normalise its rows."""
    phi = lambda x: torch.where(x > 0, x + 1.0, torch.exp(x))  # ELU(x) + 1 written out  # noqa: E731
    B, H = q.shape[:2]
    out = torch.zeros_like(q)
    for b in range(B):
        for h in range(H):
            kernel = phi(q[b, h]) @ phi(k[b, h]).T  # (N, S)
            if mask is not None:
                kernel = kernel * mask[b].to(kernel.dtype)
            out[b, h] = (kernel / kernel.sum(dim=1, keepdim=True)) @ v[b, h]
    return out


def naive_softmax_attention(q, k, v, mask=None):
    B, H, N, D = q.shape
    out = torch.zeros_like(q)
    for b in range(B):
        for h in range(H):
            for i in range(N):
                scores = (k[b, h] @ q[b, h, i]) / D**0.5
                if mask is not None:
                    scores = scores.masked_fill(~mask[b], float("-inf"))
                out[b, h, i] = torch.softmax(scores, dim=0) @ v[b, h]
    return out


@pytest.mark.parametrize("S", [7, 5])
def test_linear_attention_equals_its_quadratic_formula(S):
    q, k, v = _qkv(S=S)
    torch.testing.assert_close(linear_attention(q, k, v), quadratic_linear_attention(q, k, v))


def test_softmax_attention_equals_a_naive_loop_and_torch():
    q, k, v = _qkv(S=5)
    out = softmax_attention(q, k, v)
    torch.testing.assert_close(out, naive_softmax_attention(q, k, v))
    torch.testing.assert_close(out, F.scaled_dot_product_attention(q, k, v))


@pytest.mark.parametrize(
    ("kernel", "reference"),
    [(linear_attention, quadratic_linear_attention), (softmax_attention, naive_softmax_attention)],
)
def test_masked_keys_match_the_reference(kernel, reference):
    q, k, v = _qkv()
    mask = torch.ones(2, 7, dtype=torch.bool)
    mask[0, [1, 5]] = False
    mask[1, 6] = False
    torch.testing.assert_close(kernel(q, k, v, mask), reference(q, k, v, mask))


@pytest.mark.parametrize("kernel", [linear_attention, softmax_attention])
def test_a_padded_token_does_not_change_the_others(kernel):
    q, k, v = _qkv(N=6, S=6)
    extra = torch.randn(2, 3, 1, 4, dtype=torch.float64) * 10  # garbage in the padded slot
    q7, k7, v7 = (torch.cat([t, extra], dim=2) for t in (q, k, v))
    mask = torch.ones(2, 7, dtype=torch.bool)
    mask[:, 6] = False
    torch.testing.assert_close(kernel(q7, k7, v7, mask)[:, :, :6], kernel(q, k, v))


@pytest.mark.parametrize("kernel", [linear_attention, softmax_attention])
def test_kernels_leave_their_inputs_alone(kernel):
    q, k, v = _qkv()
    mask = torch.ones(2, 7, dtype=torch.bool)
    mask[0, 0] = False
    copies = [t.clone() for t in (q, k, v, mask)]
    kernel(q, k, v, mask)
    for before, after in zip(copies, (q, k, v, mask), strict=True):
        assert torch.equal(before, after)


@pytest.mark.parametrize("kernel", [linear_attention, softmax_attention])
def test_kernels_run_under_bf16_autocast(kernel):
    q, k, v = (t.float() for t in _qkv())
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = kernel(q, k, v)
    assert out.shape == q.shape
    torch.testing.assert_close(out.float(), kernel(q, k, v), atol=0.1, rtol=0.1)


def test_attention_flops_by_hand():
    # softmax: Q K^T and A V, 2 N S C each = 4 * 100 * 100 * 64
    assert attention_flops("softmax", queries=100, keys=100, dim=64, heads=2) == 2_560_000
    # linear, D = 32: 2 (N + S) C D + 2 N C + S C = 2*200*64*32 + 2*100*64 + 100*64
    assert attention_flops("linear", queries=100, keys=100, dim=64, heads=2) == 838_400
    with pytest.raises(ValueError, match="unknown"):
        attention_flops("cosine", queries=1, keys=1, dim=1, heads=1)


def test_linear_attention_flops_match_the_flop_counter():
    # model-info's attention ratios must count what linear_attention really does: the counter
    # sees every matrix product, i.e. all but the key sum (S C additions)
    from torch.utils.flop_counter import FlopCounterMode

    B, H, N, S, D = 1, 4, 30, 50, 16
    q, k, v = torch.randn(B, H, N, D), torch.randn(B, H, S, D), torch.randn(B, H, S, D)
    with FlopCounterMode(display=False) as counter:
        linear_attention(q, k, v)
    expected = attention_flops("linear", queries=N, keys=S, dim=H * D, heads=H)
    assert counter.get_total_flops() == expected - S * H * D


@pytest.mark.parametrize("kernel", [linear_attention, softmax_attention])
def test_kernel_gradients_match_finite_differences(kernel):
    q, k, v = (t.requires_grad_() for t in _qkv(B=1, H=2, N=4, S=4, D=3))
    mask = torch.tensor([[True, False, True, True]])
    assert torch.autograd.gradcheck(lambda q, k, v: kernel(q, k, v, mask), (q, k, v))
