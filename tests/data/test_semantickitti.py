"""SemanticKITTI files and loader: writer/reader round trips, bad input, the genuine samples."""

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from shapely.geometry import Polygon

from cowin.conventions import join_semantickitti_label, split_semantickitti_label
from cowin.data.semantickitti import (
    SemanticKittiDataset,
    lidar_poses,
    load_semantickitti_frame,
    read_calib,
    read_label_file,
    read_poses,
    write_calib,
    write_label_file,
    write_poses,
)
from cowin.data.semantickitti_io import camera_poses, read_scan, vehicle_keys, write_scan
from cowin.errors import ConfigError, DataFormatError


def _rigid(yaw: float, t: tuple[float, float, float]) -> np.ndarray:
    pose = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    pose[:2, :2] = [[c, -s], [s, c]]
    pose[:3, 3] = t
    return pose


# A Velodyne -> camera transform shaped like KITTI's (axes permuted, small offset).
TR = np.array([[0.0, -1, 0, 0.01], [0, 0, -1, -0.05], [1, 0, 0, -0.3], [0, 0, 0, 1]])


def _tiny_sequence(root: Path, num_scans: int = 2, num_points: int = 20) -> Path:
    seq = root / "sequences" / "00"
    rng = np.random.default_rng(1)
    for i in range(num_scans):
        points = rng.uniform(-5, 5, (num_points, 4)).astype(np.float32)
        labels = join_semantickitti_label(np.full(num_points, 40), np.zeros(num_points, np.int64))
        write_scan(seq, f"{i:06d}", points, labels)
    poses = np.stack([_rigid(0.1 * i, (i, 0, 0)) for i in range(num_scans)])
    write_poses(seq / "poses.txt", camera_poses(poses, TR))
    write_calib(seq / "calib.txt", {"P0": np.eye(4), "Tr": TR})
    return seq


# -- readers and writers ---------------------------------------------------------------------


def test_label_round_trip_and_split(tmp_path: Path, rng: np.random.Generator) -> None:
    semantic = rng.integers(0, 260, 50)
    instance = rng.integers(0, 65536, 50)
    labels = join_semantickitti_label(semantic, instance)
    write_label_file(tmp_path / "a.label", labels)
    back = read_label_file(tmp_path / "a.label", 50)
    np.testing.assert_array_equal(back, labels)
    s, i = split_semantickitti_label(back)
    np.testing.assert_array_equal(s, semantic)
    np.testing.assert_array_equal(i, instance)


def test_label_length_mismatch_is_one_line_error(tmp_path: Path) -> None:
    write_label_file(tmp_path / "a.label", np.zeros(7, dtype=np.uint32))
    with pytest.raises(DataFormatError) as err:
        read_label_file(tmp_path / "a.label", 9)
    message = str(err.value)
    assert "a.label" in message and "7" in message and "9" in message and "\n" not in message


def test_poses_and_calib_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    poses = np.stack([_rigid(rng.uniform(-3, 3), tuple(rng.normal(size=3))) for _ in range(4)])
    write_poses(tmp_path / "poses.txt", poses)
    np.testing.assert_allclose(read_poses(tmp_path / "poses.txt"), poses, atol=1e-11)
    calib = {"P0": np.eye(4), "P2": _rigid(0.2, (1, 2, 3)), "Tr": TR}
    write_calib(tmp_path / "calib.txt", calib)
    back = read_calib(tmp_path / "calib.txt")
    assert set(back) == set(calib)
    for key, matrix in calib.items():
        np.testing.assert_allclose(back[key], matrix, atol=1e-12)


def test_lidar_poses_map_into_scan_zero_lidar_frame() -> None:
    # A point fixed in the world seen from two LiDAR poses: T_i p_i must give the same world point.
    lidar = np.stack([np.eye(4), _rigid(0.3, (2.0, -1.0, 0.1))])
    recovered = lidar_poses(camera_poses(lidar, TR), TR)
    np.testing.assert_allclose(recovered, lidar, atol=1e-12)
    world = np.array([5.0, 1.0, 0.5, 1.0])
    in_scan1 = np.linalg.inv(lidar[1]) @ world
    # Camera pose applied to camera coordinates (KITTI convention) agrees with T_1 on LiDAR points.
    cam_pose = camera_poses(lidar, TR)[1]
    via_camera = np.linalg.inv(TR) @ cam_pose @ TR @ in_scan1
    np.testing.assert_allclose(via_camera, world, atol=1e-12)


def test_bad_pose_and_calib_lines(tmp_path: Path) -> None:
    (tmp_path / "poses.txt").write_text("1 0 0 0 0 1 0 0 0 0 1\n")
    with pytest.raises(DataFormatError, match="11 values, expected 12"):
        read_poses(tmp_path / "poses.txt")
    (tmp_path / "calib.txt").write_text("P0: " + " ".join(["1"] * 12) + "\n")
    with pytest.raises(DataFormatError, match="no 'Tr' line"):
        read_calib(tmp_path / "calib.txt")


