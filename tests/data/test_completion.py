"""Complete footprints of static vehicles (formats.md §2.8) and their on-disk cache, on small
synthetic sequences written here: a car whose halves are seen from two poses, a moving car, a
sparse car, stray points, a reused id."""

from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon, box
from shapely.ops import unary_union

import cowin.data.completion_cache as cache_module
from cowin.conventions import join_semantickitti_label
from cowin.data.completion import CompletionConfig, _VoxelAccumulator, inlier_mask
from cowin.data.completion_cache import completion_table, load_completion
from cowin.data.semantickitti import (
    SemanticKittiDataset,
    load_semantickitti_frame,
    write_calib,
    write_poses,
)
from cowin.data.semantickitti_io import camera_poses, transform_points, write_scan
from cowin.errors import CowinDataWarning

TR = np.array([[0.0, -1, 0, 0.01], [0, 0, -1, -0.05], [1, 0, 0, -0.3], [0, 0, 0, 1]])
POSES = np.stack([np.eye(4), np.eye(4), np.eye(4)])
POSES[1, :2, :2] = [[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]]
POSES[1, :3, 3] = [20.0, 3.0, 0.0]
POSES[2, :3, 3] = [-100.0, 0.0, 0.0]
CAR = box(8.0, -1.0, 12.0, 1.0)  # the parked car's world footprint, 8 m^2


def _outline(x0: float, y0: float, x1: float, y1: float, step: float = 0.05) -> np.ndarray:
    """Points on a rectangle's perimeter at heights 0.3..1.5 m (a car's sides, seen by a LiDAR)."""
    xs, ys = np.arange(x0, x1 + 1e-9, step), np.arange(y0, y1 + 1e-9, step)
    ring = np.concatenate(
        [
            np.stack([xs, np.full_like(xs, y0)], 1),
            np.stack([xs, np.full_like(xs, y1)], 1),
            np.stack([np.full_like(ys, x0), ys], 1),
            np.stack([np.full_like(ys, x1), ys], 1),
        ]
    )
    heights = np.arange(0.3, 1.51, 0.3)
    return np.concatenate([np.c_[ring, np.full(len(ring), z)] for z in heights])


def _labelled(world: np.ndarray, semantic: int, instance: int) -> tuple[np.ndarray, np.ndarray]:
    n = len(world)
    return world, join_semantickitti_label(np.full(n, semantic), np.full(n, instance))


def _write(root: Path, scans: list[list[tuple[np.ndarray, np.ndarray]]]) -> Path:
    """Write scans given as world-frame labelled parts; each scan gets ground points too."""
    seq = root / "sequences" / "00"
    rng = np.random.default_rng(0)
    for i, parts in enumerate(scans):
        ground = np.c_[rng.uniform(-30, 30, (200, 2)), np.zeros(200)] + POSES[i, :3, 3]
        parts = [*parts, _labelled(ground, 40, 0)]
        world = np.concatenate([p for p, _ in parts])
        labels = np.concatenate([lab for _, lab in parts])
        xyz = transform_points(np.linalg.inv(POSES[i]), world)
        points = np.c_[xyz, np.zeros(len(xyz))].astype(np.float32)
        write_scan(seq, f"{i:06d}", points, labels)
    write_poses(seq / "poses.txt", camera_poses(POSES[: len(scans)], TR))
    write_calib(seq / "calib.txt", {"P0": np.eye(4), "Tr": TR})
    return seq


def _two_halves(extra: tuple = ()) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """Scan 0 sees the car's rear half (x <= 10), scan 1 its front half; scan 2 not at all."""
    rear, front = _outline(8.0, -1.0, 10.0, 1.0), _outline(10.0, -1.0, 12.0, 1.0)
    return [[_labelled(rear, 10, 7), *extra], [_labelled(front, 10, 7)], []]


