"""KITTI label lines, camera <-> LiDAR boxes and result-file writing (formats.md §1.3, §1.5)."""

import math
from pathlib import Path

import numpy as np
import pytest

from cowin.data.calib import KittiCalib
from cowin.data.kitti_label import (
    DONT_CARE,
    KittiObject,
    camera_box_corners,
    kitti_object_to_lidar_box,
    lidar_box_to_kitti_object,
    read_label_file,
    write_label_file,
)
from cowin.errors import DataFormatError
from cowin.geometry import box_corners_3d

# LiDAR -> camera: cam x = -lidar y, cam y = -lidar z, cam z = lidar x (no offset, R0 = I).
AXIS_SWAP = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0]])
P2_KITTI = np.array(  # KITTI's typical image_2 projection (000008's P2, rounded)
    [
        [721.5377, 0.0, 609.5593, 44.85728],
        [0.0, 721.5377, 172.854, 0.2163791],
        [0.0, 0.0, 1.0, 0.002745884],
    ]
)


def swap_calib() -> KittiCalib:
    return KittiCalib(P2=P2_KITTI, R0_rect=np.eye(3), Tr_velo_to_cam=AXIS_SWAP)


def car(location: tuple[float, float, float], ry: float, score: float | None = None) -> KittiObject:
    return KittiObject(
        type="Car",
        truncated=0.0,
        occluded=0,
        alpha=0.0,
        bbox=np.array([1.0, 2.0, 30.0, 40.0]),
        dimensions=np.array([1.5, 1.6, 4.0]),
        location=np.array(location),
        rotation_y=ry,
        score=score,
    )


def kitti_root(real_data: Path) -> Path:
    return real_data / "kitti" / "training"


def test_camera_to_lidar_hand_computed() -> None:
    # Bottom centre (1, 2, 10) in camera = (10, -1, -2) in LiDAR; centre 0.75 m higher; ry = 0 faces
    # camera +x = LiDAR -y, i.e. yaw -pi/2.
    box = kitti_object_to_lidar_box(car((1.0, 2.0, 10.0), 0.0), swap_calib())
    np.testing.assert_allclose(box, [10.0, -1.0, -1.25, 4.0, 1.6, 1.5, -math.pi / 2], atol=1e-12)


def test_yaw_wraps_into_range() -> None:
    box = kitti_object_to_lidar_box(car((0.0, 1.0, 10.0), -math.pi / 2 - 0.3), swap_calib())
    assert -math.pi <= box[6] < math.pi
    assert box[6] == pytest.approx(0.3)


def test_lidar_corners_match_camera_corners() -> None:
    # With an exact axis swap (no tilt) the LiDAR box and the camera box are the same solid.
    obj = car((3.0, 1.7, 20.0), 0.7)
    calib = swap_calib()
    lidar = box_corners_3d(kitti_object_to_lidar_box(obj, calib)[None])[0]
    camera = camera_box_corners(obj)
    to_camera = calib.lidar_to_rect(lidar)
    assert np.allclose(np.sort(to_camera, axis=0), np.sort(camera, axis=0), atol=1e-9)


def test_real_round_trip_camera_lidar_camera(real_data: Path) -> None:
    root = kitti_root(real_data)
    for label in sorted((root / "label_2").glob("*.txt")):
        calib = KittiCalib.from_file(root / "calib" / label.name)
        for obj in read_label_file(label):
            if obj.type == DONT_CARE:
                continue
            back = lidar_box_to_kitti_object(kitti_object_to_lidar_box(obj, calib), calib, obj.type)
            np.testing.assert_allclose(back.location, obj.location, atol=1e-9)
            np.testing.assert_allclose(back.dimensions, obj.dimensions, atol=1e-12)
            assert math.cos(back.rotation_y - obj.rotation_y) == pytest.approx(1.0)
            # The labels' own alpha agrees with alpha = ry - atan2(x, z) to 0.033 rad on these
            # samples (KITTI's derivation is undocumented); 0.05 still catches sign or pi/2 slips.
            assert abs(math.remainder(back.alpha - obj.alpha, 2 * math.pi)) < 0.05


