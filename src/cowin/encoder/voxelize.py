# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Scatter-based voxelisation of a point batch (§3.1: ROI filter, sparse voxels, voxel statistics).

``PointBatch (N, 4) -> Voxels``: the strict ROI filter P_roi, integer voxel coordinates
``(b, z, y, x)`` (int64, they never become floats), one row of statistics per non-empty voxel
(`VOXEL_FEATURES`), and the map from every input point to its voxel (-1 outside the ROI).
Everything is a scatter over the flat voxel index (`linear_index`), so there is no Python loop over
points or voxels; voxels come out sorted by that index, hence the result is deterministic.
`scatter_to_plane` / `scatter_to_bev` pool voxel rows onto a dense 2D map (max or mean).
"""

import math
from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from jaxtyping import Bool, Float, Int
from torch import Tensor

from cowin.errors import ConfigError
from cowin.geometry import Roi
from cowin.structures import PointBatch

# Column order of `Voxels.features`. Metric units (metres, raw intensity); the encoder normalises.
# "spread" is the RMS offset of the voxel's points to their mean (the per-point "offset to the
# mean" of PointPillars summarised per voxel); "centre_d*" is the mean's offset to the voxel centre.
VOXEL_FEATURES: tuple[str, ...] = (
    "log_count",
    "mean_x", "mean_y", "mean_z",
    "centre_dx", "centre_dy", "centre_dz",
    "spread_x", "spread_y", "spread_z",
    "intensity_mean", "intensity_max", "intensity_std",
    "local_density",
)  # fmt: skip


def _bins(low: float, high: float, size: float, axis: str) -> int:
    if not size > 0:
        raise ConfigError(f"voxel size along {axis} must be positive, got {size}")
    count = (high - low) / size
    if not math.isfinite(count):  # an infinite ROI (round() would raise OverflowError)
        raise ConfigError(f"{axis} extent {high - low} m is not a whole number of {size} m voxels")
    rounded = round(count)
    if rounded < 1 or not math.isclose(count, rounded, rel_tol=0.0, abs_tol=1e-6):
        raise ConfigError(f"{axis} extent {high - low} m is not a whole number of {size} m voxels")
    return int(rounded)


def voxel_grid_shape(roi: Roi, voxel_size: tuple[float, float, float]) -> tuple[int, int, int]:
    """``(Z, Y, X)`` voxels of the ROI; raises `ConfigError` unless the sizes divide the ROI."""
    return (
        _bins(*roi.z_range, voxel_size[2], "z"),
        _bins(*roi.y_range, voxel_size[1], "y"),
        _bins(*roi.x_range, voxel_size[0], "x"),
    )


def linear_index(coords: Int[Tensor, "V 4"], grid_shape: tuple[int, int, int]) -> Int[Tensor, " V"]:
    """Flat index of ``(b, z, y, x)`` coordinates in a ``(B, Z, Y, X)`` grid (row-major)."""
    Z, Y, X = grid_shape
    b, z, y, x = coords.unbind(1)
    return ((b * Z + z) * Y + y) * X + x


def unravel_index(index: Int[Tensor, " V"], grid_shape: tuple[int, int, int]) -> Int[Tensor, "V 4"]:
    """Inverse of `linear_index`: flat indices back to ``(b, z, y, x)``."""
    Z, Y, X = grid_shape
    x = index % X
    y = (index // X) % Y
    z = (index // (X * Y)) % Z
    b = index // (X * Y * Z)
    return torch.stack([b, z, y, x], dim=1)


def roi_mask(points: Float[Tensor, "N _D"], roi: Roi) -> Bool[Tensor, " N"]:
    """The paper's P_roi: strict inequalities on x, y and z (§3.1), as `Roi.contains`."""
    inside = torch.ones(points.shape[0], dtype=torch.bool, device=points.device)
    for axis, (low, high) in enumerate((roi.x_range, roi.y_range, roi.z_range)):
        inside &= (points[:, axis] > low) & (points[:, axis] < high)
    return inside


