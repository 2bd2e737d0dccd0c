"""KITTI ``label_2`` lines and the camera <-> LiDAR box conversion (formats.md §1.3, §1.5).

A label line holds 15 fields (16 in result files, the last being the score): type, truncated,
occluded, alpha, the image_2 box (left, top, right, bottom), dimensions **h, w, l**, the bottom-face
centre in the rectified camera frame and ``rotation_y`` about camera y. Co-Win boxes follow
OpenPCDet's LiDAR convention (conventions.py): centre = bottom + h/2 along LiDAR z, ``dx, dy, dz =
l, w, h`` and ``yaw = -ry - pi/2``. The inverse also fills what the official evaluator needs from a
prediction (the projected 2D box and alpha), so any KITTI evaluator can read our detections.
"""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from jaxtyping import Float

from cowin.conventions import wrap_angle
from cowin.data.calib import KittiCalib
from cowin.errors import DataFormatError, warn_data
from cowin.files import read_text, write_atomic
from cowin.validate import MAX_COORDINATE_M, MAX_OBJECT_SIZE_M

KITTI_TYPES: tuple[str, ...] = (
    "Car",
    "Van",
    "Truck",
    "Pedestrian",
    "Person_sitting",
    "Cyclist",
    "Tram",
    "Misc",
    "DontCare",
)
DONT_CARE = "DontCare"
KITTI_IMAGE_SIZE: tuple[int, int] = (1242, 375)  # (width, height) of most image_2 frames
_MIN_DEPTH = 1e-3  # metres; corners behind the camera are pushed here before projecting
_MAX_ANGLE = 10.0  # radians: DontCare rows use -10; anything beyond is not an angle
_MAX_PIXEL = 1e5


def _check_ranges(path: str | Path, where: str, kind: str, values: list[float]) -> None:
    """Physical ranges of a row's numbers (after ``type``), so nothing downstream overflows.

    DontCare rows carry the devkit's placeholders (-1 sizes, -1000 location, -10 angles), so
    only objects need positive sizes. Result files may write -1 for truncated and occluded
    (OpenPCDet does), which the evaluator ignores for detections.
    """
    truncated, occluded, alpha = values[0], values[1], values[2]
    bbox, dims, location, rotation_y = values[3:7], values[7:10], values[10:13], values[13]
    if not -1 <= truncated <= 1:
        raise DataFormatError(path, f"{where}: truncated {truncated:g} is not in [-1, 1]")
    if occluded not in (-1, 0, 1, 2, 3):
        raise DataFormatError(
            path, f"{where}: occluded must be an integer -1, 0, 1, 2 or 3, got {occluded:g}"
        )
    if max(abs(alpha), abs(rotation_y)) > _MAX_ANGLE:
        raise DataFormatError(path, f"{where}: alpha or rotation_y is beyond +-{_MAX_ANGLE} rad")
    if max(abs(v) for v in bbox) > _MAX_PIXEL:
        raise DataFormatError(path, f"{where}: the 2D box lies beyond +-{_MAX_PIXEL:g} pixels")
    if max(abs(v) for v in location) > MAX_COORDINATE_M:
        raise DataFormatError(
            path, f"{where}: location {location} is beyond +-{MAX_COORDINATE_M:g} m"
        )
    if kind != DONT_CARE and not all(0 < v <= MAX_OBJECT_SIZE_M for v in dims):
        raise DataFormatError(
            path, f"{where}: dimensions {dims} (h, w, l) must lie in (0, {MAX_OBJECT_SIZE_M:g}] m"
        )
    if kind == DONT_CARE and max(abs(v) for v in dims) > MAX_OBJECT_SIZE_M:
        raise DataFormatError(path, f"{where}: dimensions {dims} are out of range")