def test_real_label_lines_round_trip(real_data: Path) -> None:
    root = kitti_root(real_data)
    for label in sorted((root / "label_2").glob("*.txt")):
        lines = [line for line in label.read_text().splitlines() if line.strip()]
        for number, line in enumerate(lines, start=1):
            obj = KittiObject.from_line(line, label, number)
            again = KittiObject.from_line(obj.to_line(), label, number)
            assert again.to_line() == obj.to_line()
            if obj.type != DONT_CARE:  # DontCare rows write -1 as "-1"; we write "-1.00"
                assert obj.to_line() == line.strip()


def test_result_file_writing(tmp_path: Path) -> None:
    calib = swap_calib()
    boxes = np.array(
        [
            [12.0, 3.0, -0.8, 4.2, 1.8, 1.5, 0.3],
            [25.0, -6.0, -0.7, 3.9, 1.7, 1.6, 2.5],
            [6.0, 4.0, -0.9, 4.0, 1.7, 1.5, -1.2],
        ]
    )
    objects = [
        lidar_box_to_kitti_object(b, calib, "Car", score=0.9 - 0.1 * i) for i, b in enumerate(boxes)
    ]
    path = tmp_path / "000001.txt"
    write_label_file(path, objects)
    assert all(len(line.split()) == 16 for line in path.read_text().splitlines())
    read = read_label_file(path)
    assert [obj.score for obj in read] == pytest.approx([0.9, 0.8, 0.7])
    for obj, box in zip(read, boxes, strict=True):
        left, top, right, bottom = obj.bbox
        assert 0 <= left < right <= 1241 and 0 <= top < bottom <= 374
        uv, _ = calib.lidar_to_image(box[None, :3])
        assert left <= uv[0, 0] <= right and top <= uv[0, 1] <= bottom
        x, _, z = obj.location
        # 4 decimals in result files: alpha, ry and atan2(x, z) each within about 1e-4.
        error = math.remainder(obj.alpha - obj.rotation_y + math.atan2(x, z), 2 * math.pi)
        assert abs(error) < 3e-4
        np.testing.assert_allclose(kitti_object_to_lidar_box(obj, calib), box, atol=2e-4)


def test_box_partly_behind_camera_is_clipped() -> None:
    obj = lidar_box_to_kitti_object(
        np.array([0.5, 0.0, -1.0, 4.0, 1.8, 1.5, 0.0]), swap_calib(), "Car", score=0.5
    )
    assert np.all(obj.bbox >= 0) and obj.bbox[2] <= 1241 and obj.bbox[3] <= 374


def test_unknown_class_for_writing() -> None:
    with pytest.raises(ValueError, match="not a KITTI type"):
        lidar_box_to_kitti_object(np.zeros(7) + 1, swap_calib(), "vehicle")


GOOD = "Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57"


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        (GOOD.rsplit(" ", 1)[0], "expected 15 or 16 fields, got 14"),
        (GOOD + " 0.5 0.5", "expected 15 or 16 fields, got 17"),
        (GOOD.replace("387.63", "abc"), "not a number"),
        (GOOD.replace("Car", "Boat"), "unknown object type 'Boat'"),
        (GOOD.replace("58.49", "nan"), "NaN or infinite"),
        (GOOD.replace(" 0 1.85", " 0.5 1.85"), "occluded must be an integer"),
    ],
)
def test_bad_label_lines(tmp_path: Path, line: str, problem: str) -> None:
    path = tmp_path / "label.txt"
    path.write_text(GOOD + "\n" + line + "\n")
    with pytest.raises(DataFormatError, match=problem) as err:
        read_label_file(path)
    assert str(err.value).startswith(f"{path}: line 2:")
    assert "\n" not in str(err.value)


def test_missing_label_file(tmp_path: Path) -> None:
    with pytest.raises(DataFormatError, match="label file not found"):
        read_label_file(tmp_path / "none.txt")


def test_label_file_that_is_not_text(tmp_path: Path) -> None:
    path = tmp_path / "label.txt"
    path.write_bytes(b"\xff\xfe\x00 1 2\n")  # not UTF-8: a DataFormatError naming the file
    with pytest.raises(DataFormatError, match="line 1: expected 15 or 16 fields, got 3") as err:
        read_label_file(path)
    assert str(err.value).startswith(f"{path}: ")


def test_score_field_is_parsed(tmp_path: Path) -> None:
    obj = KittiObject.from_line(GOOD + " 0.25", tmp_path / "r.txt", 1)
    assert obj.score == 0.25
    again = KittiObject.from_line(obj.to_line(), tmp_path / "r.txt", 1)
    assert again.score == 0.25 and again.location.tolist() == obj.location.tolist()
