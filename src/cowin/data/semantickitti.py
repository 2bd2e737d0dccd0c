"""SemanticKITTI loader: one scan -> `Frame` with vehicle instances and complete footprints.

Layout (formats.md §2.1): ``root/sequences/NN/{velodyne,labels}/%06d.*``, ``poses.txt`` and
``calib.txt``. Instances are vehicle objects keyed by (canonical class, instance id) (§2.8 step 2;
moving ids folded onto the static ones), with ``track_id`` like ``"car:123"``. Each carries the
convex hull of its points in this scan (``observed_footprint``) and, where the object is static
and was aggregated over the sequence (`cowin.data.completion`), the complete footprint projected
into this scan with ``T_k^-1`` (``footprint_kind="complete"``); otherwise ``footprint`` is the
observed hull. The observed hull and the box's z range use the object's inliers in this scan
(`cowin.data.completion.inlier_mask`: stray mislabelled points dropped); ``point_indices`` keeps
every labelled point. The box is the minimum-area rectangle of the footprint with that z range.
This is the paper's SemanticKITTI target (§4.1 "static vehicle instances").

Visibility rule (§2.8 step 7): an object is an instance of scan k only if it has at least
``min_points`` labelled points in scan k (the paper evaluates every vehicle with >= 1 point, §4.1).
``amodal=True`` also adds static objects with a complete footprint that are unseen in scan k but
whose footprint centre lies within ``amodal_range`` metres of the sensor (no points, no observed
footprint, the aggregated z range).
"""

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from jaxtyping import Float, Int

from cowin.data.completion import CompletionConfig, SequenceCompletion, inlier_mask
from cowin.data.completion_cache import CompletionRow, completion_table, load_completion
from cowin.data.frame import Frame, Instance
from cowin.data.semantickitti_io import (
    MOVING_TO_STATIC,
    SPLITS,
    VEHICLE_NAMES,
    group_rows,
    key_name,
    lidar_poses,
    read_calib,
    read_label_file,
    read_poses,
    read_scan,
    scan_ids,
    sequence_dir,
    sequence_poses,
    transform_points,
    vehicle_keys,
    write_calib,
    write_label_file,
    write_poses,
)
from cowin.errors import ConfigError, DataFormatError
from cowin.geometry import convex_hull, min_area_rect

__all__ = [
    "MOVING_TO_STATIC",
    "SPLITS",
    "VEHICLE_CLASS_MAP",
    "VEHICLE_NAMES",
    "CompletionConfig",
    "CompletionRow",
    "SemanticKittiDataset",
    "completion_table",
    "lidar_poses",
    "load_completion",
    "load_semantickitti_frame",
    "read_calib",
    "read_label_file",
    "read_poses",
    "write_calib",
    "write_label_file",
    "write_poses",
]

# Canonical raw id -> our vehicle class (conventions.VEHICLE_CLASSES); None drops the class.
# SemanticKITTI's "car" already holds vans with a one-piece body, so its learning classes
# car / truck / other-vehicle (formats.md §2.4: bus, on-rails and other-vehicle share "5") map
# one-to-one onto Car / Truck / Van. Two-wheelers are not vehicles of the paper.
VEHICLE_CLASS_MAP: dict[int, str | None] = {
    10: "Car",
    18: "Truck",
    13: "Van",
    16: "Van",
    20: "Van",
    11: None,
    15: None,
}

ClassMap = Mapping[int, str | None]


def _resolve_frame(seq_dir: Path, frame_id: str) -> tuple[list[str], int]:
    """All scan ids and the index of ``frame_id`` (digits are zero-padded to 6)."""
    ids = scan_ids(seq_dir)
    if frame_id.isdigit():
        frame_id = frame_id.zfill(6)
    if frame_id not in ids:
        raise DataFormatError(
            seq_dir / "velodyne" / f"{frame_id}.bin",
            f"frame not found (the sequence has {len(ids)} scans)",
        )
    return ids, ids.index(frame_id)