# -- loader on small synthetic files -----------------------------------------------------------


def test_missing_poses_or_calib(tmp_path: Path) -> None:
    seq = _tiny_sequence(tmp_path)
    (seq / "poses.txt").unlink()
    with pytest.raises(DataFormatError, match=r"poses.txt: poses file not found"):
        load_semantickitti_frame(tmp_path, "00", "000000", cache_dir=tmp_path / "c")
    seq = _tiny_sequence(tmp_path / "b")
    (seq / "calib.txt").unlink()
    with pytest.raises(DataFormatError, match=r"calib.txt: calibration file not found"):
        load_semantickitti_frame(tmp_path / "b", "00", "000001", completion=False)


def test_frame_that_does_not_exist(tmp_path: Path) -> None:
    _tiny_sequence(tmp_path)
    with pytest.raises(DataFormatError, match=r"000007.bin: frame not found \(the sequence has 2"):
        load_semantickitti_frame(tmp_path, "00", "7", completion=False)
    with pytest.raises(DataFormatError, match="sequence folder not found"):
        load_semantickitti_frame(tmp_path, "05", "0", completion=False)


def test_label_shorter_than_scan_in_loader(tmp_path: Path) -> None:
    seq = _tiny_sequence(tmp_path)
    write_label_file(seq / "labels" / "000001.label", np.zeros(19, dtype=np.uint32))
    with pytest.raises(
        DataFormatError, match=r"000001\.label: 19 labels but the scan has 20 points"
    ):
        load_semantickitti_frame(tmp_path, "00", "000001", completion=False)


def test_bad_scan_files_in_loader(tmp_path: Path) -> None:
    seq = _tiny_sequence(tmp_path, num_scans=3)
    (seq / "labels" / "000002.label").unlink()
    with pytest.raises(DataFormatError, match=r"000002\.label: label file not found"):
        load_semantickitti_frame(tmp_path, "00", "2", completion=False)
    (seq / "velodyne" / "000001.bin").write_bytes(b"\x00" * 20)
    with pytest.raises(
        DataFormatError, match=r"000001\.bin: size 20 bytes is not a multiple of 16"
    ):
        load_semantickitti_frame(tmp_path, "00", "1", completion=False)
    write_poses(seq / "poses.txt", np.stack([np.eye(4)] * 2))
    with pytest.raises(DataFormatError, match="2 poses but the sequence has 3 scans"):
        load_semantickitti_frame(tmp_path, "00", "0", completion=False)


def test_frame_without_vehicles_and_pose(tmp_path: Path) -> None:
    _tiny_sequence(tmp_path)
    frame = load_semantickitti_frame(tmp_path, "00", "1", cache_dir=tmp_path / "cache")
    assert frame.frame_id == "000001" and frame.instances == () and len(frame.points) == 20
    assert frame.pose is not None
    np.testing.assert_allclose(frame.pose, _rigid(0.1, (1, 0, 0)), atol=1e-9)


def test_scans_of_a_partial_sequence_get_their_own_pose_line(tmp_path: Path) -> None:
    seq = _tiny_sequence(tmp_path, num_scans=4)  # poses.txt line i is the pose of scan i
    for scan in ("000000", "000001"):  # keep only scans 2 and 3 (the 4 pose lines stay)
        (seq / "velodyne" / f"{scan}.bin").unlink()
        (seq / "labels" / f"{scan}.label").unlink()
    frame = load_semantickitti_frame(tmp_path, "00", "3", cache_dir=tmp_path / "cache")
    np.testing.assert_allclose(frame.pose, _rigid(0.3, (3, 0, 0)), atol=1e-9)
    (seq / "velodyne" / "000009.bin").write_bytes(b"")
    with pytest.raises(
        DataFormatError, match=r"4 poses but the sequence has 3 scans, up to 000009"
    ):
        load_semantickitti_frame(tmp_path, "00", "3", completion=False)


def test_nan_points_dropped_with_labels(tmp_path: Path) -> None:
    seq = _tiny_sequence(tmp_path)
    points = np.zeros((3, 4), dtype=np.float32)
    points[1, 0] = np.nan
    labels = join_semantickitti_label(np.array([10, 40, 10]), np.array([5, 0, 5]))
    write_scan(seq, "000000", points, labels)
    with pytest.warns(UserWarning, match="dropped 1 points"):
        pts, lab = read_scan(seq, "000000")
    assert lab is not None and len(pts) == len(lab) == 2
    np.testing.assert_array_equal(lab & 0xFFFF, [10, 10])