def _world(polygon: np.ndarray, pose: np.ndarray) -> Polygon:
    return Polygon(transform_points(pose, np.c_[polygon, np.zeros(len(polygon))])[:, :2])


def test_static_car_seen_from_two_poses_gets_the_union(tmp_path: Path) -> None:
    _write(tmp_path, _two_halves())
    frames = [load_semantickitti_frame(tmp_path, "00", str(i), cache_dir=tmp_path) for i in (0, 1)]
    observed_world = []
    for frame, pose in zip(frames, POSES, strict=False):
        (inst,) = frame.instances
        assert inst.footprint_kind == "complete" and inst.track_id == "car:7"
        complete = _world(inst.footprint, pose)  # back into the world: the full car
        assert complete.symmetric_difference(CAR).area < 0.02
        observed = _world(inst.observed_footprint, pose)
        assert observed.area == pytest.approx(4.0, abs=0.01)  # one half
        assert observed.difference(complete).area < 1e-9
        assert inst.visibility == pytest.approx(0.5, abs=0.01)
        np.testing.assert_allclose(inst.box[[3, 4, 5]], [4.0, 2.0, 1.2], atol=0.01)
        observed_world.append(observed)
    union_hull = unary_union(observed_world).convex_hull
    assert union_hull.symmetric_difference(complete).area < 0.02
    # Frame 1's LiDAR is turned by 0.5 rad, so the car's heading there is -0.5 (mod pi).
    yaw = frames[1].instances[0].box[6]
    assert np.isclose(np.mod(yaw + 0.5 + np.pi / 2, np.pi), np.pi / 2, atol=0.01)


def test_completion_table_ratios(tmp_path: Path) -> None:
    _write(tmp_path, _two_halves())
    rows = completion_table(tmp_path, "00", cache_dir=tmp_path)
    assert [(r.key, r.scan) for r in rows] == [("car:7", "000000"), ("car:7", "000001")]
    for row in rows:
        assert row.complete_area == pytest.approx(8.0, abs=0.02)
        assert row.ratio == pytest.approx(0.5, abs=0.01)
        assert row.ratio == pytest.approx(row.observed_area / row.complete_area)


def test_moving_car_gets_no_complete_footprint(tmp_path: Path) -> None:
    scans = _two_halves()
    front = _outline(10.0, -1.0, 12.0, 1.0)
    scans[1] = [_labelled(front, 252, 7)]  # the same car, labelled moving in scan 1
    _write(tmp_path, scans)
    for i in (0, 1):
        frame = load_semantickitti_frame(tmp_path, "00", str(i), cache_dir=tmp_path)
        (inst,) = frame.instances
        assert inst.footprint_kind == "observed" and inst.visibility is None
        assert inst.class_name == "Car" and inst.track_id == "car:7"
        np.testing.assert_array_equal(inst.footprint, inst.observed_footprint)
    assert completion_table(tmp_path, "00", cache_dir=tmp_path) == []
    agg = load_completion(tmp_path, "00", cache_dir=tmp_path)
    assert agg.dynamic.tolist() == [True]


def test_sparse_car_stays_observed_and_min_points_filters(tmp_path: Path) -> None:
    few = np.array([[5.0, 5.0, 0.5], [5.5, 5.0, 0.5], [5.0, 5.8, 0.5], [5.2, 5.4, 1.0]])
    _write(tmp_path, [[_labelled(few, 18, 2)], [], []])
    frame = load_semantickitti_frame(tmp_path, "00", "0", cache_dir=tmp_path)
    (inst,) = frame.instances
    assert inst.class_name == "Truck" and inst.footprint_kind == "observed"  # 4 < 30 points
    assert (
        load_semantickitti_frame(tmp_path, "00", "0", min_points=5, completion=False).instances
        == ()
    )


