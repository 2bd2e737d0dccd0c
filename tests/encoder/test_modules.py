"""The AFN's building blocks: modulation, denoiser, GAF, height encoding (hand-written formulas)."""

import math

import numpy as np
import pytest
import torch

from cowin.encoder.denoise import ConvBn, DilatedDenoiser
from cowin.encoder.fusion import (
    GeometricAxisFusion,
    consistency_factor,
    gaf_weights,
    plane_variance,
)
from cowin.encoder.height import band_weights, height_encoding
from cowin.encoder.projections import PlaneBranch, TriPlaneProjection, trig_modulation


def test_trig_modulation_formula() -> None:
    alpha = torch.tensor([0.5, 2.0])
    heights = torch.tensor([-1.0, 0.25])
    lengths = torch.tensor([0.0, 3.0, 10.0])
    out = trig_modulation(alpha, heights, lengths)
    assert out.shape == (2, 2, 3)
    for a, al in enumerate(alpha.tolist()):
        for i, z in enumerate(heights.tolist()):
            for j, u in enumerate(lengths.tolist()):
                expected = 1.0 + (math.sin(al * z) + math.cos(al * u)) / 2.0
                assert out[a, i, j].item() == pytest.approx(expected, abs=1e-6)


def test_plane_branch_modulates_side_planes_only() -> None:
    heights, lengths = torch.tensor([0.5, 1.5]), torch.tensor([0.1, 0.3, 0.5])
    side = PlaneBranch(in_channels=3, out_channels=4, denoise=False, heights=heights,
                       lengths=lengths, alpha_shape="per_channel")  # fmt: skip
    flat = PlaneBranch(in_channels=3, out_channels=4, denoise=False)
    flat.load_state_dict({k: v for k, v in side.state_dict().items() if k != "alpha"})
    side.eval(), flat.eval()
    plane = torch.randn(1, 3, 2, 3)
    expected = flat(plane) * trig_modulation(side.alpha, heights, lengths)
    torch.testing.assert_close(side(plane), expected)
    assert side.alpha.shape == (4,) and flat.alpha is None


def test_tri_plane_projection_shapes_and_gather() -> None:
    proj = TriPlaneProjection(
        in_channels=5, out_channels=6, grid_shape=(2, 3, 4), low=(0.0, 0.0, 0.0),
        voxel_size=(1.0, 1.0, 1.0), use_side_planes=True, denoise=True, pool="max",
        alpha_shape="scalar", alpha_init=0.5,
    )  # fmt: skip
    coords = torch.tensor([[0, 0, 0, 0], [0, 1, 2, 3], [1, 1, 2, 3], [1, 1, 0, 3]])
    planes = proj(torch.randn(4, 5), coords, 2)
    assert [p.shape for p in planes] == [(4, 6)] * 3
    # voxels 2 and 3 share (b, z, x): they read the same XZ cell and different XY cells
    torch.testing.assert_close(planes[0][2], planes[0][3])
    assert not torch.allclose(planes[2][2], planes[2][3])
    xy_only = TriPlaneProjection(
        in_channels=5, out_channels=6, grid_shape=(2, 3, 4), low=(0.0, 0.0, 0.0),
        voxel_size=(1.0, 1.0, 1.0), use_side_planes=False, denoise=False, pool="mean",
        alpha_shape="scalar", alpha_init=0.5,
    )  # fmt: skip
    assert len(xy_only(torch.randn(4, 5), coords, 2)) == 1


def test_denoiser_shape_and_residual() -> None:
    x = torch.randn(2, 4, 8, 9)
    assert DilatedDenoiser(4)(x).shape == x.shape
    denoiser = DilatedDenoiser(4).eval()  # fresh BN statistics: BN(0) = its bias
    torch.nn.init.zeros_(denoiser.fusion.conv.weight)  # fusion silenced -> identity + bias
    torch.nn.init.constant_(denoiser.fusion.bn.bias, 0.25)
    torch.testing.assert_close(denoiser(x), x + 0.25)
    assert [b.conv.dilation for b in denoiser.branches] == [(1, 1), (2, 2), (4, 4)]


