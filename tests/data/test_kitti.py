"""The KITTI loader and writer on the genuine samples and on synthetic frames (formats.md §1)."""

import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from cowin.data.calib import KittiCalib
from cowin.data.kitti import (
    VEHICLE_CLASS_MAP,
    KittiDataset,
    KittiObject,
    camera_fov_mask,
    load_kitti_frame,
    write_image_sets,
    write_kitti_sample,
)
from cowin.errors import CowinDataWarning, DataFormatError
from cowin.geometry import points_in_boxes

CARS_000008_LIDAR = [6035, 1900, 1041, 659, 55, 162]  # issue 2, item 10 (formats.md §1.5 boxes)
CARS_000008_CAMERA = [6237, 1940, 1041, 668, 53, 164]  # real/README.md: exact camera-frame boxes

AXIS_SWAP = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
P2 = np.array(
    [
        [721.5377, 0.0, 609.5593, 44.85728],
        [0.0, 721.5377, 172.854, 0.2163791],
        [0.0, 0.0, 1.0, 0.002745884],
    ]
)


def read_calib_matrices(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """R0_rect and Tr_velo_to_cam parsed here, independently of `KittiCalib`."""
    entries = dict(line.split(":", 1) for line in path.read_text().splitlines() if ":" in line)
    r0 = np.array(entries["R0_rect"].split(), dtype=float).reshape(3, 3)
    tr = np.array(entries["Tr_velo_to_cam"].split(), dtype=float).reshape(3, 4)
    return r0, tr


def test_real_000008_cars_and_points(real_data: Path) -> None:
    frame = load_kitti_frame(real_data / "kitti", "000008")
    cars = [inst for inst in frame.instances if inst.class_name == "Car"]
    assert [inst.num_points for inst in cars] == CARS_000008_LIDAR
    # The loader's fast points-in-boxes agrees with the reference implementation.
    reference = points_in_boxes(frame.points, frame.boxes)
    for inst, row in zip(frame.instances, reference, strict=True):
        np.testing.assert_array_equal(inst.point_indices, np.flatnonzero(row))
    assert [region.kind for region in frame.ignore_regions] == ["DontCare"] * 4
    np.testing.assert_allclose(frame.ignore_regions[0].bbox_2d, [800.38, 163.67, 825.45, 184.07])
    assert [inst.track_id for inst in cars] == ["0", "1", "2", "3", "4", "5"]
    assert all(inst.in_camera_fov and inst.footprint_kind == "complete" for inst in cars)
    assert cars[0].truncation == 0.88 and cars[0].occlusion == 3 and cars[0].alpha == -0.69
    assert frame.calib is not None and len(frame.sources) == 3
    assert frame.points.dtype == np.float32 and frame.points.shape[1] == 4


def test_real_000008_camera_frame_boxes(real_data: Path) -> None:
    """Exact camera boxes: points into camera rect, tested against the box rotated about y."""
    training = real_data / "kitti" / "training"
    r0, tr = read_calib_matrices(training / "calib" / "000008.txt")
    raw = np.fromfile(training / "velodyne" / "000008.bin", dtype="<f4").reshape(-1, 4)
    cam = (r0 @ (tr[:, :3] @ raw[:, :3].T.astype(float) + tr[:, 3:])).T  # (N, 3) rect frame
    counts = []
    for line in (training / "label_2" / "000008.txt").read_text().splitlines():
        f = line.split()
        if f[0] != "Car":
            continue
        h, w, length, x, y, z, ry = (float(v) for v in f[8:15])
        d = cam - [x, y, z]
        # Invert the devkit rotation x_c = x + cos*dx + sin*dz, z_c = z - sin*dx + cos*dz.
        along = math.cos(ry) * d[:, 0] - math.sin(ry) * d[:, 2]
        across = math.sin(ry) * d[:, 0] + math.cos(ry) * d[:, 2]
        inside = (np.abs(along) <= length / 2) & (np.abs(across) <= w / 2)
        counts.append(int(np.count_nonzero(inside & (d[:, 1] <= 0) & (d[:, 1] >= -h))))
    assert counts == CARS_000008_CAMERA


def test_real_class_maps(real_data: Path) -> None:
    frame = load_kitti_frame(real_data / "kitti", "000001")  # Truck, Car, Cyclist + DontCare
    assert [i.class_name for i in frame.instances] == ["Truck", "Car", "Cyclist"]
    vehicles = load_kitti_frame(real_data / "kitti", "000001", class_map=VEHICLE_CLASS_MAP)
    assert [i.class_name for i in vehicles.instances] == ["Truck", "Car"]
    merged = load_kitti_frame(real_data / "kitti", "000001", class_map={"Car": "vehicle"})
    assert [(i.class_name, i.track_id) for i in merged.instances] == [("vehicle", "1")]
    assert len(merged.ignore_regions) == 4


def test_real_dataset(real_data: Path, tmp_path: Path) -> None:
    root = tmp_path / "kitti"
    shutil.copytree(real_data / "kitti" / "training", root / "training")
    write_image_sets(root, {"train": ["000000", "000008"], "val": ["000001"]})
    dataset = KittiDataset(root, "train")
    assert len(dataset) == 2 and dataset.frame_ids == ["000000", "000008"]
    assert [i.class_name for i in dataset[0].instances] == ["Pedestrian"]
    assert dataset[1].frame_id == "000008"
    assert KittiDataset(root, frame_ids=["000001"])[0].frame_id == "000001"
    with pytest.raises(DataFormatError, match="split file for 'test' not found"):
        KittiDataset(root, "test")


def test_real_fov_flags(real_data: Path) -> None:
    frame = load_kitti_frame(real_data / "kitti", "000008")
    assert frame.calib is not None
    fov = camera_fov_mask(frame.points[:, :3], frame.calib)
    # A 360-degree scan; image_2 sees a ~90 degree wedge ahead: a minority, all with x > 0.
    assert 0.05 < fov.mean() < 0.5 and np.all(frame.points[fov, 0] > 0)
    for inst in frame.instances:  # labelled cars that are not truncated sit in the image
        assert inst.truncation is not None
        assert np.mean(fov[inst.point_indices]) > (0.9 if inst.truncation == 0 else 0.0)


def swap_calib() -> KittiCalib:
    return KittiCalib(P2=P2, R0_rect=np.eye(3), Tr_velo_to_cam=AXIS_SWAP)


def test_fov_mask_hand_cases() -> None:
    points = np.array(
        [[10.0, 0.0, 0.0], [-10.0, 0.0, 0.0], [10.0, 30.0, 0.0], [10.0, 0.0, 8.0], [0.0, 0.0, 0.0]]
    )
    # Ahead; behind; 72 deg left (outside the ~81 deg wide view); far above; at the camera.
    np.testing.assert_array_equal(camera_fov_mask(points, swap_calib()), [1, 0, 0, 0, 0])


def label(kind: str, location: tuple[float, float, float], ry: float = 0.0) -> KittiObject:
    return KittiObject(
        type=kind,
        truncated=0.0,
        occluded=0,
        alpha=0.0,
        bbox=np.array([10.0, 20.0, 50.0, 60.0]),
        dimensions=np.array([1.5, 1.6, 4.0]),
        location=np.array(location),
        rotation_y=ry,
    )


def synthetic_root(tmp_path: Path, rng: np.random.Generator) -> tuple[Path, np.ndarray]:
    points = np.concatenate(
        [
            rng.uniform([-40, -40, -2, 0], [40, 40, 1, 1], size=(5000, 4)),
            rng.uniform([8, 1, -1.99, 0], [12, 3, -0.51, 1], size=(300, 4)),  # inside the car below
        ]
    ).astype(np.float32)
    objects = [
        label("Car", (-2.0, 2.0, 10.0)),  # LiDAR box centre (10, 2, -1.25), yaw -pi/2
        label("DontCare", (-1000.0, -1000.0, -1000.0), -10.0),
        label("Pedestrian", (5.0, 1.5, 20.0), 1.0),
    ]
    write_kitti_sample(tmp_path, "000003", points, objects, swap_calib())
    return tmp_path, points


def test_synthetic_round_trip(tmp_path: Path, rng: np.random.Generator) -> None:
    root, points = synthetic_root(tmp_path, rng)
    frame = load_kitti_frame(root, "000003")
    np.testing.assert_array_equal(frame.points, points)
    car, person = frame.instances
    np.testing.assert_allclose(car.box, [10.0, 2.0, -1.25, 4.0, 1.6, 1.5, -math.pi / 2], atol=1e-9)
    # Brute force, the box being axis-aligned:
    # |x - 10| <= 0.8, |y - 2| <= 2, |z + 1.25| <= 0.75.
    p = points.astype(float)
    brute = np.abs(p[:, 0] - 10) <= 0.8
    brute &= (np.abs(p[:, 1] - 2) <= 2) & (np.abs(p[:, 2] + 1.25) <= 0.75)
    np.testing.assert_array_equal(car.point_indices, np.flatnonzero(brute))
    assert car.num_points > 60  # about 300 * 1.6 / 4 expected: the box is 1.6 m of the 4 m in x
    np.testing.assert_allclose(
        sorted(map(tuple, car.footprint)),
        [(9.2, 0.0), (9.2, 4.0), (10.8, 0.0), (10.8, 4.0)],
        atol=1e-9,
    )
    assert (car.track_id, person.track_id) == ("0", "2")
    assert [r.kind for r in frame.ignore_regions] == ["DontCare"]


def test_nan_points_dropped_with_count(tmp_path: Path, rng: np.random.Generator) -> None:
    root, points = synthetic_root(tmp_path, rng)
    points[[3, 7, 11], 1] = [np.nan, np.inf, -np.inf]
    write_kitti_sample(root, "000004", points, [], swap_calib())
    with pytest.warns(CowinDataWarning, match="dropped 3 points with NaN or Inf"):
        frame = load_kitti_frame(root, "000004")
    assert len(frame.points) == len(points) - 3


def one_line_error(err: pytest.ExceptionInfo[DataFormatError], path: Path, problem: str) -> None:
    message = str(err.value)
    assert message.startswith(str(path)) and problem in message and "\n" not in message


def test_bad_inputs(tmp_path: Path, rng: np.random.Generator) -> None:
    root, _ = synthetic_root(tmp_path, rng)
    training = root / "training"
    with pytest.raises(DataFormatError) as err:
        load_kitti_frame(root, "000009")
    one_line_error(err, training / "velodyne" / "000009.bin", "frame '000009' does not exist")

    with (training / "velodyne" / "000003.bin").open("ab") as file:
        file.write(b"\0" * 5)
    with pytest.raises(DataFormatError) as err:
        load_kitti_frame(root, "000003")
    one_line_error(err, training / "velodyne" / "000003.bin", "not a multiple of 16")


@pytest.mark.parametrize("missing", ["calib", "label_2"])
def test_missing_files(tmp_path: Path, rng: np.random.Generator, missing: str) -> None:
    root, _ = synthetic_root(tmp_path, rng)
    path = root / "training" / missing / "000003.txt"
    path.unlink()
    with pytest.raises(DataFormatError) as err:
        load_kitti_frame(root, "000003")
    one_line_error(err, path, "not found")


def test_bad_label_line_in_frame(tmp_path: Path, rng: np.random.Generator) -> None:
    root, _ = synthetic_root(tmp_path, rng)
    path = root / "training" / "label_2" / "000003.txt"
    path.write_text(path.read_text() + "Boat 0 0 0 1 2 3 4 1 1 1 0 0 5 0\n")
    with pytest.raises(DataFormatError) as err:
        load_kitti_frame(root, "000003")
    one_line_error(err, path, "line 4: unknown object type 'Boat'")


def test_testing_split_without_labels(tmp_path: Path, rng: np.random.Generator) -> None:
    points = rng.uniform(-5, 5, size=(100, 4)).astype(np.float32)
    write_kitti_sample(tmp_path, "000000", points, [], swap_calib(), split_dir="testing")
    (tmp_path / "testing" / "label_2" / "000000.txt").unlink()
    frame = load_kitti_frame(tmp_path, "000000", split_dir="testing")
    assert frame.instances == () and len(frame.sources) == 2