def _project(
    polygon_world: Float[np.ndarray, "V 2"], z: float, pose: Float[np.ndarray, "4 4"]
) -> Float[np.ndarray, "V 2"]:
    """World x-y polygon (at height z) into the scan's LiDAR frame with ``T_k^-1`` (§2.8 step 7)."""
    xyz = np.concatenate([polygon_world, np.full((len(polygon_world), 1), z)], axis=1)
    return transform_points(np.linalg.inv(pose), xyz)[:, :2]


def _box(footprint: Float[np.ndarray, "V 2"], z_lo: float, z_hi: float) -> Float[np.ndarray, " 7"]:
    """Pseudo-box: the footprint's minimum-area rectangle and the given z range."""
    x, y, length, width, yaw = min_area_rect(footprint)
    return np.array([x, y, 0.5 * (z_lo + z_hi), length, width, z_hi - z_lo, yaw])


def _complete_footprint(
    agg: SequenceCompletion | None, key: int, pose: Float[np.ndarray, "4 4"]
) -> Float[np.ndarray, "V 2"] | None:
    m = None if agg is None else agg.object_index(key)
    if agg is None or m is None or agg.footprints[m] is None:
        return None
    return _project(agg.footprints[m], float(agg.z_ranges[m].mean()), pose)


def _visible_instances(
    points_xyz: Float[np.ndarray, "N 3"],
    keys: Int[np.ndarray, " N"],
    agg: SequenceCompletion | None,
    pose: Float[np.ndarray, "4 4"],
    class_map: ClassMap,
    min_points: int,
    config: CompletionConfig,
    amodal: bool,
) -> list[Instance]:
    """One instance per object with at least ``min_points`` points in this scan (``amodal``:
    objects with fewer points are kept too where they have a complete footprint)."""
    instances = []
    for key, rows in group_rows(keys):
        class_name = class_map.get(key >> 16) if key >= 0 else None
        complete = None if class_name is None else _complete_footprint(agg, key, pose)
        if class_name is None or (len(rows) < min_points and not (amodal and complete is not None)):
            continue
        inliers = points_xyz[rows][inlier_mask(points_xyz[rows], config)]
        observed = convex_hull(inliers[:, :2])
        footprint = observed if complete is None else complete
        z = inliers[:, 2]
        instances.append(
            Instance(
                class_name=class_name,
                box=_box(footprint, float(z.min()), float(z.max())),
                footprint=footprint,
                footprint_kind="observed" if complete is None else "complete",
                point_indices=rows.astype(np.int64),
                track_id=key_name(key),
                observed_footprint=observed,
            )
        )
    return instances


def _amodal_instances(
    agg: SequenceCompletion,
    seen: set[str],
    pose: Float[np.ndarray, "4 4"],
    class_map: ClassMap,
    amodal_range: float,
) -> list[Instance]:
    """Static aggregated objects not visible in this scan but within range (§2.8 step 7, option).

    ``seen``: the track ids already emitted by the visibility rule.
    """
    instances = []
    for m, key in enumerate(agg.keys):
        class_name = class_map.get(int(key) >> 16)
        polygon = agg.footprints[m]
        if key_name(int(key)) in seen or class_name is None or polygon is None:
            continue
        (cx, cy), (z_lo, z_hi) = polygon.mean(axis=0), agg.z_ranges[m]
        ends = np.array([[cx, cy, z_lo], [cx, cy, z_hi]])  # the z range at the object's centre
        z_scan = transform_points(np.linalg.inv(pose), ends)
        footprint = _project(polygon, 0.5 * (z_lo + z_hi), pose)
        if np.hypot(*footprint.mean(axis=0)) > amodal_range:
            continue
        instances.append(
            Instance(
                class_name=class_name,
                box=_box(footprint, float(z_scan[0, 2]), float(z_scan[1, 2])),
                footprint=footprint,
                footprint_kind="complete",
                point_indices=np.zeros(0, dtype=np.int64),
                track_id=key_name(int(key)),
            )
        )
    return instances


