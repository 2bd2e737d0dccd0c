# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Voxelisation against a numpy reference, the flat-index round trip, empty scans, scatter."""

import math

import numpy as np
import pytest
import torch

from cowin.encoder.voxelize import (
    VOXEL_FEATURES,
    linear_index,
    scatter_to_bev,
    unravel_index,
    voxel_grid_shape,
    voxelize,
)
from cowin.errors import ConfigError
from cowin.geometry import Roi
from cowin.structures import PointBatch

ROI = Roi(x_range=(0.0, 4.0), y_range=(-2.0, 2.0), z_range=(-1.0, 1.0))
SIZE = (0.5, 0.5, 1.0)  # grid (Z, Y, X) = (2, 8, 8)


def _cloud(rng: np.random.Generator, n: int) -> np.ndarray:
    """Points spilling out of the ROI on every side, clustered so that voxels hold several."""
    centres = rng.uniform([-0.5, -2.5, -1.3, 0.0], [4.5, 2.5, 1.3, 1.0], size=(12, 4))
    pick = rng.integers(0, 12, size=n)
    return (centres[pick] + rng.normal(0, [0.2, 0.2, 0.2, 0.1], size=(n, 4))).astype(np.float32)


def _numpy_reference(clouds: list[np.ndarray]) -> dict[tuple[int, ...], np.ndarray]:
    """Per voxel (b, z, y, x): the points inside it, by a plain loop (strict ROI)."""
    low = np.array([ROI.x_range[0], ROI.y_range[0], ROI.z_range[0]])
    voxels: dict[tuple[int, ...], list[np.ndarray]] = {}
    for b, cloud in enumerate(clouds):
        for p in cloud.astype(np.float64):
            if not (
                ROI.x_range[0] < p[0] < ROI.x_range[1]
                and ROI.y_range[0] < p[1] < ROI.y_range[1]
                and ROI.z_range[0] < p[2] < ROI.z_range[1]
            ):
                continue
            ix, iy, iz = np.floor((p[:3] - low) / np.array(SIZE)).astype(int)
            voxels.setdefault((b, iz, iy, ix), []).append(p)
    return {key: np.stack(points) for key, points in voxels.items()}


def test_linear_index_round_trip_and_order() -> None:
    grid = (3, 5, 7)
    coords = torch.stack(torch.meshgrid(*(torch.arange(n) for n in (2, *grid)), indexing="ij"), -1)
    coords = coords.reshape(-1, 4)
    flat = linear_index(coords, grid)
    # row-major enumeration of (b, z, y, x) is exactly 0, 1, 2, ...
    assert torch.equal(flat, torch.arange(2 * 3 * 5 * 7))
    assert torch.equal(unravel_index(flat, grid), coords)
    assert flat.dtype == torch.int64


def test_voxelize_matches_numpy_reference(rng: np.random.Generator) -> None:
    clouds = [_cloud(rng, 400), _cloud(rng, 250)]
    voxels = voxelize(PointBatch.from_list([torch.from_numpy(c) for c in clouds]), ROI, SIZE)
    reference = _numpy_reference(clouds)
    keys = sorted(reference)  # sorted tuples = sorted flat index
    assert voxels.coords.dtype == torch.int64
    assert voxels.coords.tolist() == [list(k) for k in keys]
    assert voxels.counts.tolist() == [len(reference[k]) for k in keys]
    column = {name: i for i, name in enumerate(VOXEL_FEATURES)}
    feats = voxels.features.double().numpy()
    for row, key in enumerate(keys):
        pts = reference[key]
        centre = np.array([ROI.x_range[0], ROI.y_range[0], ROI.z_range[0]]) + (
            np.array([key[3], key[2], key[1]]) + 0.5
        ) * np.array(SIZE)
        np.testing.assert_allclose(feats[row, column["log_count"]], np.log1p(len(pts)), rtol=1e-6)
        np.testing.assert_allclose(feats[row, 1:4], pts[:, :3].mean(0), atol=1e-5)
        np.testing.assert_allclose(feats[row, 4:7], pts[:, :3].mean(0) - centre, atol=1e-5)
        np.testing.assert_allclose(feats[row, 7:10], pts[:, :3].std(0), atol=1e-5)
        np.testing.assert_allclose(
            feats[row, 10:13], [pts[:, 3].mean(), pts[:, 3].max(), pts[:, 3].std()], atol=1e-5
        )