def test_conv_bn_folds_batchnorm_in_eval() -> None:
    block = ConvBn(3, 5, dilation=2)
    x = torch.randn(2, 3, 9, 7)
    for _ in range(3):
        block(x * 2.0 + 1.0)  # train mode: running statistics move away from (0, 1)
    block.eval()
    unfolded = torch.relu(block.bn(block.conv(x)))
    torch.testing.assert_close(block(x), unfolded, atol=1e-5, rtol=1e-5)


def test_gaf_weights_sum_to_one_and_favour_low_variance() -> None:
    rng = torch.Generator().manual_seed(0)
    base = torch.randn(3, 50, 8, generator=rng)
    planes = base * torch.tensor([3.0, 1.0, 0.2]).view(3, 1, 1)  # plane 2 has the lowest variance
    variance = plane_variance(planes, torch.zeros(50, dtype=torch.int64), 1, "per_cell")
    weights = gaf_weights(variance, torch.zeros(3))
    torch.testing.assert_close(weights.sum(0), torch.ones(50))
    assert bool((weights[2] > weights[1]).all()) and bool((weights[1] > weights[0]).all())
    # the paper's form e^{-Var} alpha / sum, with unequal alphas
    alpha = torch.tensor([0.5, 1.0, 2.0])
    paper = torch.exp(-variance) * alpha.view(3, 1)
    torch.testing.assert_close(gaf_weights(variance, alpha.log()), paper / paper.sum(0))


def test_plane_variance_per_map_against_numpy() -> None:
    planes = torch.randn(3, 7, 4)
    batch = torch.tensor([0, 0, 0, 1, 1, 1, 1])
    out = plane_variance(planes, batch, 3, "per_map")
    for v, b in enumerate(batch.tolist()):
        for i in range(3):
            expected = planes[i, batch == b].numpy().var()
            assert out[i, v].item() == pytest.approx(float(expected), rel=1e-4)


def test_consistency_factor_hand_cases() -> None:
    f = torch.randn(5, 6)
    assert torch.allclose(consistency_factor(torch.stack([f, f, f])), torch.ones(5))
    # cos(f, -f) = -1, cos(f, f) = 1, cos(-f, f) = -1: mean -1/3 -> (1 - 1/3) / 2 = 1/3
    mixed = consistency_factor(torch.stack([f, -f, f]))
    torch.testing.assert_close(mixed, torch.full((5,), 1.0 / 3.0))


def test_geometric_axis_fusion_formula() -> None:
    gaf = GeometricAxisFusion(6, "per_cell")
    planes = [torch.randn(4, 6) for _ in range(3)]
    stacked = torch.stack(planes)
    var = stacked.var(dim=2, unbiased=False)
    weights = torch.exp(-var) / torch.exp(-var).sum(0)
    summed = (weights.unsqueeze(2) * stacked).sum(0)
    normed = torch.nn.functional.layer_norm(summed, (6,))
    expected = normed * consistency_factor(stacked).unsqueeze(1)
    torch.testing.assert_close(gaf(planes, torch.zeros(4, dtype=torch.int64), 1), expected)


def test_height_encoding_against_hand_formula() -> None:
    z = torch.tensor([0.0, 0.3, 1.0])
    for weighting in ("first_band", "per_band"):
        out = height_encoding(z, 6, weighting)
        assert out.shape == (3, 12)
        for v, zv in enumerate(z.tolist()):
            for band in range(6):
                w = math.exp(-0.5 * (band if weighting == "per_band" else min(band, 1)))
                angle = 2.0**band * math.pi * zv
                assert out[v, band].item() == pytest.approx(w * math.sin(angle), abs=1e-5)
                assert out[v, 6 + band].item() == pytest.approx(w * math.cos(angle), abs=1e-5)
    np.testing.assert_allclose(band_weights(3, "first_band"), np.exp([0.0, -0.5, -0.5]), rtol=1e-6)
