"""GGIT descriptors: ground-plane fit, global statistics, density peaks, token shapes (§3.1)."""

import numpy as np
import pytest
import torch

from cowin.encoder.ggit import (
    GgitGenerator,
    cluster_features,
    fit_ground_plane,
    global_statistics,
    lowest_points,
)
from cowin.encoder.voxelize import voxelize
from cowin.geometry import Roi
from cowin.structures import PointBatch

ROI = Roi(x_range=(0.0, 40.0), y_range=(-20.0, 20.0), z_range=(-3.0, 2.0))


def _scene(rng: np.random.Generator, plane: tuple[float, float, float]) -> np.ndarray:
    """Ground z = p x + q y + r with 2 cm noise, plus boxes of 'car' points standing on it."""
    p, q, r = plane
    xy = rng.uniform([0.1, -19.9], [39.9, 19.9], size=(6000, 2))
    ground = np.c_[xy, p * xy[:, 0] + q * xy[:, 1] + r + rng.normal(0, 0.02, 6000)]
    cars = []
    for cx, cy in rng.uniform([5, -15], [35, 15], size=(6, 2)):
        local = rng.uniform([-2, -1, 0.3], [2, 1, 1.6], size=(300, 3))
        local[:, 2] += p * (cx + local[:, 0]) + q * (cy + local[:, 1]) + r
        cars.append(local + np.array([cx, cy, 0.0]))
    xyz = np.concatenate([ground, *cars])
    return np.c_[xyz, rng.uniform(0, 1, len(xyz))].astype(np.float32)


def test_ground_plane_recovers_a_known_plane(rng: np.random.Generator) -> None:
    plane = (0.02, -0.01, -1.7)
    clouds = [torch.from_numpy(_scene(rng, plane)), torch.from_numpy(_scene(rng, (0.0, 0.0, -1.0)))]
    batch = PointBatch.from_list(clouds)
    fit = fit_ground_plane(batch.points[:, :3], batch.batch_index, 2, ROI, cell=2.0,
                           iterations=3, threshold=0.2)  # fmt: skip
    for sample, (p, q, r) in enumerate([plane, (0.0, 0.0, -1.0)]):
        expected = np.array([-p, -q, 1.0, -r]) / np.linalg.norm([p, q, 1.0])
        np.testing.assert_allclose(fit[sample, :4].numpy(), expected, atol=0.005)
        assert fit[sample, 4].item() > 0.9  # nearly every lowest point lies on the ground


def test_ground_plane_degenerate_and_empty() -> None:
    xyz = torch.tensor([[1.0, 1.0, -1.0], [2.0, 1.0, -1.0]])
    fit = fit_ground_plane(xyz, torch.tensor([1, 1]), 3, ROI, cell=2.0, iterations=2, threshold=0.2)
    torch.testing.assert_close(fit[:, :4], torch.tensor([[0.0, 0.0, 1.0, 0.0]] * 3))
    torch.testing.assert_close(fit[:, 4], torch.zeros(3))


def test_lowest_points_one_per_block() -> None:
    xyz = torch.tensor([[0.5, 0.5, 1.0], [0.6, 0.4, -2.0], [0.7, 0.3, -2.0], [3.0, 0.5, 0.0]])
    lowest, index = lowest_points(xyz, torch.zeros(4, dtype=torch.int64), 1, ROI, cell=2.0)
    assert lowest.tolist() == [[0.699999988079071, 0.30000001192092896, -2.0], [3.0, 0.5, 0.0]]
    assert index.tolist() == [0, 0]


def test_global_statistics_against_numpy(rng: np.random.Generator) -> None:
    cloud = _scene(rng, (0.0, 0.0, -1.0))[:500]
    stats = global_statistics(torch.from_numpy(cloud), torch.zeros(500, dtype=torch.int64), 2, ROI)
    x_norm = cloud[:, 0] / 40.0
    assert stats[0, 0].item() == pytest.approx(x_norm.mean(), rel=1e-4)  # mean x
    assert stats[0, 5].item() == pytest.approx(x_norm.std(), rel=1e-3)  # std x
    assert stats[0, 13].item() == pytest.approx(cloud[:, 3].min(), abs=1e-6)  # min intensity
    rng_norm = np.linalg.norm(cloud[:, :3], axis=1) / np.linalg.norm([40.0, 20.0, 3.0])
    assert stats[0, 19].item() == pytest.approx(rng_norm.max(), rel=1e-5)  # max range
    assert stats[0, 20].item() == pytest.approx(np.log1p(500) / 10.0, rel=1e-6)
    assert torch.equal(stats[1], torch.zeros(21))  # the empty second sample