def load_semantickitti_frame(
    root: str | Path,
    sequence: str,
    frame_id: str,
    *,
    completion: bool = True,
    cache_dir: str | Path | None = None,
    min_points: int = 1,
    amodal: bool = False,
    amodal_range: float = 50.0,
    config: CompletionConfig | None = None,
    class_map: ClassMap | None = None,
    aggregation: SequenceCompletion | None = None,
) -> Frame:
    """Load scan ``frame_id`` of ``root/sequences/<sequence>`` as a `Frame`.

    ``completion=False`` skips the sequence aggregation (every footprint is observed);
    ``aggregation`` passes one already loaded (`SemanticKittiDataset` does). Sequences without
    ``labels/`` (the test split) give frames without instances.
    """
    seq_dir = sequence_dir(root, sequence)
    ids, index = _resolve_frame(seq_dir, frame_id)
    scan_id = ids[index]
    labelled = (seq_dir / "labels").is_dir()
    points, labels = read_scan(seq_dir, scan_id, labelled=labelled)
    pose = sequence_poses(seq_dir, ids)[index]
    instances: list[Instance] = []
    sources = [str(seq_dir / "velodyne" / f"{scan_id}.bin")]
    if labels is not None:
        sources.append(str(seq_dir / "labels" / f"{scan_id}.label"))
        class_map = VEHICLE_CLASS_MAP if class_map is None else class_map
        agg = aggregation
        if completion and agg is None:
            agg = load_completion(root, sequence, cache_dir=cache_dir, config=config)
        keys, _ = vehicle_keys(labels)
        xyz = points[:, :3].astype(np.float64)
        instances = _visible_instances(
            xyz, keys, agg, pose, class_map, min_points, config or CompletionConfig(), amodal
        )
        if amodal and agg is not None:
            seen = {inst.track_id for inst in instances}
            instances += _amodal_instances(agg, seen, pose, class_map, amodal_range)
    return Frame(
        frame_id=scan_id,
        points=points,
        instances=tuple(instances),
        sequence=sequence,
        pose=pose,
        sources=tuple(sources),
    )


class SemanticKittiDataset:
    """The scans of an official split (formats.md §2.6) as `Frame`s, in sequence order.

    Sequences of the split that are absent on disk are skipped; if none is present, the
    constructor raises. Each sequence's aggregation is loaded (or built and cached) once, on the
    first frame asked for.
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        *,
        completion: bool = True,
        cache_dir: str | Path | None = None,
        min_points: int = 1,
        amodal: bool = False,
        config: CompletionConfig | None = None,
        class_map: ClassMap | None = None,
    ) -> None:
        if split not in SPLITS:
            raise ConfigError(
                f"unknown SemanticKITTI split {split!r}; expected one of {list(SPLITS)}"
            )
        self.root = Path(root)
        self.split = split
        self.completion, self.cache_dir, self.config = completion, cache_dir, config
        self.min_points, self.amodal, self.class_map = min_points, amodal, class_map
        present = [s for s in SPLITS[split] if (self.root / "sequences" / s / "velodyne").is_dir()]
        if not present:
            raise DataFormatError(
                self.root / "sequences", f"none of the {split} sequences {SPLITS[split]} found"
            )
        self.index = [(s, scan) for s in present for scan in scan_ids(self.root / "sequences" / s)]
        self._aggregations: dict[str, SequenceCompletion | None] = {}

    def prepare(self) -> None:
        """Load (or build) every sequence's aggregation now, e.g. before forking loader workers,
        which would otherwise each build a cold cache on their own."""
        for sequence in dict.fromkeys(s for s, _ in self.index):
            self._aggregation(sequence)

    def __len__(self) -> int:
        return len(self.index)

    def _aggregation(self, sequence: str) -> SequenceCompletion | None:
        labelled = (self.root / "sequences" / sequence / "labels").is_dir()
        if sequence not in self._aggregations:
            self._aggregations[sequence] = (
                load_completion(self.root, sequence, cache_dir=self.cache_dir, config=self.config)
                if self.completion and labelled
                else None
            )
        return self._aggregations[sequence]

    def __getitem__(self, item: int) -> Frame:
        if not -len(self) <= item < len(self):
            raise IndexError(f"frame {item} out of range for {len(self)} frames")
        sequence, scan = self.index[item]
        return load_semantickitti_frame(
            self.root,
            sequence,
            scan,
            completion=self.completion,
            min_points=self.min_points,
            amodal=self.amodal,
            config=self.config,
            class_map=self.class_map,
            aggregation=self._aggregation(sequence),
        )
