"""The kept queries' mask product equals the dense one on those queries (§3.3, §3.5)."""

import pytest
import torch

from cowin.decoder.heads import kept_mask_logits, mask_logits

B, Q, E, Y, X = 2, 12, 8, 20, 16


def embeddings(seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(B, Q, E, generator=gen), torch.randn(B, E, Y, X, generator=gen)


@pytest.mark.parametrize(
    "kept",
    [
        [],  # nothing passes the threshold
        list(range(Q)),  # everything does
        [5],  # 1 to 3 rows: MKL takes another kernel for so few (module docstring)
        [0, 11],
        [2, 3, 7],
        [1, 4, 6, 8, 9, 10],
    ],
)
def test_kept_rows_equal_the_dense_product_in_every_sample(kept):
    embedding, pixel = embeddings()
    dense = mask_logits(embedding, pixel)  # (B, Q, Y, X)
    index = torch.tensor(kept, dtype=torch.long)
    for b in range(B):
        got = kept_mask_logits(embedding[b], pixel[b], index)
        assert got.shape == (len(kept), Y, X)
        torch.testing.assert_close(got, dense[b, index], atol=1e-5, rtol=0)


def test_kept_rows_follow_the_index_and_the_sample():
    embedding, pixel = embeddings()
    index = torch.tensor([7, 2])  # any order: row d is query kept[d]
    got = kept_mask_logits(embedding[1], pixel[1], index)
    explicit = torch.stack([(embedding[1, q, :, None, None] * pixel[1]).sum(0) for q in (7, 2)])
    torch.testing.assert_close(got, explicit, atol=1e-5, rtol=0)
    other = kept_mask_logits(embedding[1], pixel[0], index)  # another sample's pixel features
    assert not torch.allclose(got, other)


def test_kept_rows_are_an_fp32_product_of_bf16_outputs():
    """A bf16 network's outputs (and a mix of bf16 and fp32) give fp32 logits, each the fp32 dot
    product of the bf16 values: not rounded to bf16's 8 bits."""
    embedding, pixel = embeddings()
    low_e, low_p = embedding[0].bfloat16(), pixel[0].bfloat16()
    index = torch.tensor([3, 9])
    exact = kept_mask_logits(low_e.float(), low_p.float(), index)
    for e, p in ((low_e, low_p), (low_e, pixel[0]), (embedding[0], low_p)):
        got = kept_mask_logits(e, p, index)
        assert got.dtype == torch.float32
        reference = kept_mask_logits(e.float(), p.float(), index)
        torch.testing.assert_close(got, reference, atol=0, rtol=0)
    rounded = exact.bfloat16().float()
    assert not torch.equal(exact, rounded)  # the rounding this avoids is visible at this scale


def test_kept_rows_stay_fp32_inside_bf16_autocast():
    """The kept masks' product runs in fp32 even where the network runs under bf16 autocast,
    which would otherwise cast the product's inputs back down and round every logit to 8 bits."""
    embedding, pixel = embeddings()
    index = torch.tensor([0, 3, 5])
    exact = kept_mask_logits(embedding[0], pixel[0], index)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        got = kept_mask_logits(embedding[0], pixel[0], index)
    assert got.dtype == torch.float32
    torch.testing.assert_close(got, exact, atol=1e-5, rtol=0)
