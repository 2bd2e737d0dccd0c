"""SemanticKITTI files (formats.md §2.1-§2.6): labels, poses, calibration, sequence layout.

``sequences/NN/velodyne/%06d.bin`` (float32 x, y, z, remission), ``labels/%06d.label`` (one uint32
per point: semantic id in the low 16 bits, instance id in the high 16), ``poses.txt`` (camera-0 pose
of every scan, 3x4 row-major per line) and ``calib.txt`` (``P0..P3`` and ``Tr``, 3x4 each; ``Tr``
maps Velodyne into camera 0). The LiDAR pose of scan i is ``T_i = Tr^-1 P_i Tr`` (§2.5); it maps
scan-i LiDAR points into the LiDAR frame of scan 0, the sequence's world frame.
"""

from pathlib import Path

import numpy as np
from jaxtyping import Bool, Float, Float32, Int, UInt32

from cowin.data.pointfile import finite_rows, read_bin_points, write_bin_points
from cowin.errors import DataFormatError
from cowin.files import check_file, open_file, read_text, require_finished, write_atomic
from cowin.validate import check_rigid

# Official split (formats.md §2.6).
SPLITS: dict[str, tuple[str, ...]] = {
    "train": ("00", "01", "02", "03", "04", "05", "06", "07", "09", "10"),
    "val": ("08",),
    "test": tuple(f"{n:02d}" for n in range(11, 22)),
}

# Raw vehicle ids that carry instance ids (formats.md §2.3, §2.8 step 2).
VEHICLE_NAMES: dict[int, str] = {
    10: "car",
    11: "bicycle",
    13: "bus",
    15: "motorcycle",
    16: "on-rails",
    18: "truck",
    20: "other-vehicle",
}
# Moving ids onto their static id (the `learning_map` pairs of §2.8 step 2).
MOVING_TO_STATIC: dict[int, int] = {252: 10, 257: 13, 256: 16, 258: 18, 259: 20}

CALIB_KEYS = ("P0", "P1", "P2", "P3", "Tr")


def read_label_file(path: str | Path, num_points: int) -> UInt32[np.ndarray, " N"]:
    """Read a ``.label`` file; its length must equal the scan's point count."""
    path = Path(path)
    size = check_file(path, "label file")
    if size % 4:
        raise DataFormatError(path, f"size {size} bytes is not a multiple of 4 (uint32 labels)")
    if size // 4 != num_points:
        raise DataFormatError(path, f"{size // 4} labels but the scan has {num_points} points")
    with open_file(path, "label file") as handle:
        return np.fromfile(handle, dtype="<u4").astype(np.uint32, copy=False)


def write_label_file(path: str | Path, labels: UInt32[np.ndarray, " N"]) -> None:
    """Write a ``.label`` file (little-endian uint32, no header), atomically."""
    write_atomic(path, np.ascontiguousarray(labels, dtype="<u4").tobytes())


def _parse_row(path: Path, line_no: int, text: str) -> Float[np.ndarray, "4 4"]:
    try:
        values = np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError:
        raise DataFormatError(path, f"line {line_no}: non-numeric value") from None
    if values.size != 12:
        raise DataFormatError(path, f"line {line_no}: {values.size} values, expected 12 (3x4)")
    if not np.isfinite(values).all():
        raise DataFormatError(path, f"line {line_no}: NaN or Inf value")
    matrix = np.eye(4)
    matrix[:3, :4] = values.reshape(3, 4)
    return matrix


def _read_text(path: Path, what: str) -> list[str]:
    return read_text(path, f"{what} file").splitlines()


def read_poses(path: str | Path) -> Float[np.ndarray, "S 4 4"]:
    """Read ``poses.txt``: one camera-0 pose per scan (12 row-major values), empty lines skipped."""
    path = Path(path)
    rows = [
        check_rigid(path, f"line {n}: pose", _parse_row(path, n, line))
        for n, line in enumerate(_read_text(path, "poses"), start=1)
        if line.strip()
    ]
    return np.stack(rows) if rows else np.zeros((0, 4, 4))


def write_poses(path: str | Path, poses: Float[np.ndarray, "S 4 4"]) -> None:
    """Write ``poses.txt`` (the top 3x4 of each pose, 12 values a line)."""
    lines = [" ".join(f"{v:.12e}" for v in pose[:3, :4].ravel()) for pose in poses]
    write_atomic(path, "".join(line + "\n" for line in lines))


def read_calib(path: str | Path) -> dict[str, np.ndarray]:
    """Read ``calib.txt`` into 4x4 matrices ``P0..P3`` and ``Tr``; ``Tr`` is required."""
    path = Path(path)
    calib: dict[str, np.ndarray] = {}
    for n, line in enumerate(_read_text(path, "calibration"), start=1):
        if not line.strip():
            continue
        key, sep, values = line.partition(":")
        if not sep:
            raise DataFormatError(path, f"line {n}: expected 'KEY: 12 values'")
        if key.strip() in calib:
            raise DataFormatError(path, f"line {n}: {key.strip()} appears twice")
        calib[key.strip()] = _parse_row(path, n, values)
    if "Tr" not in calib:
        raise DataFormatError(path, "no 'Tr' line (Velodyne -> camera 0)")
    check_rigid(path, "Tr", calib["Tr"])  # inverted for every pose (formats.md §2.5)
    return calib


def write_calib(path: str | Path, calib: dict[str, np.ndarray]) -> None:
    """Write ``calib.txt`` in SemanticKITTI's order (``P0..P3``, ``Tr``, then any others)."""
    keys = [k for k in CALIB_KEYS if k in calib] + [k for k in calib if k not in CALIB_KEYS]
    lines = [f"{k}: " + " ".join(f"{v:.12e}" for v in calib[k][:3, :4].ravel()) for k in keys]
    write_atomic(path, "".join(line + "\n" for line in lines))


