"""Writing Waymo Open Dataset v2 Parquet components in the official schema (formats.md §3.2-3.3).

No real Waymo file can be had here, so the loader is tested on files written by this module from
a known point set, and the synthetic world can emit the Waymo layout too. Points are put into range
images by the exact inverse of `cowin.data.waymo.range_image_to_points`: nearest beam row, azimuth
column, range = distance to the sensor; where two points fall into one pixel the nearer is kept.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from jaxtyping import Float, Float32, Int

from cowin.data import waymo as W
from cowin.data.waymo import LaserCalibration, rotation_from_rpy

RANGE_IMAGE_CHANNELS = 4  # range, intensity, elongation, no-label-zone flag (-1 = outside)


def _to_sensor(xyz: Float[np.ndarray, "N 3"], calib: LaserCalibration) -> Float[np.ndarray, "N 3"]:
    inverse = np.linalg.inv(calib.extrinsic)
    return xyz @ inverse[:3, :3].T + inverse[:3, 3]


def _pixels(
    sensor: Float[np.ndarray, "N 3"], calib: LaserCalibration, height: int, width: int
) -> tuple[Int[np.ndarray, " N"], Int[np.ndarray, " N"]]:
    """The nearest row (beam) and column (azimuth) of each sensor-frame point."""
    r = np.linalg.norm(sensor, axis=1)
    elevation = np.arcsin(np.clip(sensor[:, 2] / np.maximum(r, 1e-9), -1, 1))
    incl = calib.row_inclinations(height)
    rows = np.argmin(np.abs(elevation[:, None] - incl[None, :]), axis=1)
    correction = np.arctan2(calib.extrinsic[1, 0], calib.extrinsic[0, 0])
    azimuth = np.arctan2(sensor[:, 1], sensor[:, 0]) + correction
    # Inverse of az[c] = ((W - c - 0.5) / W * 2 - 1) * pi - correction (formats.md §3.6.2).
    ratio = (np.mod(azimuth + np.pi, 2 * np.pi) - np.pi) / np.pi * 0.5 + 0.5
    cols = np.mod(np.rint(width - 0.5 - ratio * width).astype(np.int64), width)
    return rows, cols


def points_to_range_image(
    points: Float32[np.ndarray, "N 4"],
    calib: LaserCalibration,
    height: int,
    width: int,
    *,
    pixel_pose: Float32[np.ndarray, "H W 6"] | None = None,
    frame_pose: Float[np.ndarray, "4 4"] | None = None,
) -> Float32[np.ndarray, "H W 4"]:
    """Vehicle-frame points (at the frame pose) -> one range image of this laser."""
    xyz = points[:, :3].astype(np.float64)
    sensor = _to_sensor(xyz, calib)
    if pixel_pose is not None and frame_pose is not None:
        world = xyz @ frame_pose[:3, :3].T + frame_pose[:3, 3]
        for _ in range(3):  # the pixel decides the pose, the pose moves the point: iterate
            rows, cols = _pixels(sensor, calib, height, width)
            pose = pixel_pose[rows, cols].astype(np.float64)
            rotation = rotation_from_rpy(pose[:, :3])
            vehicle = np.einsum("nji,nj->ni", rotation, world - pose[:, 3:])  # R^T (p_w - t)
            sensor = _to_sensor(vehicle, calib)
    rows, cols = _pixels(sensor, calib, height, width)
    ranges = np.linalg.norm(sensor, axis=1)
    image = np.zeros((height, width, RANGE_IMAGE_CHANNELS), dtype=np.float32)
    image[:, :, 3] = -1.0
    order = np.argsort(-ranges, kind="stable")  # far first, so the nearest point is written last
    image[rows[order], cols[order], 0] = ranges[order]
    image[rows[order], cols[order], 1] = points[order, 3]
    return image


@dataclass(frozen=True, kw_only=True)
class WaymoFrameRecord:
    """What one frame contributes to the five component files."""

    timestamp: int
    frame_pose: Float[np.ndarray, "4 4"]
    range_images: dict[int, Float32[np.ndarray, "_H _W 4"]]  # laser name -> return 1
    second_returns: dict[int, Float32[np.ndarray, "_H _W 4"]] = field(default_factory=dict)
    top_pixel_pose: Float32[np.ndarray, "_H _W 6"] | None = None
    boxes: Float[np.ndarray, "M 7"] = field(default_factory=lambda: np.zeros((0, 7)))
    box_types: tuple[int, ...] = ()
    object_ids: tuple[str, ...] = ()
    num_points: tuple[int, ...] = ()
    difficulty: tuple[int, ...] = ()


def _image_columns(images: list[np.ndarray | None]) -> tuple[pa.Array, pa.Array]:
    values = pa.array(
        [None if im is None else im.ravel().tolist() for im in images], pa.list_(pa.float32())
    )
    shapes = pa.array(
        [None if im is None else list(im.shape) for im in images], pa.list_(pa.int32(), 3)
    )
    return values, shapes


def _transform_column(matrices: list[np.ndarray]) -> pa.Array:
    return pa.array([m.ravel().tolist() for m in matrices], pa.list_(pa.float64(), 16))


def write_calibration(root: Path, context: str, calibs: dict[int, LaserCalibration]) -> None:
    lasers = sorted(calibs)
    table = pa.table({
        W.SEGMENT: pa.array([context] * len(lasers), pa.string()),
        W.LASER: pa.array(lasers, pa.int8()),
        f"{W.CALIB}.extrinsic.transform": _transform_column([calibs[k].extrinsic for k in lasers]),
        f"{W.CALIB}.beam_inclination.min": pa.array([calibs[k].inclination_min for k in lasers]),
        f"{W.CALIB}.beam_inclination.max": pa.array([calibs[k].inclination_max for k in lasers]),
        f"{W.CALIB}.beam_inclination.values": pa.array(
            [None if (v := calibs[k].inclinations) is None else list(v) for k in lasers],
            pa.list_(pa.float64()),
        ),
    })  # fmt: skip
    _write(W.component_path(root, "lidar_calibration", context), table)


def _write(path: Path, table: pa.Table) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)


def _lidar_table(context: str, frames: list[WaymoFrameRecord]) -> pa.Table:
    keys, lasers, first, second = [], [], [], []
    for frame in frames:
        for laser in sorted(frame.range_images):
            keys.append(frame.timestamp)
            lasers.append(laser)
            first.append(frame.range_images[laser])
            second.append(frame.second_returns.get(laser))
    values1, shapes1 = _image_columns(first)
    values2, shapes2 = _image_columns(second)
    return pa.table({
        W.SEGMENT: pa.array([context] * len(keys), pa.string()),
        W.TIMESTAMP: pa.array(keys, pa.int64()),
        W.LASER: pa.array(lasers, pa.int8()),
        W.LIDAR_RETURN.format(1) + ".values": values1,
        W.LIDAR_RETURN.format(1) + ".shape": shapes1,
        W.LIDAR_RETURN.format(2) + ".values": values2,
        W.LIDAR_RETURN.format(2) + ".shape": shapes2,
    })  # fmt: skip


def _box_table(context: str, frames: list[WaymoFrameRecord]) -> pa.Table:
    stamps = [f.timestamp for f in frames for _ in f.box_types]
    boxes = np.concatenate([f.boxes for f in frames]) if frames else np.zeros((0, 7))
    columns = {
        W.SEGMENT: pa.array([context] * len(stamps), pa.string()),
        W.TIMESTAMP: pa.array(stamps, pa.int64()),
        W.OBJECT_ID: pa.array([i for f in frames for i in f.object_ids], pa.string()),
        f"{W.BOX}.type": pa.array([t for f in frames for t in f.box_types], pa.int8()),
        f"{W.BOX}.num_lidar_points_in_box": pa.array(
            [n for f in frames for n in f.num_points], pa.int64()
        ),
        f"{W.BOX}.difficulty_level.detection": pa.array(
            [d for f in frames for d in f.difficulty], pa.int8()
        ),
    }
    for i, name in enumerate(W.BOX_COLUMNS):
        columns[name] = pa.array(boxes[:, i].astype(np.float64))
    return pa.table(columns)


def write_segment(
    root: str | Path,
    context: str,
    frames: list[WaymoFrameRecord],
    calibs: dict[int, LaserCalibration],
) -> None:
    """Write the five components of one segment under ``root`` (one split folder)."""
    root = Path(root)
    write_calibration(root, context, calibs)
    _write(W.component_path(root, "lidar", context), _lidar_table(context, frames))
    with_pose = [f for f in frames if f.top_pixel_pose is not None]
    values, shapes = _image_columns([f.top_pixel_pose for f in with_pose])
    pose_table = pa.table({
        W.SEGMENT: pa.array([context] * len(with_pose), pa.string()),
        W.TIMESTAMP: pa.array([f.timestamp for f in with_pose], pa.int64()),
        W.LASER: pa.array([W.TOP] * len(with_pose), pa.int8()),
        f"{W.POSE_RETURN1}.values": values,
        f"{W.POSE_RETURN1}.shape": shapes,
    })  # fmt: skip
    _write(W.component_path(root, "lidar_pose", context), pose_table)
    vehicle_table = pa.table({
        W.SEGMENT: pa.array([context] * len(frames), pa.string()),
        W.TIMESTAMP: pa.array([f.timestamp for f in frames], pa.int64()),
        W.VEHICLE_POSE: _transform_column([f.frame_pose for f in frames]),
    })  # fmt: skip
    _write(W.component_path(root, "vehicle_pose", context), vehicle_table)
    _write(W.component_path(root, "lidar_box", context), _box_table(context, frames))