def voxel_centres(
    coords: Int[Tensor, "V 4"], roi: Roi, voxel_size: tuple[float, float, float]
) -> Float[Tensor, "V 3"]:
    """Metric ``(x, y, z)`` centres of the voxels at ``(b, z, y, x)``."""
    low = coords.new_tensor([roi.x_range[0], roi.y_range[0], roi.z_range[0]], dtype=torch.float32)
    size = coords.new_tensor(voxel_size, dtype=torch.float32)
    xyz_index = coords[:, [3, 2, 1]].float()  # (b, z, y, x) -> (x, y, z)
    return low + (xyz_index + 0.5) * size


@dataclass(frozen=True)
class Voxels:
    """Non-empty voxels of a batch, sorted by `linear_index` (hence by sample, then z, y, x).

    ``coords (V, 4)`` int64 ``(b, z, y, x)``; ``features (V, F)`` in `VOXEL_FEATURES` order;
    ``point_to_voxel (N,)`` the row of each input point's voxel, -1 for points outside the ROI;
    ``counts (V,)`` points per voxel; ``grid_shape`` is ``(Z, Y, X)``.
    """

    coords: Int[Tensor, "V 4"]
    features: Float[Tensor, "V F"]
    counts: Int[Tensor, " V"]
    point_to_voxel: Int[Tensor, " N"]
    grid_shape: tuple[int, int, int]
    batch_size: int

    @property
    def num_voxels(self) -> int:
        return int(self.coords.shape[0])


def _point_coords(
    xyz: Float[Tensor, "N 3"],
    batch_index: Int[Tensor, " N"],
    roi: Roi,
    voxel_size: tuple[float, float, float],
    grid_shape: tuple[int, int, int],
) -> Int[Tensor, "N 4"]:
    """``(b, z, y, x)`` of in-ROI points; clamped because x < x_max can still round to X."""
    low = xyz.new_tensor([roi.x_range[0], roi.y_range[0], roi.z_range[0]])
    size = xyz.new_tensor(voxel_size)
    cell = torch.floor((xyz - low) / size).long()  # (N, 3) as (x, y, z)
    upper = cell.new_tensor([grid_shape[2] - 1, grid_shape[1] - 1, grid_shape[0] - 1])
    cell = torch.minimum(cell.clamp_min(0), upper)
    return torch.stack([batch_index, cell[:, 2], cell[:, 1], cell[:, 0]], dim=1)


def _local_density(
    coords: Int[Tensor, "V 4"],
    counts: Int[Tensor, " V"],
    batch_size: int,
    grid_shape: tuple[int, int, int],
    window: int,
) -> Float[Tensor, " V"]:
    """log1p of the mean points per BEV column over a ``window x window`` neighbourhood."""
    _, Y, X = grid_shape
    column = (coords[:, 0] * Y + coords[:, 2]) * X + coords[:, 3]
    column_counts = torch.zeros(batch_size * Y * X, dtype=torch.float32, device=coords.device)
    column_counts.index_add_(0, column, counts.float())
    pooled = F.avg_pool2d(
        column_counts.view(batch_size, 1, Y, X),
        window,
        stride=1,
        padding=window // 2,
        count_include_pad=True,
    )
    return torch.log1p(pooled.view(-1)[column])