def test_density_peak_is_found_where_the_points_are() -> None:
    roi = Roi(x_range=(0.0, 16.0), y_range=(0.0, 16.0), z_range=(-1.0, 1.0))
    pile = torch.tensor([[12.1, 4.1, 0.0, 0.5]]).repeat(50, 1)
    voxels = voxelize(PointBatch.from_list([pile]), roi, (0.5, 0.5, 0.5))
    features = cluster_features(voxels, grid=2, peaks=2)
    assert features.shape == (1, 4 + 6)
    occupancy, peaks = features[0, :4], features[0, 4:]
    assert occupancy.tolist() == [0.0, pytest.approx(1.0 / 256.0), 0.0, 0.0]  # (row 0, col 1)
    assert peaks[0].item() == pytest.approx(np.log1p(50.0))
    # peak block of 4 x 4 columns = 2 m: the pile at x = 12.1 sits in block 6 of 8 -> centre 6.5/8
    assert peaks[1].item() == pytest.approx(6.5 / 8.0) and peaks[2].item() == pytest.approx(2.5 / 8)
    assert peaks[3:].tolist() == [0.0, 0.0, 0.0]  # no second peak


def test_tied_density_peaks_come_in_index_order() -> None:
    # three equal piles: ties are ordered by their flat block index (row-major), on every device
    # and in the ONNX graph (whose TopK defines ties so); torch.topk leaves that order open
    roi = Roi(x_range=(0.0, 16.0), y_range=(0.0, 16.0), z_range=(-1.0, 1.0))
    piles = [
        torch.tensor([[x, y, 0.0, 0.5]]).repeat(20, 1)
        for x, y in ((12.1, 4.1), (2.1, 12.1), (6.1, 4.1))
    ]
    voxels = voxelize(PointBatch.from_list([torch.cat(piles)]), roi, (0.5, 0.5, 0.5))
    peaks = cluster_features(voxels, grid=2, peaks=3)[0, 4:].view(3, 3)
    # blocks of 2 m: (row 2, col 3), (row 2, col 6), (row 6, col 1) in increasing flat index
    assert peaks[:, 1].tolist() == pytest.approx([3.5 / 8, 6.5 / 8, 1.5 / 8])
    assert peaks[:, 2].tolist() == pytest.approx([2.5 / 8, 2.5 / 8, 6.5 / 8])


def test_ggit_generator_shape_and_empty_sample(rng: np.random.Generator) -> None:
    gen = GgitGenerator(roi=ROI, tokens=4, dim=8, hidden=16, cluster_grid=2, density_peaks=3,
                        ground_cell=2.0, ground_iterations=2, ground_threshold=0.2)  # fmt: skip
    batch = PointBatch.from_list([torch.from_numpy(_scene(rng, (0, 0, -1))), torch.zeros((0, 4))])
    voxels = voxelize(batch, ROI, (1.0, 1.0, 1.0))
    tokens = gen(batch.points, batch.batch_index, voxels)
    assert tokens.shape == (2, 4, 8) and bool(torch.isfinite(tokens).all())


def test_batched_descriptors_equal_each_sample_alone(rng: np.random.Generator) -> None:
    # The per-sample sums and extremes are matrix products and masked reductions over the whole
    # batch: a sample's statistics and ground plane must not depend on its neighbours.
    clouds = [_scene(rng, (0.02, -0.01, -1.7)), np.zeros((0, 4), np.float32),
              _scene(rng, (0.0, 0.03, -1.2))]  # fmt: skip
    batch = PointBatch.from_list([torch.from_numpy(c) for c in clouds])
    xyz, index = batch.points[:, :3], batch.batch_index
    stats = global_statistics(batch.points, index, 3, ROI)
    plane = fit_ground_plane(xyz, index, 3, ROI, cell=2.0, iterations=3, threshold=0.2)
    for b, cloud in enumerate(clouds):
        alone = PointBatch.from_list([torch.from_numpy(cloud)])
        torch.testing.assert_close(
            stats[b], global_statistics(alone.points, alone.batch_index, 1, ROI)[0]
        )
        expected = fit_ground_plane(alone.points[:, :3], alone.batch_index, 1, ROI, cell=2.0,
                                    iterations=3, threshold=0.2)[0]  # fmt: skip
        torch.testing.assert_close(plane[b], expected, atol=1e-6, rtol=1e-5)
    assert torch.equal(stats[1], torch.zeros(21))


def test_extremes_of_one_sample_are_numpys_exactly(rng: np.random.Generator) -> None:
    from cowin.encoder.ggit import per_sample_extremes

    values = torch.from_numpy(rng.normal(0.0, 5.0, (1000, 5)).astype(np.float32))
    low, high = per_sample_extremes(values, torch.zeros(1000, dtype=torch.int64), 1)
    assert low.shape == high.shape == (1, 5)
    assert np.array_equal(low[0].numpy(), values.numpy().min(axis=0))
    assert np.array_equal(high[0].numpy(), values.numpy().max(axis=0))
    low, high = per_sample_extremes(values[:0], torch.zeros(0, dtype=torch.int64), 1)
    assert torch.equal(low, torch.zeros(1, 5)) and torch.equal(high, torch.zeros(1, 5))
