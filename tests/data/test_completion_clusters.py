"""The grid single-linkage clustering of `cowin.data.completion` (issue 11, item 5) against the
plain radius graph it replaced: a KD-tree's pairs within the radius, connected components, one
object at a time. Both must give the same clusters and the same inlier masks, on random clusters
with exact-radius distances, on a dense near car and on the genuine SemanticKITTI scans."""

from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from cowin.data.completion import (
    CompletionConfig,
    build_completion,
    cluster_labels,
    inlier_mask,
    inlier_masks,
)
from cowin.data.semantickitti_io import (
    group_rows,
    read_scan,
    scan_ids,
    vehicle_keys,
    write_scan,
)

CONFIG = CompletionConfig()


def reference_labels(xyz: np.ndarray, radius: float) -> np.ndarray:
    """The former implementation: every pair within ``radius``, then connected components."""
    n = len(xyz)
    pairs = cKDTree(xyz).query_pairs(radius, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def reference_inlier_mask(xyz: np.ndarray, config: CompletionConfig) -> np.ndarray:
    """The former `inlier_mask`, verbatim but for the clustering call."""
    if len(xyz) < 2:
        return np.ones(len(xyz), dtype=bool)
    labels = reference_labels(xyz, config.cluster_radius)
    cluster_weight = np.bincount(labels, weights=np.ones(len(xyz)))
    keep = cluster_weight >= config.min_cluster_fraction * cluster_weight.sum()
    return (keep | (cluster_weight == cluster_weight.max()))[labels]


def assert_same_partition(labels: np.ndarray, expected: np.ndarray) -> None:
    """Equal up to renaming: each label of one maps to exactly one label of the other."""
    pairs = np.unique(np.c_[labels, expected], axis=0)
    assert len(pairs) == len(np.unique(labels)) == len(np.unique(expected))


def assert_matches_reference(xyz: np.ndarray, groups: np.ndarray, radius: float) -> None:
    labels = cluster_labels(xyz, groups, radius)
    assert labels.shape == (len(xyz),)
    for _, rows in group_rows(groups):
        assert_same_partition(labels[rows], reference_labels(xyz[rows], radius))
        assert len(np.intersect1d(labels[rows], np.delete(labels, rows))) == 0  # groups stay apart


def random_objects(rng: np.random.Generator, num_groups: int) -> tuple[np.ndarray, np.ndarray]:
    """Blobs of 1-400 points of random spread (some touching at about the radius), stray points,
    half of the cases snapped to a 1/8 m lattice, where many pairs lie exactly 0.5 m apart."""
    parts, groups = [], []
    for g in range(num_groups):
        for _ in range(rng.integers(1, 6)):
            n = int(rng.integers(1, 400))
            spread = rng.uniform(0.02, 0.6)
            parts.append(rng.normal(rng.uniform(-3, 3, 3), spread, (n, 3)))
            groups.append(np.full(n, g))
        strays = int(rng.integers(0, 6))
        parts.append(rng.uniform(-4, 4, (strays, 3)))
        groups.append(np.full(strays, g))
    xyz, group = np.concatenate(parts), np.concatenate(groups)
    if rng.random() < 0.5:
        xyz = np.round(xyz * 8) / 8
    return xyz + rng.uniform(-50, 50, 3) * (rng.random() < 0.5), group


@pytest.mark.parametrize("seed", range(24))
def test_random_clusters_match_the_radius_graph(seed: int) -> None:
    rng = np.random.default_rng(seed)
    xyz, groups = random_objects(rng, num_groups=int(rng.integers(1, 5)))
    assert_matches_reference(xyz, groups, 0.5)
    masks = inlier_masks(xyz, groups, CONFIG)
    for _, rows in group_rows(groups):
        np.testing.assert_array_equal(masks[rows], reference_inlier_mask(xyz[rows], CONFIG))
        np.testing.assert_array_equal(inlier_mask(xyz[rows], CONFIG), masks[rows])


def test_exact_radius_links_and_just_beyond_does_not() -> None:
    # 0.5 and 0.25 are exact in binary: these distances are exactly the radius.
    chain = np.array([[0.0, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0], [0.5, 0.5, 0.5]])
    assert len(np.unique(cluster_labels(chain, np.zeros(4, dtype=np.int64), 0.5))) == 1
    beyond = np.array([[0.0, 0, 0], [np.nextafter(0.5, 1.0), 0, 0]])
    assert len(np.unique(cluster_labels(beyond, np.zeros(2, dtype=np.int64), 0.5))) == 2
    # A lattice of exactly-radius steps, across many cell borders, is one cluster.
    lattice = np.stack(np.meshgrid(*[np.arange(6) * 0.5] * 3), -1).reshape(-1, 3)
    assert len(np.unique(cluster_labels(lattice, np.zeros(216, dtype=np.int64), 0.5))) == 1
    # Steps of (0.3, 0.4, 0): 0.5 m up to rounding, which the KD-tree decides for both.
    steps = np.arange(40)[:, None] * [0.3, 0.4, 0.0]
    steps = np.concatenate([steps, steps + np.array([0.4, -0.3, 0.0])])
    assert_matches_reference(steps, np.zeros(len(steps), dtype=np.int64), 0.5)


def test_empty_one_point_and_far_coordinates() -> None:
    empty = np.zeros((0, 3))
    assert cluster_labels(empty, np.zeros(0, dtype=np.int64), 0.5).shape == (0,)
    assert inlier_mask(empty, CONFIG).shape == (0,)
    np.testing.assert_array_equal(inlier_mask(np.ones((1, 3)), CONFIG), [True])
    # Beyond 2**31 cells the grid is not used: the radius graph itself, the same answer.
    far = np.array([[1e9, 0, 0], [1e9 + 0.4, 0, 0], [1e9 + 2, 0, 0]])
    assert_matches_reference(far, np.zeros(3, dtype=np.int64), 0.5)


def test_groups_never_link() -> None:
    xyz = np.zeros((4, 3))  # two objects on the very same spot
    labels = cluster_labels(xyz, np.array([0, 0, 1, 1]), 0.5)
    assert labels[0] == labels[1] and labels[2] == labels[3] and labels[0] != labels[2]


def test_dense_near_car_with_strays_just_beyond_the_radius(rng: np.random.Generator) -> None:
    """10,000 points on two sides of a car 5 m away (hundreds of neighbours each), a detached
    mirror 0.55 m off and mislabelled points at 0.45-0.6 m: the case the grid was made for."""
    side = np.c_[rng.uniform(0, 4.2, 6000), np.full(6000, 5.0), rng.uniform(0.2, 1.5, 6000)]
    rear = np.c_[np.full(4000, 4.2), rng.uniform(5, 6.8, 4000), rng.uniform(0.2, 1.5, 4000)]
    mirror = rng.normal([2.5, 4.45 - 0.55, 1.0], 0.02, (30, 3))
    strays = np.c_[rng.uniform(0, 4.2, 40), 5.0 - rng.uniform(0.45, 0.6, 40), np.full(40, 1.0)]
    xyz = np.concatenate([side, rear, mirror, strays]) + rng.normal(0, 0.02, (10070, 3))
    groups = np.zeros(len(xyz), dtype=np.int64)
    assert_matches_reference(xyz, groups, 0.5)
    np.testing.assert_array_equal(
        inlier_masks(xyz, groups, CONFIG), reference_inlier_mask(xyz, CONFIG)
    )


def test_genuine_scans_match_the_reference(real_data: Path) -> None:
    seq_dir = real_data / "semantickitti" / "sequences" / "00"
    for scan in scan_ids(seq_dir):
        points, labels = read_scan(seq_dir, scan)
        keys, _ = vehicle_keys(labels)
        rows = np.flatnonzero(keys >= 0)
        xyz = points[rows, :3].astype(np.float64)
        groups = np.unique(keys[rows], return_inverse=True)[1].ravel()
        assert_matches_reference(xyz, groups, CONFIG.cluster_radius)
        masks = inlier_masks(xyz, groups, CONFIG)
        for _, members in group_rows(groups):
            expected = reference_inlier_mask(xyz[members], CONFIG)
            np.testing.assert_array_equal(masks[members], expected)


def _tiny_sequence(root: Path) -> Path:
    seq = root / "sequences" / "00"
    car = np.c_[np.random.default_rng(0).uniform(0, 2, (50, 3)), np.zeros(50)]
    labels = (np.full(50, 7, dtype=np.uint32) << 16) | 10
    for i in range(3):
        write_scan(seq, f"{i:06d}", car.astype(np.float32), labels)
    return seq


def test_progress_bar_only_when_asked(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    seq = _tiny_sequence(tmp_path)
    poses = np.stack([np.eye(4)] * 3)
    ids = [f"{i:06d}" for i in range(3)]
    build_completion(seq, ids, poses, CONFIG, progress=False)
    assert capsys.readouterr().err == ""
    shown = build_completion(seq, ids, poses, CONFIG, progress=True)
    err = capsys.readouterr().err
    assert "aggregating 00" in err and "3/3" in err
    assert shown.footprints[0] is not None
