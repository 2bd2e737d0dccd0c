"""Waymo v2 components checked against the official schema before any value is read (issue 12)."""

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from cowin.data.waymo import (
    BOX,
    CALIB,
    LASER,
    LIDAR_RETURN,
    TIMESTAMP,
    VEHICLE_POSE,
    LaserCalibration,
    load_waymo_frame,
)
from cowin.data.waymo_write import WaymoFrameRecord, points_to_range_image, write_segment
from cowin.errors import DataFormatError


@pytest.fixture
def segment(tmp_path: Path) -> Path:
    """A one-frame segment of two lasers (TOP with per-beam inclinations) and two boxes."""
    rng = np.random.default_rng(0)
    calibs, images = {}, {}
    for laser in (1, 2):
        extrinsic = np.eye(4)
        extrinsic[:3, 3] = (1.0 * laser, 0.0, 2.0)
        calibs[laser] = LaserCalibration(
            extrinsic=extrinsic, inclination_min=-0.3, inclination_max=0.05,
            inclinations=np.linspace(-0.3, 0.05, 8) if laser == 1 else None,
        )  # fmt: skip
        points = rng.uniform([-20, -20, -1, 0], [20, 20, 1, 1], (40, 4)).astype(np.float32)
        images[laser] = points_to_range_image(points, calibs[laser], 8, 32)
    record = WaymoFrameRecord(
        timestamp=1000, frame_pose=np.eye(4), range_images=images,
        top_pixel_pose=np.zeros((8, 32, 6), np.float32),
        boxes=np.array([[10.0, 2.0, 1.0, 4.5, 2.0, 1.6, 0.3], [-8.0, -3, 1, 0.8, 0.8, 1.8, 0.0]]),
        box_types=(1, 2), object_ids=("car-a", "ped-b"), num_points=(10, 3), difficulty=(0, 0),
    )  # fmt: skip
    write_segment(tmp_path, "segment", [record], calibs)
    return tmp_path


def _edit(root: Path, component: str, column: str, replace) -> Path:
    path = root / component / "segment.parquet"
    table = pq.read_table(path)
    index = table.column_names.index(column)
    pq.write_table(table.set_column(index, column, replace(table.column(index))), path)
    return path


def test_the_seed_loads(segment: Path) -> None:
    assert len(load_waymo_frame(segment, "0").instances) == 2


@pytest.mark.parametrize(
    ("component", "column", "replace", "problem"),
    [
        ("lidar", TIMESTAMP, lambda c: pa.array([str(v) for v in c.to_pylist()]),
         "column key.frame_timestamp_micros is string, the schema says int"),
        ("lidar", LASER, lambda c: pa.nulls(len(c), c.type), "key.laser_name holds 2 null"),
        ("lidar_calibration", f"{CALIB}.beam_inclination.min",
         lambda c: pa.nulls(len(c), c.type), "beam_inclination.min holds 2 null"),
        ("lidar_box", f"{BOX}.type", lambda c: pa.nulls(len(c), c.type), "type holds 2 null"),
        ("lidar", LIDAR_RETURN.format(1) + ".shape",
         lambda c: pa.array([[-8, 32, 4]] * len(c), pa.list_(pa.int32())), r"expected \(H, W"),
        ("lidar", LIDAR_RETURN.format(1) + ".shape",
         lambda c: pa.array([[100000, 100000, 4]] * len(c), pa.list_(pa.int32())), "would need"),
        ("vehicle_pose", VEHICLE_POSE, lambda c: pa.array([[0.0] * 16] * len(c)),
         "world_from_vehicle.transform is not a rotation"),
        ("lidar_box", f"{BOX}.box.size.x", lambda c: pa.array([1e6] * len(c)),
         "box size 1e\\+06 is out of range"),
        ("lidar_calibration", f"{CALIB}.beam_inclination.max", lambda c: pa.array([1e22] * len(c)),
         "beam inclination 1e\\+22 is out of range"),
    ],
)  # fmt: skip
def test_schema_and_values(segment: Path, component, column, replace, problem) -> None:
    path = _edit(segment, component, column, replace)
    with pytest.raises(DataFormatError, match=problem) as err:
        load_waymo_frame(segment, "0")
    assert str(err.value).startswith(str(path)) or component == "lidar"


def test_damaged_footer_is_one_line(segment: Path) -> None:
    """Bytes of the footer's metadata flipped: Arrow raised UnicodeDecodeError or OSError."""
    path = segment / "lidar_box" / "segment.parquet"
    data = bytearray(path.read_bytes())
    footer = int.from_bytes(data[-8:-4], "little")
    for offset in range(len(data) - 8 - footer, len(data) - 8, 7):
        data[offset] ^= 0xA5
    path.write_bytes(bytes(data))
    with pytest.raises(DataFormatError, match=r"segment\.parquet: not a readable Parquet file"):
        load_waymo_frame(segment, "0")
