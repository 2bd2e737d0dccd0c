"""Complete BEV footprints of static vehicles, aggregated over a SemanticKITTI sequence (§2.8).

The paper's SemanticKITTI targets are the *complete* footprints of static vehicles (§4.1: "static
vehicle instances"; the boundary-completion analysis of §4.4 divides the observed by the complete
mask area). The recipe of formats.md §2.8, streamed one scan at a time:

1. poses: ``T_i = Tr^-1 P_i Tr`` maps scan i into the world (the LiDAR frame of scan 0);
2. vehicle points keyed by (canonical class, instance id); a key is *dynamic* if any of its points
   in any scan carries a moving label (252-259), and dynamic keys are never aggregated;
3. clean each scan: an object's points in one scan are clustered by single linkage at
   ``cluster_radius`` (0.5 m); the largest cluster and clusters holding at least
   ``min_cluster_fraction`` (5 %) of the points survive, the rest are stray, mislabelled points
   (`inlier_mask`). The observed footprint of a scan uses the same inliers, so a complete
   footprint covers every observed one by construction;
4. accumulate: each static key's world inliers are voxel-downsampled at ``voxel_size`` (0.1 m)
   incrementally; a voxel keeps the bounding box and count of its points, so memory grows with the
   object's surface, not with the number of scans (never all points of a sequence in memory);
   keys with fewer than ``min_points`` labelled points over the sequence (30, the panoptic
   default) get no complete footprint, and voxel groups that lie apart on a coarse ``reuse_cell``
   (2 m) grid go through the same cluster rule, which catches an id reused far away (SKA#130);
5. footprint: the convex hull of the surviving voxels' x-y point bounding boxes (``"hull"``; it
   contains every surviving raw point and exceeds their hull by less than one voxel), or the
   minimum-area rectangle of that hull (``"rect"``); the z range is the 2nd-98th percentile of the
   voxel centres.

Along the way every (key, scan) observation is recorded: the number of points and the area of the
observed convex hull of its inliers in world x-y, which `completion_table` turns into
observed/complete ratios.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from jaxtyping import Bool, Float, Int
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError, cKDTree
from tqdm import tqdm

from cowin.data.semantickitti_io import group_rows, read_scan, transform_points, vehicle_keys
from cowin.geometry import bev_corners, convex_hull, min_area_rect

_OFFSET = 1 << 20  # voxel index offset: +-1e6 voxels (+-100 km at 0.1 m) per axis in 21 bits


@dataclass(frozen=True, kw_only=True)
class CompletionConfig:
    """Thresholds of the aggregation (formats.md §2.8 steps 4-6); all are design choices."""

    voxel_size: float = 0.1
    min_points: int = 30
    cluster_radius: float = 0.5
    min_cluster_fraction: float = 0.05
    reuse_cell: float = 2.0
    footprint: Literal["hull", "rect"] = "hull"
    z_percentiles: tuple[float, float] = (2.0, 98.0)


@dataclass(frozen=True, kw_only=True)
class SequenceCompletion:
    """The aggregation of one sequence, everything in the world frame (LiDAR frame of scan 0).

    Per object ``m``: ``keys[m]`` (``class << 16 | instance``), ``dynamic[m]``, ``num_points[m]``
    (over the whole sequence), ``footprints[m]`` (world x-y polygon, or None where the key is
    dynamic or too sparse) and ``z_ranges[m]``. Per observation ``r`` (an object seen in a scan):
    ``obs_object[r]`` (index m), ``obs_scan[r]`` (index into ``scan_ids``), ``obs_points[r]``,
    ``obs_area[r]`` (observed hull area, m^2).
    """

    scan_ids: tuple[str, ...]
    keys: Int[np.ndarray, " M"]
    dynamic: Bool[np.ndarray, " M"]
    num_points: Int[np.ndarray, " M"]
    footprints: tuple[Float[np.ndarray, "_ 2"] | None, ...]
    z_ranges: Float[np.ndarray, "M 2"]
    obs_object: Int[np.ndarray, " R"]
    obs_scan: Int[np.ndarray, " R"]
    obs_points: Int[np.ndarray, " R"]
    obs_area: Float[np.ndarray, " R"]
    _index: dict[int, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_index", {int(k): m for m, k in enumerate(self.keys)})

    def object_index(self, key: int) -> int | None:
        """Index m of a packed key, or None if the key never appears in the sequence."""
        return self._index.get(int(key))


def _reduce_voxels(
    codes: Int[np.ndarray, " U"],
    lo: Float[np.ndarray, "U 3"],
    hi: Float[np.ndarray, "U 3"],
    counts: Int[np.ndarray, " U"],
) -> tuple[
    Int[np.ndarray, " W"], Float[np.ndarray, "W 3"], Float[np.ndarray, "W 3"], Int[np.ndarray, " W"]
]:
    """Merge rows with equal voxel codes: min of ``lo``, max of ``hi``, sum of ``counts``."""
    order = np.argsort(codes, kind="stable")
    codes, lo, hi, counts = codes[order], lo[order], hi[order], counts[order]
    unique, start = np.unique(codes, return_index=True)
    return (
        unique,
        np.minimum.reduceat(lo, start, axis=0),
        np.maximum.reduceat(hi, start, axis=0),
        np.add.reduceat(counts, start),
    )


class _VoxelAccumulator:
    """One static key's voxels; new points wait in a buffer until it outgrows the table.

    Merging only when the buffer is as large as the table keeps the total sorting work
    O(n log n) over a sequence instead of one full merge per scan.
    """

    def __init__(self, voxel_size: float) -> None:
        self.voxel_size = voxel_size
        self.codes = np.zeros(0, dtype=np.int64)
        self.lo = np.zeros((0, 3))
        self.hi = np.zeros((0, 3))
        self.counts = np.zeros(0, dtype=np.int64)
        self.pending: list[np.ndarray] = []
        self.pending_size = 0

    def add(self, xyz: Float[np.ndarray, "N 3"]) -> None:
        self.pending.append(xyz)
        self.pending_size += len(xyz)
        if self.pending_size > max(len(self.codes), 4096):
            self.flush()

    def flush(self) -> None:
        if not self.pending:
            return
        xyz = np.concatenate(self.pending)
        self.pending, self.pending_size = [], 0
        cells = np.floor(xyz / self.voxel_size).astype(np.int64) + _OFFSET
        codes = (cells[:, 0] << 42) | (cells[:, 1] << 21) | cells[:, 2]
        self.codes, self.lo, self.hi, self.counts = _reduce_voxels(
            np.concatenate([self.codes, codes]),
            np.concatenate([self.lo, xyz]),
            np.concatenate([self.hi, xyz]),
            np.concatenate([self.counts, np.ones(len(xyz), dtype=np.int64)]),
        )


def _keep_clusters(
    labels: Int[np.ndarray, " N"], weights: Float[np.ndarray, " N"], fraction: float
) -> Bool[np.ndarray, " N"]:
    """The heaviest cluster and every cluster with at least ``fraction`` of the total weight."""
    cluster_weight = np.bincount(labels, weights=weights)
    keep = cluster_weight >= fraction * cluster_weight.sum()
    return (keep | (cluster_weight == cluster_weight.max()))[labels]


def _components(xyz: Float[np.ndarray, "N 3"], radius: float) -> Int[np.ndarray, " N"]:
    """Single-linkage cluster label of each point at ``radius``."""
    n = len(xyz)
    pairs = cKDTree(xyz).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def inlier_mask(xyz: Float[np.ndarray, "N 3"], config: CompletionConfig) -> Bool[np.ndarray, " N"]:
    """One object's points in one scan without stray clusters (§2.8 step 5).

    Single-linkage clusters at ``config.cluster_radius``; a cluster survives if it is the largest
    or holds at least ``config.min_cluster_fraction`` of the points. Rigid motions do not change
    the result, so the loader (scan frame) and the aggregation (world frame) agree.
    """
    if len(xyz) < 2:
        return np.ones(len(xyz), dtype=bool)
    labels = _components(xyz, config.cluster_radius)
    return _keep_clusters(labels, np.ones(len(xyz)), config.min_cluster_fraction)


def _reuse_mask(voxels: _VoxelAccumulator, config: CompletionConfig) -> Bool[np.ndarray, " U"]:
    """Drop far-off voxel groups: an instance id reused for another object (SKA#130).

    Voxels are linked through touching cells of a coarse ``reuse_cell`` grid (26-neighbourhood),
    so the parts of one vehicle always stay together; groups keep by the cluster rule, weighted
    by point counts.
    """
    cells = np.floor(0.5 * (voxels.lo + voxels.hi) / config.reuse_cell)
    unique, inverse = np.unique(cells, axis=0, return_inverse=True)
    labels = _components(unique, 1.75)[inverse.ravel()]  # sqrt(3) < 1.75: diagonal neighbours
    return _keep_clusters(labels, voxels.counts.astype(np.float64), config.min_cluster_fraction)


def _footprint(
    voxels: _VoxelAccumulator, config: CompletionConfig
) -> tuple[Float[np.ndarray, "V 2"], Float[np.ndarray, " 2"]]:
    """World x-y footprint and z range of a cleaned static key (§2.8 step 6)."""
    keep = _reuse_mask(voxels, config)
    lo, hi = voxels.lo[keep], voxels.hi[keep]
    corners = np.concatenate(
        [lo[:, :2], hi[:, :2], np.stack([lo[:, 0], hi[:, 1]], 1), np.stack([hi[:, 0], lo[:, 1]], 1)]
    )
    polygon = convex_hull(corners)
    if config.footprint == "rect":
        polygon = bev_corners(min_area_rect(polygon)[None])[0]
    z_centres = 0.5 * (lo[:, 2] + hi[:, 2])
    z_range = np.percentile(z_centres, list(config.z_percentiles))
    return polygon, np.asarray(z_range, dtype=np.float64)


@dataclass
class _KeyState:
    """Running state of one key while the sequence streams."""

    voxels: _VoxelAccumulator | None
    dynamic: bool = False
    num_points: int = 0


def _hull_area(xy: Float[np.ndarray, "N 2"]) -> float:
    """Area of the convex hull (0 for degenerate sets); Qhull directly, as this runs per object
    and scan (`convex_hull` would first sort out duplicate points)."""
    if len(xy) < 3:
        return 0.0
    try:
        return float(ConvexHull(xy).volume)  # a 2D hull's "volume" is its area
    except QhullError:
        return 0.0


def build_completion(
    seq_dir: Path,
    scan_ids: list[str],
    poses: Float[np.ndarray, "S 4 4"],
    config: CompletionConfig,
) -> SequenceCompletion:
    """Stream the labelled scans of a sequence once and aggregate every static key (§2.8)."""
    states: dict[int, _KeyState] = {}
    observations: list[tuple[int, int, int, float]] = []  # (key, scan index, points, area)
    # A first aggregation takes ~1 s per 50 scans; say so on a terminal (disable=None: only there).
    scans = tqdm(scan_ids, desc=f"aggregating {seq_dir.name}", unit="scan", disable=None)
    for s, scan_id in enumerate(scans):
        points, labels = read_scan(seq_dir, scan_id)
        assert labels is not None  # read_scan(labelled=True) always returns labels
        keys, moving = vehicle_keys(labels)
        selected = keys >= 0
        keys, moving = keys[selected], moving[selected]
        xyz = transform_points(poses[s], points[selected, :3].astype(np.float64))
        for key, rows in group_rows(keys):
            state = states.setdefault(key, _KeyState(_VoxelAccumulator(config.voxel_size)))
            state.num_points += len(rows)
            state.dynamic |= bool(moving[rows].any())
            if state.dynamic:
                state.voxels = None  # never aggregated; free its voxels
            inliers = xyz[rows][inlier_mask(xyz[rows], config)]
            if state.voxels is not None:
                state.voxels.add(inliers)
            observations.append((key, s, len(rows), _hull_area(inliers[:, :2])))
    return _finish(scan_ids, states, observations, config)


def _finish(
    scan_ids: list[str],
    states: dict[int, _KeyState],
    observations: list[tuple[int, int, int, float]],
    config: CompletionConfig,
) -> SequenceCompletion:
    """Footprints of the static keys, packed with the observation table."""
    keys = sorted(states)
    footprints: list[np.ndarray | None] = []
    z_ranges = np.full((len(keys), 2), np.nan)
    for m, key in enumerate(keys):
        state = states[key]
        if state.dynamic or state.voxels is None or state.num_points < config.min_points:
            footprints.append(None)
            continue
        state.voxels.flush()
        polygon, z_ranges[m] = _footprint(state.voxels, config)
        footprints.append(polygon if len(polygon) >= 3 else None)  # collinear: no area
    index = {key: m for m, key in enumerate(keys)}
    obs = np.array([(index[k], s, n) for k, s, n, _ in observations], dtype=np.int64)
    obs = obs.reshape(-1, 3)
    return SequenceCompletion(
        scan_ids=tuple(scan_ids),
        keys=np.array(keys, dtype=np.int64),
        dynamic=np.array([states[k].dynamic for k in keys], dtype=bool),
        num_points=np.array([states[k].num_points for k in keys], dtype=np.int64),
        footprints=tuple(footprints),
        z_ranges=z_ranges,
        obs_object=obs[:, 0],
        obs_scan=obs[:, 1],
        obs_points=obs[:, 2],
        obs_area=np.array([a for *_, a in observations], dtype=np.float64),
    )
