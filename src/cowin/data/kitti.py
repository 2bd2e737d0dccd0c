"""KITTI 3D object loader and writer: files -> `Frame` in the LiDAR frame (formats.md §1).

Layout: ``root/{training,testing}/{velodyne,label_2,calib}/%06d.*`` and ``root/ImageSets/*.txt``.
Labels arrive in the rectified camera frame and become OpenPCDet-style LiDAR boxes
(`kitti_object_to_lidar_box`); DontCare rows become ignore regions; a class map selects and renames
the types (the paper's vehicle classes are Car, Van and Truck, §4.1). The writers produce the same
layout, so synthetic or predicted frames can be read by any KITTI tool.
"""

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from jaxtyping import Bool, Float, Float32

from cowin.conventions import VEHICLE_CLASSES, bev_boxes
from cowin.data.calib import KittiCalib
from cowin.data.frame import Frame, IgnoreRegion, Instance
from cowin.data.kitti_label import (
    DONT_CARE,
    KITTI_IMAGE_SIZE,
    KITTI_TYPES,
    KittiObject,
    camera_box_corners,
    kitti_object_to_lidar_box,
    kitti_objects_to_lidar_boxes,
    lidar_box_to_kitti_object,
    project_box_2d,
    read_label_file,
    write_label_file,
)
from cowin.data.pointfile import read_bin_points, write_bin_points
from cowin.errors import DataFormatError
from cowin.files import exists, read_text, require_finished, write_atomic
from cowin.geometry import bev_corners, point_indices_in_boxes

__all__ = [
    "DEFAULT_CLASS_MAP",
    "DONT_CARE",
    "KITTI_IMAGE_SIZE",
    "KITTI_TYPES",
    "VEHICLE_CLASS_MAP",
    "KittiDataset",
    "KittiObject",
    "camera_box_corners",
    "camera_fov_mask",
    "kitti_object_to_lidar_box",
    "kitti_objects_to_lidar_boxes",
    "lidar_box_to_kitti_object",
    "load_kitti_frame",
    "project_box_2d",
    "read_label_file",
    "write_image_sets",
    "write_kitti_sample",
    "write_label_file",
]

ClassMap = Mapping[str, str | None]

# Every labelled type keeps its own name; a type missing from a class map (or mapped to None) is
# dropped. DontCare never becomes an instance: it is an ignore region whatever the map says.
DEFAULT_CLASS_MAP: dict[str, str | None] = {t: t for t in KITTI_TYPES if t != DONT_CARE}
VEHICLE_CLASS_MAP: dict[str, str | None] = {t: t for t in VEHICLE_CLASSES}


def camera_fov_mask(
    points_xyz: Float[np.ndarray, "N _D"],
    calib: KittiCalib,
    image_size: tuple[int, int] = KITTI_IMAGE_SIZE,
) -> Bool[np.ndarray, " N"]:
    """Points that project inside image_2 (``0 <= u < W``, ``0 <= v < H``) with depth > 0.

    OpenPCDet's ``get_fov_flag``; KITTI labels exist only inside this view (formats.md §1.8).
    """
    uv, depth = calib.lidar_to_image(np.asarray(points_xyz[:, :3], dtype=np.float64))
    width, height = image_size
    with np.errstate(invalid="ignore"):
        return (
            (depth > 0)
            & (uv[:, 0] >= 0)
            & (uv[:, 0] < width)
            & (uv[:, 1] >= 0)
            & (uv[:, 1] < height)
        )


def _frame_paths(root: Path, frame_id: str, split_dir: str) -> dict[str, Path]:
    base = root / split_dir
    return {
        "velodyne": base / "velodyne" / f"{frame_id}.bin",
        "label": base / "label_2" / f"{frame_id}.txt",
        "calib": base / "calib" / f"{frame_id}.txt",
    }


def _instances(
    labelled: list[tuple[int, KittiObject, str]],
    points: Float32[np.ndarray, "N 4"],
    calib: KittiCalib,
    image_size: tuple[int, int],
) -> list[Instance]:
    """The kept label rows as `Instance`s: box, complete footprint, points inside, FOV flag."""
    if not labelled:
        return []
    boxes = kitti_objects_to_lidar_boxes([obj for _, obj, _ in labelled], calib)  # (M, 7)
    footprints = bev_corners(bev_boxes(boxes))  # (M, 4, 2)
    # A box counts as in the camera's view when its centre projects into image_2.
    in_fov = camera_fov_mask(boxes[:, :3], calib, image_size)
    inside = point_indices_in_boxes(points, boxes)
    return [
        Instance(
            class_name=name,
            box=boxes[m],
            footprint=footprints[m],
            footprint_kind="complete",
            point_indices=inside[m],
            track_id=str(index),
            truncation=obj.truncated,
            occlusion=obj.occluded,
            alpha=obj.alpha,
            bbox_2d=obj.bbox,
            in_camera_fov=bool(in_fov[m]),
            score=obj.score,
        )
        for m, (index, obj, name) in enumerate(labelled)
    ]