def test_vehicle_keys_fold_moving_ids() -> None:
    labels = join_semantickitti_label(
        np.array([10, 252, 18, 258, 40, 10, 30]), np.array([3, 3, 3, 4, 9, 0, 2])
    )
    keys, moving = vehicle_keys(labels)
    np.testing.assert_array_equal(
        keys, [10 << 16 | 3, 10 << 16 | 3, 18 << 16 | 3, 18 << 16 | 4, -1, -1, -1]
    )
    np.testing.assert_array_equal(moving, [False, True, False, True, False, False, False])


def test_dataset_split(tmp_path: Path) -> None:
    seq = _tiny_sequence(tmp_path)
    seq.rename(seq.parent / "08")
    data = SemanticKittiDataset(tmp_path, "val", cache_dir=tmp_path / "cache")
    data.prepare()
    assert len(list((tmp_path / "cache").glob("08-*.npz"))) == 1
    assert len(data) == 2
    assert data[1].frame_id == "000001" and data[-1].sequence == "08"
    with pytest.raises(IndexError):
        data[2]
    with pytest.raises(DataFormatError, match="none of the train sequences"):
        SemanticKittiDataset(tmp_path, "train")
    with pytest.raises(ConfigError, match="unknown SemanticKITTI split"):
        SemanticKittiDataset(tmp_path, "training")


# -- the genuine samples -------------------------------------------------------------------------


def _real_frames(real_data: Path, cache: Path) -> list:
    root = real_data / "semantickitti"
    return [load_semantickitti_frame(root, "00", f"{i:06d}", cache_dir=cache) for i in range(3)]


def test_real_scans_have_13_cars_with_same_keys(real_data: Path, tmp_path: Path) -> None:
    frames = _real_frames(real_data, tmp_path)
    key_sets = [{inst.track_id for inst in f.instances} for f in frames]
    assert all(len(keys) == 13 for keys in key_sets)
    assert key_sets[0] == key_sets[1] == key_sets[2]
    assert all(inst.class_name == "Car" for f in frames for inst in f.instances)
    # point_indices are exactly the scan's points labelled with that key (independent recount).
    for frame in frames:
        labels = np.fromfile(frame.sources[1], dtype="<u4")
        for inst in frame.instances:
            instance_id = int(inst.track_id.split(":")[1])
            expected = np.flatnonzero(labels == (instance_id << 16 | 10))
            np.testing.assert_array_equal(inst.point_indices, expected)
    assert not any(str(p).startswith(str(real_data)) for p in tmp_path.rglob("*"))


def test_real_complete_footprints_cover_observed(real_data: Path, tmp_path: Path) -> None:
    frames = _real_frames(real_data, tmp_path)
    complete = 0
    for frame in frames:
        for inst in frame.instances:
            if inst.footprint_kind != "complete":
                continue
            complete += 1
            observed, full = Polygon(inst.observed_footprint), Polygon(inst.footprint)
            assert full.is_valid and full.area > 0
            # Residue only from projecting a 3D object through the scans' small roll/pitch.
            assert observed.difference(full).area <= max(0.01, 0.005 * observed.area)
            visibility = inst.visibility
            assert visibility is not None and 0 < visibility <= 1.01
    assert complete >= 30  # every car but the 27-point one (car:217) in all three scans


def test_real_poses_register_scans(real_data: Path) -> None:
    seq = real_data / "semantickitti" / "sequences" / "00"
    poses = lidar_poses(read_poses(seq / "poses.txt"), read_calib(seq / "calib.txt")["Tr"])
    scan0, labels0 = read_scan(seq, "000000")
    tree_all = cKDTree(scan0[:, :3])
    tree_cars = cKDTree(scan0[(labels0 & 0xFFFF) == 10, :3])
    for j, forward in ((1, 0.86), (2, 1.72)):  # the car drives ~0.86 m per scan (camera z)
        scan, labels = read_scan(seq, f"{j:06d}")
        relative = np.linalg.inv(poses[0]) @ poses[j]
        assert relative[0, 3] == pytest.approx(forward, abs=0.01)  # LiDAR x is forward
        mapped = scan[:, :3] @ relative[:3, :3].T + relative[:3, 3]
        assert np.median(tree_all.query(mapped[::10])[0]) < 0.15  # the README: 7-10 cm
        cars = (labels & 0xFFFF) == 10  # parked cars: registered, they overlap; raw, they shift
        registered = np.median(tree_cars.query(mapped[cars])[0])
        unregistered = np.median(tree_cars.query(scan[cars, :3])[0])
        assert registered < 0.25 and unregistered > 3 * registered


def test_real_label_split_join_round_trip(real_data: Path) -> None:
    path = real_data / "semantickitti" / "sequences" / "00" / "labels" / "000000.label"
    labels = read_label_file(path, path.stat().st_size // 4)
    np.testing.assert_array_equal(
        join_semantickitti_label(*split_semantickitti_label(labels)), labels
    )