def test_visibility_rule_and_amodal_option(tmp_path: Path) -> None:
    _write(tmp_path, _two_halves())
    assert load_semantickitti_frame(tmp_path, "00", "2", cache_dir=tmp_path).instances == ()
    # Scan 2's sensor is 110 m from the car: amodal keeps it only within range.
    far = load_semantickitti_frame(tmp_path, "00", "2", cache_dir=tmp_path, amodal=True)
    assert far.instances == ()
    near = load_semantickitti_frame(
        tmp_path, "00", "2", cache_dir=tmp_path, amodal=True, amodal_range=120.0
    )
    (inst,) = near.instances
    assert inst.footprint_kind == "complete" and inst.num_points == 0
    assert inst.observed_footprint is None
    assert _world(inst.footprint, POSES[2]).symmetric_difference(CAR).area < 0.02
    # Below min_points the rule drops the car; amodal keeps it, with its points.
    strict = load_semantickitti_frame(tmp_path, "00", "0", cache_dir=tmp_path, min_points=10**4)
    assert strict.instances == ()
    kept = load_semantickitti_frame(
        tmp_path, "00", "0", cache_dir=tmp_path, min_points=10**4, amodal=True
    )
    (inst,) = kept.instances
    assert inst.footprint_kind == "complete" and inst.num_points == len(_outline(8, -1, 10, 1))


def test_stray_points_and_reused_id_are_cleaned(tmp_path: Path) -> None:
    stray = np.array([[14.0, 4.0, 0.5], [14.1, 4.0, 0.5]])  # 2 mislabelled points, 3 m away
    scans = _two_halves(extra=(_labelled(stray, 10, 7),))
    reused = _outline(40.0, 20.0, 40.4, 20.4)[:60]  # id 7 given to something else, far away
    scans[2] = [_labelled(reused, 10, 7)]
    _write(tmp_path, scans)
    frame = load_semantickitti_frame(tmp_path, "00", "0", cache_dir=tmp_path)
    (inst,) = frame.instances
    assert inst.num_points == len(_outline(8.0, -1.0, 10.0, 1.0)) + 2  # labels are kept
    assert Polygon(inst.observed_footprint).area == pytest.approx(4.0, abs=0.01)
    assert Polygon(inst.footprint).symmetric_difference(CAR).area < 0.02


def test_dataset_frames_use_the_dataset_config(tmp_path: Path) -> None:
    stray = np.array([[14.0, 4.0, 0.5], [14.1, 4.0, 0.5]])
    _write(tmp_path, _two_halves(extra=(_labelled(stray, 10, 7),)))
    config = CompletionConfig(min_cluster_fraction=0.0)  # the stray points are kept
    direct = load_semantickitti_frame(tmp_path, "00", "0", cache_dir=tmp_path, config=config)
    (expected,) = direct.instances
    assert Polygon(expected.observed_footprint).area > 5.0
    (inst,) = SemanticKittiDataset(tmp_path, "train", cache_dir=tmp_path, config=config)[
        0
    ].instances
    assert np.allclose(inst.observed_footprint, expected.observed_footprint)
    assert np.allclose(inst.box, expected.box)


def test_rect_footprint_option(tmp_path: Path) -> None:
    _write(tmp_path, _two_halves())
    config = CompletionConfig(footprint="rect")
    frame = load_semantickitti_frame(tmp_path, "00", "0", cache_dir=tmp_path, config=config)
    (inst,) = frame.instances
    assert len(inst.footprint) == 4
    assert Polygon(inst.footprint).symmetric_difference(CAR).area < 0.02


def test_streamed_voxels_equal_one_shot(rng: np.random.Generator) -> None:
    xyz = rng.uniform(-2, 2, (20000, 3))
    streamed, one_shot = _VoxelAccumulator(0.1), _VoxelAccumulator(0.1)
    for chunk in np.array_split(xyz, 97):
        streamed.add(chunk)
    streamed.flush()
    one_shot.add(xyz)
    one_shot.flush()
    np.testing.assert_array_equal(streamed.codes, one_shot.codes)
    np.testing.assert_array_equal(streamed.counts, one_shot.counts)
    np.testing.assert_allclose(streamed.lo, one_shot.lo)
    np.testing.assert_allclose(streamed.hi, one_shot.hi)
    # Brute force: the voxel of each point, counted with np.unique over the integer cells.
    cells = np.unique(np.floor(xyz / 0.1).astype(np.int64), axis=0, return_counts=True)[1]
    np.testing.assert_array_equal(np.sort(streamed.counts), np.sort(cells))


