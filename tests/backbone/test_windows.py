# ruff: noqa: N803, N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Window padding, partition and shift of the SPCN backbone are exact inverses (§3.2); the
partition of q, k, v by window and head equals partitioning the map, then splitting the heads."""

import pytest
import torch

from cowin.backbone.windows import (
    crop_windows_padding,
    merge_window_heads,
    pad_to_windows,
    partition_window_heads,
    partition_windows,
    reverse_windows,
    window_count,
    window_key_mask,
    window_padding,
)
from cowin.layers import head_merge, head_split


def test_padding_by_hand():
    assert window_padding(10, 10, 5) == (0, 0, 0, 0)
    assert window_padding(7, 9, 3) == (0, 2, 0, 0)  # 7 -> 9 rows; 9 columns already tile
    assert window_padding(7, 9, 3, shift=1) == (1, 1, 1, 2)  # 1 + 7 + 1 = 9; 1 + 9 + 2 = 12
    assert window_count(7, 9, 3, shift=1) == 3 * 4
    with pytest.raises(ValueError, match="shift"):
        window_padding(7, 9, 3, shift=3)


@pytest.mark.parametrize(("Y", "X", "M", "shift"), [(6, 9, 3, 0), (7, 10, 3, 0), (7, 10, 3, 1)])
def test_partition_then_reverse_is_the_identity(Y, X, M, shift):
    x = torch.randn(2, Y, X, 5)
    padded = pad_to_windows(x, M, shift)
    Yp, Xp = padded.shape[1:3]
    assert Yp % M == 0 and Xp % M == 0
    windows = partition_windows(padded, M)
    assert windows.shape == (2 * window_count(Y, X, M, shift), M * M, 5)
    restored = crop_windows_padding(reverse_windows(windows, M, Yp, Xp), Y, X, M, shift)
    assert torch.equal(restored, x)


def test_windows_are_batch_major_then_row_major():
    x = torch.arange(2 * 4 * 6, dtype=torch.float32).view(2, 4, 6, 1)
    windows = partition_windows(x, 2)  # 2 samples x (2 x 3) windows
    assert torch.equal(windows[0, :, 0], x[0, :2, :2, 0].flatten())
    assert torch.equal(windows[1, :, 0], x[0, :2, 2:4, 0].flatten())
    assert torch.equal(windows[3, :, 0], x[0, 2:4, :2, 0].flatten())
    assert torch.equal(windows[6, :, 0], x[1, :2, :2, 0].flatten())


def test_shift_then_unshift_is_the_identity_and_moves_the_grid():
    x = torch.randn(1, 8, 8, 2)
    shifted = pad_to_windows(x, 4, shift=2)
    assert torch.equal(crop_windows_padding(shifted, 8, 8, 4, shift=2), x)
    # the first shifted window holds cells [0, 2) x [0, 2) of the map in its bottom-right corner
    first = partition_windows(shifted, 4)[0].view(4, 4, 2)
    assert torch.equal(first[2:, 2:], x[0, :2, :2])
    assert torch.count_nonzero(first[:2]) == 0 and torch.count_nonzero(first[:, :2]) == 0


@pytest.mark.parametrize("shift", [0, 1])
def test_key_mask_marks_exactly_the_real_cells(shift):
    Y, X, M = 7, 10, 3
    mask = window_key_mask(Y, X, M, shift, batch=2, device=torch.device("cpu"))
    assert mask is not None
    assert mask.shape == (2 * window_count(Y, X, M, shift), M * M)
    assert int(mask.sum()) == 2 * Y * X
    ones = pad_to_windows(torch.ones(2, Y, X, 1), M, shift)
    assert torch.equal(partition_windows(ones, M)[..., 0].bool(), mask)
    assert window_key_mask(6, 9, 3, 0, batch=2, device=torch.device("cpu")) is None


@pytest.mark.parametrize(("Yp", "Xp", "M"), [(6, 9, 3), (8, 4, 4), (4, 8, 2)])  # (8, 4): one column
def test_window_heads_equal_partition_then_head_split(Yp, Xp, M):
    B, H, D = 2, 3, 2
    C = H * D
    qkv = torch.randn(B, Yp, Xp, 3 * C)  # (q | k | v) side by side, as the qkv projection
    parts = partition_window_heads(qkv, M, H)
    assert parts.shape == (3, B * (Yp // M) * (Xp // M), H, M * M, D)
    for n in range(3):  # q, k, v
        expected = head_split(partition_windows(qkv[..., n * C : (n + 1) * C], M), H)
        assert torch.equal(parts[n], expected)
        merged = merge_window_heads(parts[n], M, Yp, Xp)
        assert torch.equal(merged, reverse_windows(head_merge(parts[n]), M, Yp, Xp))
        assert torch.equal(merged, qkv[..., n * C : (n + 1) * C])  # the inverse, exactly
