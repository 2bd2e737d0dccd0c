# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Multi-scale deformable attention against hand-written bilinear sampling and a naive loop."""

import math

import torch

from cowin.decoder.deformable import MultiScaleDeformableAttention, cell_centres, sample_levels


def bilinear(image: torch.Tensor, x: float, y: float) -> torch.Tensor:
    """Bilinear value of ``image (D, Y, X)`` at normalised (x, y), zeros outside.

    The convention of grid_sample(align_corners=False).

    Normalised 0 and 1 are the outer edges of the map, so pixel coordinates are ``x * X - 0.5``.
    """
    _, Y, X = image.shape
    u, v = x * X - 0.5, y * Y - 0.5
    u0, v0 = math.floor(u), math.floor(v)
    out = torch.zeros(image.shape[0], dtype=image.dtype)
    for dv in (0, 1):
        for du in (0, 1):
            col, row = u0 + du, v0 + dv
            weight = (1 - abs(u - col)) * (1 - abs(v - row))
            if 0 <= col < X and 0 <= row < Y:
                out += weight * image[:, row, col]
    return out


def naive_deformable(value, shapes, locations, weights):
    """The core written as nested loops over batch, query, head, level and point."""
    B, _, H, D = value.shape
    _, Q, _, _, P, _ = locations.shape
    starts = [0]
    for y, x in shapes:
        starts.append(starts[-1] + y * x)
    out = torch.zeros(B, Q, H, D, dtype=value.dtype)
    for b in range(B):
        for q in range(Q):
            for h in range(H):
                for level, (Y, X) in enumerate(shapes):
                    image = value[b, starts[level] : starts[level + 1], h].T.reshape(D, Y, X)
                    for p in range(P):
                        x, y = locations[b, q, h, level, p].tolist()
                        out[b, q, h] += weights[b, q, h, level, p] * bilinear(image, x, y)
    return out.reshape(B, Q, H * D)


def test_sample_levels_matches_naive_loop():
    torch.manual_seed(0)
    shapes = [(4, 5), (2, 3)]
    B, Q, H, D, P = 2, 3, 2, 3, 2
    value = torch.randn(B, sum(y * x for y, x in shapes), H, D, dtype=torch.float64)
    # locations also outside [0, 1], where zero padding applies
    locations = torch.rand(B, Q, H, len(shapes), P, 2, dtype=torch.float64) * 1.4 - 0.2
    weights = torch.rand(B, Q, H, len(shapes), P, dtype=torch.float64)
    expected = naive_deformable(value, shapes, locations, weights)
    torch.testing.assert_close(sample_levels(value, shapes, locations, weights), expected)


def test_cell_centres_sample_cells_exactly():
    # a map whose value is its column index + 10 * row: sampling at a centre returns that cell
    Y, X = 3, 4
    rows, cols = torch.meshgrid(torch.arange(Y), torch.arange(X), indexing="ij")
    value = (cols + 10 * rows).double().reshape(1, Y * X, 1, 1)
    centres = cell_centres((Y, X), torch.device("cpu"), torch.float64)
    locations = centres.view(1, Y * X, 1, 1, 1, 2)
    weights = torch.ones(1, Y * X, 1, 1, 1, dtype=torch.float64)
    out = sample_levels(value, [(Y, X)], locations, weights)
    torch.testing.assert_close(out.flatten(), value.flatten())


def test_zero_offsets_equal_bilinear_sampling_at_reference_points():
    torch.manual_seed(1)
    dim, heads, shapes, points = 8, 2, [(6, 5), (3, 2)], 3
    attn = MultiScaleDeformableAttention(dim, heads, len(shapes), points).double()
    with torch.no_grad():  # zero offsets; random attention weights stay random
        attn.sampling_offsets.bias.zero_()
        attn.attention_weights.weight.normal_()
    S = sum(y * x for y, x in shapes)
    value, query = torch.randn(1, S, dim).double(), torch.randn(1, 4, dim).double()
    reference = torch.rand(1, 4, 2).double()
    out = attn(query, reference, value, shapes)

    projected = attn.value_proj(value)[0]  # (S, dim)
    weights = attn.attention_weights(query)[0].view(4, heads, -1).softmax(-1)  # (Q, H, L*P)
    D = dim // heads
    expected = torch.zeros(4, dim, dtype=torch.float64)
    start = 0
    for level, (Y, X) in enumerate(shapes):
        image = projected[start : start + Y * X].T.reshape(dim, Y, X)
        start += Y * X
        for q in range(4):
            sample = bilinear(image, *reference[0, q].tolist())  # (dim,)
            for h in range(heads):
                w = weights[q, h, level * points : (level + 1) * points].sum()
                expected[q, h * D : (h + 1) * D] += w * sample[h * D : (h + 1) * D]
    torch.testing.assert_close(out[0], attn.output_proj(expected))


def test_default_init_samples_a_ring_around_the_reference():
    attn = MultiScaleDeformableAttention(16, 4, 2, 2)
    offsets = attn.sampling_offsets.bias.view(4, 2, 2, 2)
    # point k of every head lies k+1 cells away along the head's direction, in the max-norm
    torch.testing.assert_close(offsets.abs().amax(-1)[:, :, 0], torch.ones(4, 2))
    torch.testing.assert_close(offsets.abs().amax(-1)[:, :, 1], torch.full((4, 2), 2.0))


def test_an_offset_of_one_moves_one_cell_along_its_own_axis_on_a_non_square_level():
    # offsets are in cells of the level, (x, y): x / X_l and y / Y_l, never swapped
    Y, X = 3, 5
    attn = MultiScaleDeformableAttention(2, 1, 1, 1).double()
    rows, cols = torch.meshgrid(torch.arange(Y), torch.arange(X), indexing="ij")
    value = torch.stack([cols, rows], -1).double().reshape(1, Y * X, 2) + 1.0  # 0 = outside
    reference = cell_centres((Y, X), torch.device("cpu"), torch.float64)[None]
    with torch.no_grad():
        for proj in (attn.value_proj, attn.output_proj):
            proj.weight.copy_(torch.eye(2))
    for offset, (d_col, d_row) in (((1.0, 0.0), (1, 0)), ((0.0, 1.0), (0, 1))):
        with torch.no_grad():
            attn.sampling_offsets.bias.copy_(torch.tensor(offset))
        out = attn(torch.zeros(1, Y * X, 2).double(), reference, value, [(Y, X)])[0]
        moved_rows, moved_cols = rows.flatten() + d_row, cols.flatten() + d_col
        inside = (moved_rows < Y) & (moved_cols < X)
        expected = torch.stack([moved_cols, moved_rows], -1).double() + 1.0
        torch.testing.assert_close(out[inside], expected[inside])
        torch.testing.assert_close(out[~inside], torch.zeros_like(out[~inside]))