def test_local_density_and_point_map(rng: np.random.Generator) -> None:
    cloud = _cloud(rng, 300)
    voxels = voxelize(PointBatch.from_list([torch.from_numpy(cloud)]), ROI, SIZE, density_window=3)
    _, Y, X = voxels.grid_shape
    columns = np.zeros((Y, X))
    np.add.at(columns, (voxels.coords[:, 2].numpy(), voxels.coords[:, 3].numpy()), voxels.counts)
    padded = np.pad(columns, 1)
    for row, (_, _, y, x) in enumerate(voxels.coords.tolist()):
        expected = np.log1p(padded[y : y + 3, x : x + 3].sum() / 9.0)
        assert voxels.features[row, -1].item() == pytest.approx(expected, rel=1e-5)
    # every in-ROI point maps to a voxel whose coordinates hold it, the others to -1
    p2v = voxels.point_to_voxel
    inside = p2v >= 0
    assert int(inside.sum()) == int(voxels.counts.sum())
    low = torch.tensor([ROI.x_range[0], ROI.y_range[0], ROI.z_range[0]])
    cell = torch.floor((torch.from_numpy(cloud)[inside, :3] - low) / torch.tensor(SIZE)).long()
    assert torch.equal(voxels.coords[p2v[inside]][:, [3, 2, 1]], cell)


def test_empty_scan_and_sample_without_roi_points() -> None:
    empty = voxelize(PointBatch.from_list([torch.zeros((0, 4))]), ROI, SIZE)
    assert empty.num_voxels == 0 and empty.features.shape == (0, len(VOXEL_FEATURES))
    outside = torch.tensor([[10.0, 0.0, 0.0, 0.5], [1.0, 0.0, 5.0, 0.5]])
    inside = torch.tensor([[1.0, 0.1, 0.2, 0.5], [1.1, 0.2, 0.3, 0.7]])
    voxels = voxelize(PointBatch.from_list([outside, inside]), ROI, SIZE)
    assert voxels.coords[:, 0].tolist() == [1]  # both points share one voxel of sample 1
    assert voxels.point_to_voxel.tolist() == [-1, -1, 0, 0]
    bev = scatter_to_bev(voxels.features, voxels.coords, 2, (8, 8))
    assert bev.shape == (2, len(VOXEL_FEATURES), 8, 8) and bev[0].abs().sum() == 0


def test_roi_is_strict_on_the_boundary() -> None:
    on_edge = torch.tensor([[0.0, 0.0, 0.0, 1.0], [2.0, 2.0, 0.0, 1.0], [2.0, 0.0, 1.0, 1.0]])
    assert voxelize(PointBatch.from_list([on_edge]), ROI, SIZE).num_voxels == 0
    # the largest float32 below y_max: y - y_min rounds up to 4.0 in float32, i.e. to row Y
    below = float(np.nextafter(np.float32(2.0), np.float32(0.0)))
    just_in = torch.tensor([[3.9, below, 0.5, 1.0]])
    voxels = voxelize(PointBatch.from_list([just_in]), ROI, SIZE)
    assert voxels.coords.tolist() == [[0, 1, 7, 7]]  # clamped to the last voxel, never X


def test_scatter_to_bev_against_dense_loop(rng: np.random.Generator) -> None:
    voxels = voxelize(PointBatch.from_list([torch.from_numpy(_cloud(rng, 500))]), ROI, SIZE)
    features = torch.from_numpy(rng.normal(size=(voxels.num_voxels, 3)).astype(np.float32))
    for reduce in ("max", "mean"):
        bev = scatter_to_bev(features, voxels.coords, 1, (8, 8), reduce=reduce)
        expected = np.zeros((1, 3, 8, 8), dtype=np.float32)
        for y in range(8):
            for x in range(8):
                rows = ((voxels.coords[:, 2] == y) & (voxels.coords[:, 3] == x)).numpy()
                if rows.any():
                    pool = np.max if reduce == "max" else np.mean
                    expected[0, :, y, x] = pool(features.numpy()[rows], axis=0)
        np.testing.assert_allclose(bev.numpy(), expected, atol=1e-6)


def test_grid_shape_and_bad_sizes() -> None:
    assert voxel_grid_shape(ROI, SIZE) == (2, 8, 8)
    kitti = Roi(x_range=(0.0, 80.0), y_range=(-40.0, 40.0), z_range=(-3.0, 1.0))
    assert voxel_grid_shape(kitti, (0.2, 0.2, 0.5)) == (8, 400, 400)
    with pytest.raises(ConfigError, match="whole number"):
        voxel_grid_shape(ROI, (0.3, 0.5, 1.0))
    with pytest.raises(ConfigError, match="positive"):
        voxel_grid_shape(ROI, (0.5, 0.0, 1.0))
    endless = Roi(x_range=(0.0, math.inf), y_range=(-40.0, 40.0), z_range=(-3.0, 1.0))
    with pytest.raises(ConfigError, match="whole number"):  # not an OverflowError
        voxel_grid_shape(endless, (0.2, 0.2, 0.5))


def test_voxelize_is_deterministic(rng: np.random.Generator) -> None:
    batch = PointBatch.from_list([torch.from_numpy(_cloud(rng, 2000))])
    first, second = voxelize(batch, ROI, SIZE), voxelize(batch, ROI, SIZE)
    assert torch.equal(first.coords, second.coords)
    assert torch.equal(first.features, second.features)