def _read_labels(path: Path, split_dir: str) -> list[KittiObject]:
    # The test split ships no labels; everywhere else a missing label file is an error.
    if split_dir == "testing" and not exists(path):
        return []
    return read_label_file(path)


def load_kitti_frame(
    root: str | Path,
    frame_id: str,
    *,
    split_dir: str = "training",
    class_map: ClassMap = DEFAULT_CLASS_MAP,
    image_size: tuple[int, int] = KITTI_IMAGE_SIZE,
) -> Frame:
    """Read one KITTI frame into the LiDAR frame (formats.md §1.2-§1.5).

    Args:
        root: the folder holding ``training/`` (or ``testing/``) and ``ImageSets/``.
        frame_id: the 6-digit id, e.g. ``"000008"``.
        class_map: KITTI type -> our class name; None or absent drops the type.
        image_size: image_2 ``(width, height)`` for the field-of-view flags.
    """
    require_finished(root)  # a folder `cowin generate` left unfinished is not a dataset
    paths = _frame_paths(Path(root), frame_id, split_dir)
    if not exists(paths["velodyne"]):
        raise DataFormatError(paths["velodyne"], f"frame {frame_id!r} does not exist (no scan)")
    points = read_bin_points(paths["velodyne"])
    calib = KittiCalib.from_file(paths["calib"])
    labelled, ignore = [], []
    for index, obj in enumerate(_read_labels(paths["label"], split_dir)):
        if obj.type == DONT_CARE:
            ignore.append(IgnoreRegion(kind=DONT_CARE, bbox_2d=obj.bbox))
        elif (name := class_map.get(obj.type)) is not None:
            labelled.append((index, obj, name))
    instances = _instances(labelled, points, calib, image_size)
    return Frame(
        frame_id=frame_id,
        points=points,
        instances=tuple(instances),
        ignore_regions=tuple(ignore),
        calib=calib,
        sources=tuple(str(p) for p in paths.values() if p.is_file()),
    )


def read_image_set(root: str | Path, split: str) -> list[str]:
    """The frame ids listed in ``root/ImageSets/<split>.txt``."""
    path = Path(root) / "ImageSets" / f"{split}.txt"
    if not exists(path):
        raise DataFormatError(path, f"split file for {split!r} not found")
    return parse_split(path, read_text(path, "split file"))


def parse_split(path: Path, text: str) -> list[str]:
    """Frame ids of a split file, one per line; a frame listed twice would be scored twice."""
    ids = [line.strip() for line in text.splitlines() if line.strip()]
    seen: set[str] = set()
    for number, frame_id in enumerate(ids, start=1):
        if frame_id in seen:
            raise DataFormatError(path, f"frame {frame_id!r} is listed twice (entry {number})")
        if not frame_id.isprintable() or len(frame_id) > 64:
            raise DataFormatError(path, f"entry {number} is not a frame id")
        seen.add(frame_id)
    return ids


class KittiDataset:
    """The frames of a split (from ``ImageSets``) or of an explicit id list, loaded on access."""

    def __init__(
        self,
        root: str | Path,
        split: str | None = None,
        *,
        frame_ids: list[str] | None = None,
        split_dir: str = "training",
        class_map: ClassMap = DEFAULT_CLASS_MAP,
        image_size: tuple[int, int] = KITTI_IMAGE_SIZE,
    ) -> None:
        if (split is None) == (frame_ids is None):
            raise ValueError("give exactly one of split and frame_ids")
        self.root = Path(root)
        self.frame_ids: list[str] = (
            list(frame_ids) if frame_ids is not None else read_image_set(self.root, str(split))
        )
        self.split_dir = split_dir
        self.class_map = class_map
        self.image_size = image_size

    def __len__(self) -> int:
        return len(self.frame_ids)

    def __getitem__(self, index: int) -> Frame:
        return load_kitti_frame(
            self.root,
            self.frame_ids[index],
            split_dir=self.split_dir,
            class_map=self.class_map,
            image_size=self.image_size,
        )


def write_kitti_sample(
    root: str | Path,
    frame_id: str,
    points: Float32[np.ndarray, "N 4"],
    objects: list[KittiObject],
    calib: KittiCalib,
    *,
    split_dir: str = "training",
) -> None:
    """Write one frame's ``velodyne/``, ``label_2/`` and ``calib/`` files in KITTI's layout."""
    paths = _frame_paths(Path(root), frame_id, split_dir)
    write_bin_points(paths["velodyne"], points)
    write_label_file(paths["label"], objects)
    write_atomic(paths["calib"], calib.to_text())


def write_image_sets(root: str | Path, splits: dict[str, list[str]]) -> None:
    """Write ``root/ImageSets/<name>.txt`` with one frame id per line for each split."""
    folder = Path(root) / "ImageSets"
    for name, ids in splits.items():
        write_atomic(folder / f"{name}.txt", "".join(f"{frame_id}\n" for frame_id in ids))