@dataclass(frozen=True, kw_only=True)
class KittiObject:
    """One ``label_2`` row, in the file's own units and frame (rectified camera, metres)."""

    type: str
    truncated: float
    occluded: int
    alpha: float
    bbox: Float[np.ndarray, " 4"]  # left, top, right, bottom (image_2 pixels)
    dimensions: Float[np.ndarray, " 3"]  # h, w, l (the file's order)
    location: Float[np.ndarray, " 3"]  # bottom-face centre, camera rect frame
    rotation_y: float
    score: float | None = None

    def to_line(self) -> str:
        """The label line: KITTI's two decimals for labels; four (and the score) for results.

        Result files get four decimals, as OpenPCDet writes them, so a written prediction reads
        back within 1e-4 instead of KITTI's 5e-3.
        """
        decimals = 2 if self.score is None else 4
        numbers = [self.alpha, *self.bbox, *self.dimensions, *self.location, self.rotation_y]
        fields = [self.type, f"{self.truncated:.2f}", str(int(self.occluded))]
        fields += [f"{value:.{decimals}f}" for value in numbers]
        if self.score is not None:
            fields.append(f"{self.score:.4f}")
        return " ".join(fields)

    @classmethod
    def from_line(cls, line: str, path: str | Path, line_number: int) -> "KittiObject":
        """Parse one line; any problem is a `DataFormatError` naming ``path`` and the line."""
        fields = line.split()
        where = f"line {line_number}"
        if len(fields) not in (15, 16):
            raise DataFormatError(path, f"{where}: expected 15 or 16 fields, got {len(fields)}")
        if fields[0] not in KITTI_TYPES:
            raise DataFormatError(path, f"{where}: unknown object type {fields[0]!r}")
        try:
            values = [float(field) for field in fields[1:]]
        except ValueError:
            raise DataFormatError(path, f"{where}: a numeric field is not a number") from None
        if not all(math.isfinite(value) for value in values):
            raise DataFormatError(path, f"{where}: a numeric field is NaN or infinite")
        _check_ranges(path, where, fields[0], values)
        return cls(
            type=fields[0],
            truncated=values[0],
            occluded=int(values[1]),
            alpha=values[2],
            bbox=np.array(values[3:7]),
            dimensions=np.array(values[7:10]),
            location=np.array(values[10:13]),
            rotation_y=values[13],
            score=values[14] if len(values) == 15 else None,
        )


def read_label_file(path: str | Path) -> list[KittiObject]:
    """All objects of a ``label_2`` (or result) file; blank lines are skipped.

    Scores outside [0, 1] are accepted with one warning per file, as the official evaluator
    accepts any score (it only sorts them), but they usually mean logits were written.
    """
    path = Path(path)
    lines = read_text(path, "label file").splitlines()  # bytes that are not UTF-8 fail below
    objects = [
        KittiObject.from_line(line, path, number)
        for number, line in enumerate(lines, start=1)
        if line.strip()
    ]
    outside = sum(1 for obj in objects if obj.score is not None and not 0 <= obj.score <= 1)
    if outside:
        warn_data(f"{path}: {outside} score(s) outside [0, 1] (logits instead of probabilities?)")
    return objects


def write_label_file(path: str | Path, objects: list[KittiObject]) -> None:
    """Write objects as a label (or, with scores, result) file, atomically."""
    write_atomic(path, "".join(obj.to_line() + "\n" for obj in objects))


def kitti_objects_to_lidar_boxes(
    objects: list[KittiObject], calib: KittiCalib
) -> Float[np.ndarray, "M 7"]:
    """Camera-frame labels -> LiDAR boxes ``(x, y, z, dx, dy, dz, yaw)`` (formats.md §1.5).

    OpenPCDet's convention: the height shift h/2 is applied along LiDAR z (not camera -y), which
    ignores the ~0.5 degree tilt between the two up axes.
    """
    if not objects:
        return np.zeros((0, 7))
    dims = np.stack([obj.dimensions for obj in objects])  # (M, 3) h, w, l
    bottom = calib.rect_to_lidar(np.stack([obj.location for obj in objects]))
    ry = np.array([obj.rotation_y for obj in objects])
    centre = bottom.copy()
    centre[:, 2] += dims[:, 0] / 2  # bottom-face centre -> geometric centre, along LiDAR z
    yaw = wrap_angle(-ry - math.pi / 2)
    return np.concatenate([centre, dims[:, [2, 1, 0]], yaw[:, None]], axis=1)