def test_inlier_mask_is_rigid_invariant(rng: np.random.Generator) -> None:
    xyz = np.concatenate([rng.uniform(0, [2, 1, 1], (300, 3)), rng.normal(3, 0.05, (5, 3))])
    mask = inlier_mask(xyz, CompletionConfig())
    assert mask[:300].all() and not mask[300:].any()
    c, s = np.cos(1.0), np.sin(1.0)
    turned = xyz @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]).T + [100.0, -40.0, 2.0]
    np.testing.assert_array_equal(inlier_mask(turned, CompletionConfig()), mask)


# -- the cache ---------------------------------------------------------------------------------


def test_cache_reused_then_rebuilt_when_corrupt(tmp_path: Path, monkeypatch) -> None:
    _write(tmp_path / "data", _two_halves())
    cache = tmp_path / "cache"
    first = load_completion(tmp_path / "data", "00", cache_dir=cache)
    (path,) = cache.glob("00-*.npz")
    assert not list(cache.glob("*.tmp"))  # the atomic write left no temporary file

    def fail(*args, **kwargs):
        raise AssertionError("the cache should have been used")

    monkeypatch.setattr(cache_module, "build_completion", fail)
    second = load_completion(tmp_path / "data", "00", cache_dir=cache)
    np.testing.assert_array_equal(second.keys, first.keys)
    np.testing.assert_allclose(second.footprints[0], first.footprints[0])
    np.testing.assert_allclose(second.obs_area, first.obs_area)
    monkeypatch.undo()

    path.write_bytes(path.read_bytes()[:100])  # truncated
    with pytest.warns(CowinDataWarning, match="corrupt completion cache"):
        third = load_completion(tmp_path / "data", "00", cache_dir=cache)
    np.testing.assert_allclose(third.footprints[0], first.footprints[0])
    with path.open("wb") as handle:  # a valid .npz with the wrong content
        np.savez(handle, keys=np.arange(3))
    with pytest.warns(CowinDataWarning, match="missing arrays"):
        load_completion(tmp_path / "data", "00", cache_dir=cache)
    monkeypatch.setattr(cache_module, "build_completion", fail)
    load_completion(tmp_path / "data", "00", cache_dir=cache)  # the rebuilt file is valid


def test_changed_inputs_select_a_new_cache(tmp_path: Path) -> None:
    seq = _write(tmp_path / "data", _two_halves())
    cache = tmp_path / "cache"
    load_completion(tmp_path / "data", "00", cache_dir=cache)
    label = seq / "labels" / "000001.label"
    label.write_bytes(label.read_bytes()[:-4] + b"\x00\x00\x00\x00")  # last ground point relabelled
    load_completion(tmp_path / "data", "00", cache_dir=cache)
    load_completion(tmp_path / "data", "00", cache_dir=cache, config=CompletionConfig(min_points=5))
    assert len(list(cache.glob("00-*.npz"))) == 3


def test_default_cache_dir_is_outside_the_dataset(tmp_path: Path, monkeypatch) -> None:
    seq = _write(tmp_path / "data", _two_halves())
    monkeypatch.setenv("COWIN_CACHE", str(tmp_path / "env-cache"))
    before = sorted(seq.rglob("*"))
    load_semantickitti_frame(tmp_path / "data", "00", "0")
    assert sorted(seq.rglob("*")) == before
    assert len(list((tmp_path / "env-cache" / "semantickitti").glob("00-*.npz"))) == 1