def lidar_poses(
    camera_poses: Float[np.ndarray, "S 4 4"], tr: Float[np.ndarray, "4 4"]
) -> Float[np.ndarray, "S 4 4"]:
    """LiDAR poses ``T_i = Tr^-1 P_i Tr`` (formats.md §2.5): scan-i LiDAR -> scan-0 LiDAR."""
    return np.linalg.inv(tr)[None] @ camera_poses @ tr[None]


def transform_points(
    pose: Float[np.ndarray, "4 4"], xyz: Float[np.ndarray, "N 3"]
) -> Float[np.ndarray, "N 3"]:
    """Apply a 4x4 rigid transform to points."""
    return xyz @ pose[:3, :3].T + pose[:3, 3]


def sequence_dir(root: str | Path, sequence: str) -> Path:
    """``root/sequences/<sequence>``; a missing folder is an error naming it."""
    require_finished(root)  # a folder `cowin generate` left unfinished is not a dataset
    path = Path(root) / "sequences" / sequence
    if not path.is_dir():
        raise DataFormatError(path, "sequence folder not found")
    return path


def scan_ids(seq_dir: Path) -> list[str]:
    """The sorted scan ids (file stems) of ``velodyne/``."""
    velodyne = seq_dir / "velodyne"
    if not velodyne.is_dir():
        raise DataFormatError(velodyne, "velodyne folder not found")
    return sorted(p.stem for p in velodyne.glob("*.bin"))


def sequence_poses(seq_dir: Path, ids: list[str]) -> Float[np.ndarray, "S 4 4"]:
    """LiDAR poses of the scans ``ids``, in that order; a scan without a pose is an error.

    Line ``i`` of ``poses.txt`` is the pose of scan number ``i`` (§2.5), so a sequence folder
    holding only some scans (e.g. 000100-000102) still gets each scan's own pose.
    """
    calib = read_calib(seq_dir / "calib.txt")
    poses = read_poses(seq_dir / "poses.txt")
    lines = [int(scan) if scan.isdigit() else n for n, scan in enumerate(ids)]
    if lines and max(lines) >= len(poses):
        raise DataFormatError(
            seq_dir / "poses.txt",
            f"{len(poses)} poses but the sequence has {len(ids)} scans, up to {ids[-1]}",
        )
    return lidar_poses(poses[lines], calib["Tr"])


def read_scan(
    seq_dir: Path, scan_id: str, *, labelled: bool = True
) -> tuple[Float32[np.ndarray, "N 4"], UInt32[np.ndarray, " N"] | None]:
    """Points and labels of one scan; non-finite rows are dropped from both, with a warning."""
    bin_path = seq_dir / "velodyne" / f"{scan_id}.bin"
    points = read_bin_points(bin_path, drop_non_finite=False)
    labels = None
    label_path = seq_dir / "labels" / f"{scan_id}.label"
    if labelled:
        labels = read_label_file(label_path, len(points))
    finite = finite_rows(bin_path, points)
    if not finite.all():
        points = points[finite]
        labels = None if labels is None else labels[finite]
    return points, labels


def vehicle_keys(
    labels: UInt32[np.ndarray, " N"],
) -> tuple[Int[np.ndarray, " N"], Bool[np.ndarray, " N"]]:
    """Per point, the packed object key ``class << 16 | instance`` (-1 if none) and 'moving'.

    The class is the canonical static raw id (moving ids folded onto static ones, §2.8 step 2).
    Instance id 0 means "no instance" and gets no key.
    """
    semantic = (labels & 0xFFFF).astype(np.int64)
    instance = (labels >> 16).astype(np.int64)
    canonical = semantic.copy()
    for moving, static in MOVING_TO_STATIC.items():
        canonical[semantic == moving] = static
    is_vehicle = np.isin(canonical, list(VEHICLE_NAMES)) & (instance > 0)
    keys = np.where(is_vehicle, (canonical << 16) | instance, -1)
    moving_mask = is_vehicle & np.isin(semantic, list(MOVING_TO_STATIC))
    return keys, moving_mask


def key_name(key: int) -> str:
    """The track id of a packed key, e.g. ``"car:123"``."""
    return f"{VEHICLE_NAMES[key >> 16]}:{key & 0xFFFF}"


def write_scan(
    seq_dir: Path,
    scan_id: str,
    points: Float32[np.ndarray, "N 4"],
    labels: UInt32[np.ndarray, " N"] | None,
) -> None:
    """Write ``velodyne/<id>.bin`` and, where given, ``labels/<id>.label``."""
    write_bin_points(seq_dir / "velodyne" / f"{scan_id}.bin", points)
    if labels is not None:
        write_label_file(seq_dir / "labels" / f"{scan_id}.label", labels)


def camera_poses(
    lidar_poses_: Float[np.ndarray, "S 4 4"], tr: Float[np.ndarray, "4 4"]
) -> Float[np.ndarray, "S 4 4"]:
    """The inverse of `lidar_poses`: ``P_i = Tr T_i Tr^-1`` (for writing ``poses.txt``)."""
    return tr[None] @ lidar_poses_ @ np.linalg.inv(tr)[None]


def group_rows(keys: Int[np.ndarray, " N"]) -> list[tuple[int, Int[np.ndarray, " P"]]]:
    """``(key, sorted row indices)`` for every distinct key (empty input: no groups)."""
    if len(keys) == 0:
        return []
    order = np.argsort(keys, kind="stable")
    unique, start = np.unique(keys[order], return_index=True)
    return [(int(k), rows) for k, rows in zip(unique, np.split(order, start[1:]), strict=True)]