def kitti_object_to_lidar_box(obj: KittiObject, calib: KittiCalib) -> Float[np.ndarray, " 7"]:
    """One label as a LiDAR box (see `kitti_objects_to_lidar_boxes`)."""
    return kitti_objects_to_lidar_boxes([obj], calib)[0]


def camera_box_corners(obj: KittiObject) -> Float[np.ndarray, "8 3"]:
    """The 8 corners of the label's box in the camera rect frame (4 bottom, then 4 top).

    KITTI devkit rotation (formats.md §1.3): x_c = x + cos(ry) dx + sin(ry) dz,
    z_c = z - sin(ry) dx + cos(ry) dz; y runs from the bottom (y) up to y - h.
    """
    h, w, length = obj.dimensions
    dx = np.array([1, -1, -1, 1, 1, -1, -1, 1]) * length / 2
    dz = np.array([1, 1, -1, -1, 1, 1, -1, -1]) * w / 2
    dy = np.array([0, 0, 0, 0, -1, -1, -1, -1]) * h
    cos, sin = math.cos(obj.rotation_y), math.sin(obj.rotation_y)
    x = obj.location[0] + cos * dx + sin * dz
    z = obj.location[2] - sin * dx + cos * dz
    return np.stack([x, obj.location[1] + dy, z], axis=1)


def project_box_2d(
    obj: KittiObject, calib: KittiCalib, image_size: tuple[int, int]
) -> Float[np.ndarray, " 4"]:
    """The 2D box of the projected corners, clipped to ``[0, W-1] x [0, H-1]`` (formats.md §1.5).

    Corners behind the camera are moved to a tiny positive depth first, so a box that is partly
    behind the camera still gets a (clipped) box instead of a mirrored one.
    """
    corners = camera_box_corners(obj)
    corners[:, 2] = np.maximum(corners[:, 2], _MIN_DEPTH)
    uv, _ = calib.rect_to_image(corners)
    width, height = image_size
    low = np.clip(uv.min(axis=0), 0.0, [width - 1, height - 1])
    high = np.clip(uv.max(axis=0), 0.0, [width - 1, height - 1])
    return np.array([low[0], low[1], high[0], high[1]])


def lidar_box_to_kitti_object(
    box: Float[np.ndarray, " 7"],
    calib: KittiCalib,
    class_name: str,
    *,
    score: float | None = None,
    truncated: float = 0.0,
    occluded: int = 0,
    image_size: tuple[int, int] = KITTI_IMAGE_SIZE,
) -> KittiObject:
    """LiDAR box -> KITTI label/result object: the inverse of `kitti_object_to_lidar_box`.

    Fills the 2D box (projected corners, clipped to the image) and ``alpha = ry - atan2(x, z)`` of
    the camera-frame location, as OpenPCDet's ``generate_prediction_dicts`` does.
    """
    if class_name not in KITTI_TYPES:
        raise ValueError(f"{class_name!r} is not a KITTI type {KITTI_TYPES}")
    x, y, z, dx, dy, dz, yaw = (float(v) for v in box)
    location = calib.lidar_to_rect(np.array([[x, y, z - dz / 2]]))[0]
    rotation_y = float(wrap_angle(-yaw - math.pi / 2))
    alpha = float(wrap_angle(rotation_y - math.atan2(location[0], location[2])))
    provisional = KittiObject(
        type=class_name,
        truncated=truncated,
        occluded=occluded,
        alpha=alpha,
        bbox=np.zeros(4),
        dimensions=np.array([dz, dy, dx]),
        location=location,
        rotation_y=rotation_y,
        score=score,
    )
    return KittiObject(
        type=class_name,
        truncated=truncated,
        occluded=occluded,
        alpha=alpha,
        bbox=project_box_2d(provisional, calib, image_size),
        dimensions=provisional.dimensions,
        location=location,
        rotation_y=rotation_y,
        score=score,
    )
