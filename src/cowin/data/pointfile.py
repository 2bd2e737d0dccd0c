"""KITTI-style ``.bin`` point files: flat little-endian float32 ``(x, y, z, intensity)`` rows."""

from pathlib import Path

import numpy as np
from jaxtyping import Bool, Float32

from cowin.errors import DataFormatError, warn_data
from cowin.files import check_file, open_file, write_atomic

POINT_BYTES = 16  # 4 float32 per point


def finite_rows(path: str | Path, points: Float32[np.ndarray, "N 4"]) -> Bool[np.ndarray, " N"]:
    """Rows whose values are all finite; warns with the count of the others."""
    finite = np.isfinite(points).all(axis=1)
    dropped = int(len(points) - np.count_nonzero(finite))
    if dropped:
        warn_data(f"{path}: dropped {dropped} points with NaN or Inf values")
    return finite


def read_bin_points(
    path: str | Path, *, drop_non_finite: bool = True
) -> Float32[np.ndarray, "N 4"]:
    """Read a ``.bin`` scan; a size that is not a multiple of 16 bytes is an error.

    Non-finite rows are dropped with a warning (``drop_non_finite=False`` keeps them, for callers
    that must stay aligned with a per-point label file and drop them together).
    """
    path = Path(path)
    size = check_file(path, "point file")
    if size % POINT_BYTES:
        raise DataFormatError(
            path,
            f"size {size} bytes is not a multiple of {POINT_BYTES} (x, y, z, intensity float32)",
        )
    if not size:  # no genuine scan is empty: say so rather than report 0 points silently
        warn_data(f"{path}: empty point file (0 points)")
    with open_file(path, "point file") as handle:
        points = np.fromfile(handle, dtype="<f4").reshape(-1, 4)
    if drop_non_finite and not np.isfinite(points).all():  # the row filter costs ~3 ms per scan
        points = points[finite_rows(path, points)]
    return points.astype(np.float32, copy=False)


def write_bin_points(path: str | Path, points: Float32[np.ndarray, "N 4"]) -> None:
    """Write a ``.bin`` scan (little-endian float32, no header), atomically."""
    write_atomic(path, np.ascontiguousarray(points, dtype="<f4").tobytes())