@torch.no_grad()
def voxelize(
    points: PointBatch, roi: Roi, voxel_size: tuple[float, float, float], density_window: int = 3
) -> Voxels:
    """Filter to the ROI, voxelise and compute per-voxel statistics (§3.1); no gradient."""
    if density_window < 1 or density_window % 2 == 0:
        raise ConfigError(f"density_window must be a positive odd integer, got {density_window}")
    grid_shape = voxel_grid_shape(roi, voxel_size)
    keep = roi_mask(points.points, roi).nonzero().squeeze(1)
    kept = points.points[keep].float()  # (n, 4) x, y, z, intensity
    point_coords = _point_coords(kept[:, :3], points.batch_index[keep], roi, voxel_size, grid_shape)
    flat, inverse, counts = torch.unique(
        linear_index(point_coords, grid_shape), sorted=True, return_inverse=True, return_counts=True
    )
    coords = unravel_index(flat, grid_shape)
    V = coords.shape[0]
    n = counts.float().unsqueeze(1)
    mean = torch.zeros(V, 4, device=kept.device).index_add_(0, inverse, kept) / n
    # second moment about the mean (two passes: E[x^2] - E[x]^2 cancels badly at 80 m in fp32)
    var = torch.zeros(V, 4, device=kept.device).index_add_(0, inverse, (kept - mean[inverse]) ** 2)
    std = (var / n).sqrt()
    intensity_max = torch.zeros(V, device=kept.device).scatter_reduce_(
        0, inverse, kept[:, 3], reduce="amax", include_self=False
    )
    features = torch.cat(
        [
            torch.log1p(n),
            mean[:, :3],
            mean[:, :3] - voxel_centres(coords, roi, voxel_size),
            std[:, :3],
            mean[:, 3:],
            intensity_max.unsqueeze(1),
            std[:, 3:],
            _local_density(coords, counts, points.batch_size, grid_shape, density_window)[:, None],
        ],
        dim=1,
    )
    point_to_voxel = torch.full_like(points.batch_index, -1)
    point_to_voxel[keep] = inverse
    return Voxels(coords, features, counts, point_to_voxel, grid_shape, points.batch_size)


def scatter_to_plane(
    features: Float[Tensor, "V C"],
    batch_index: Int[Tensor, " V"],
    rows: Int[Tensor, " V"],
    cols: Int[Tensor, " V"],
    batch_size: int,
    plane_shape: tuple[int, int],
    reduce: Literal["max", "mean"] = "max",
) -> Float[Tensor, "B C _R _S"]:
    """Pool voxel rows onto a dense ``(B, C, R, S)`` plane; cells without a voxel are 0."""
    R, S = plane_shape
    cell = (batch_index * R + rows) * S + cols
    plane = features.new_zeros(batch_size * R * S, features.shape[1])
    if reduce == "max":
        index = cell.unsqueeze(1).expand_as(features)
        plane = plane.scatter_reduce(0, index, features, "amax", include_self=False)
    else:  # index_add / count: scatter_reduce's "mean" has a much slower backward on CPU
        counts = torch.zeros(batch_size * R * S, device=features.device).index_add_(
            0, cell, torch.ones_like(cell, dtype=torch.float32)
        )
        plane = plane.index_add(0, cell, features) / counts.clamp_min(1.0).unsqueeze(1)
    # (B*R*S, C) -> (B, C, R, S): a channels_last view, which the 2D convolutions prefer on CPU
    return plane.view(batch_size, R, S, -1).permute(0, 3, 1, 2)


def scatter_to_bev(
    features: Float[Tensor, "V C"],
    coords: Int[Tensor, "V 4"],
    batch_size: int,
    grid_shape: tuple[int, int],
    reduce: Literal["max", "mean"] = "max",
) -> Float[Tensor, "B C Y X"]:
    """Pool voxel features over z onto the BEV map ``(B, C, Y, X)`` (rows y, cols x)."""
    return scatter_to_plane(
        features, coords[:, 0], coords[:, 2], coords[:, 3], batch_size, grid_shape, reduce
    )


def normalised_features(
    voxels: Voxels, roi: Roi, voxel_size: tuple[float, float, float]
) -> Float[Tensor, "V F"]:
    """`Voxels.features` scaled to O(1): means to [0, 1] over the ROI, offsets in voxel sizes."""
    low = torch.tensor([roi.x_range[0], roi.y_range[0], roi.z_range[0]])
    extent = torch.tensor([roi.x_range[1], roi.y_range[1], roi.z_range[1]]) - low
    size = torch.tensor(voxel_size)
    ones = torch.ones(1)
    shift = torch.cat([torch.zeros(1), low, torch.zeros(10)])
    scale = torch.cat([ones, extent, size, size, ones, ones, ones, ones])
    device = voxels.features.device
    return (voxels.features - shift.to(device)) / scale.to(device)
