"""KITTI object calibration (formats.md §1.4): the camera model shared by loaders, writers and eval.

``image = P2 · R0_rect · Tr_velo_to_cam · lidar`` (homogeneous). The file has seven ``KEY: values``
lines: P0..P3 (3x4), R0_rect (3x3), Tr_velo_to_cam (3x4), Tr_imu_to_velo (3x4).
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from jaxtyping import Float

from cowin.errors import DataFormatError
from cowin.files import read_text
from cowin.validate import check_projection, check_rigid

_SHAPES: dict[str, tuple[int, int]] = {
    "P0": (3, 4),
    "P1": (3, 4),
    "P2": (3, 4),
    "P3": (3, 4),
    "R0_rect": (3, 3),
    "Tr_velo_to_cam": (3, 4),
    "Tr_imu_to_velo": (3, 4),
}
_REQUIRED = ("P2", "R0_rect", "Tr_velo_to_cam")


def _homogeneous(matrix: Float[np.ndarray, "R C"]) -> Float[np.ndarray, "4 4"]:
    out = np.eye(4)
    out[: matrix.shape[0], : matrix.shape[1]] = matrix
    return out


@dataclass(frozen=True, kw_only=True)
class KittiCalib:
    """One frame's calibration; extra matrices (P0, P1, P3, Tr_imu_to_velo) are kept for writing."""

    P2: Float[np.ndarray, "3 4"]
    R0_rect: Float[np.ndarray, "3 3"]
    Tr_velo_to_cam: Float[np.ndarray, "3 4"]
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def lidar_to_rect_matrix(self) -> Float[np.ndarray, "4 4"]:
        """``R0_rect(4x4) · Tr_velo_to_cam(4x4)`` (formats.md §1.5 step 1)."""
        return _homogeneous(self.R0_rect) @ _homogeneous(self.Tr_velo_to_cam)

    def lidar_to_rect(self, points: Float[np.ndarray, "N 3"]) -> Float[np.ndarray, "N 3"]:
        homog = np.concatenate([points[:, :3], np.ones((len(points), 1))], axis=1)
        return (homog @ self.lidar_to_rect_matrix.T)[:, :3]

    def rect_to_lidar(self, points: Float[np.ndarray, "N 3"]) -> Float[np.ndarray, "N 3"]:
        homog = np.concatenate([points[:, :3], np.ones((len(points), 1))], axis=1)
        return (homog @ np.linalg.inv(self.lidar_to_rect_matrix).T)[:, :3]

    def rect_to_image(
        self, points: Float[np.ndarray, "N 3"]
    ) -> tuple[Float[np.ndarray, "N 2"], Float[np.ndarray, " N"]]:
        """Pixel coordinates ``(u, v)`` in image_2 and the depth (camera z) of each point."""
        homog = np.concatenate([points[:, :3], np.ones((len(points), 1))], axis=1)
        projected = homog @ self.P2.T  # (N, 3)
        depth = projected[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = projected[:, :2] / depth[:, None]
        return uv, depth

    def lidar_to_image(
        self, points: Float[np.ndarray, "N 3"]
    ) -> tuple[Float[np.ndarray, "N 2"], Float[np.ndarray, " N"]]:
        return self.rect_to_image(self.lidar_to_rect(points))

    @classmethod
    def from_file(cls, path: str | Path) -> "KittiCalib":
        path = Path(path)
        matrices: dict[str, np.ndarray] = {}
        for number, line in enumerate(read_text(path, "calibration file").splitlines(), start=1):
            if not line.strip():
                continue
            key, sep, values = line.partition(":")
            key = key.strip()
            if not sep or key not in _SHAPES:
                raise DataFormatError(path, f"line {number}: unknown calibration entry {key!r}")
            if key in matrices:  # which of the two would a reader use? neither, say so
                raise DataFormatError(path, f"line {number}: {key} appears twice")
            try:
                numbers = np.array([float(v) for v in values.split()])
            except ValueError:
                raise DataFormatError(path, f"line {number}: {key} holds a non-number") from None
            rows, cols = _SHAPES[key]
            if numbers.size != rows * cols or not np.all(np.isfinite(numbers)):
                raise DataFormatError(
                    path,
                    f"line {number}: {key} needs {rows * cols} finite values, got {numbers.size}",
                )
            matrices[key] = numbers.reshape(rows, cols)
        missing = [key for key in _REQUIRED if key not in matrices]
        if missing:
            raise DataFormatError(path, f"missing calibration entries {', '.join(missing)}")
        # Every later use inverts or projects with these: a singular one must fail here.
        check_projection(path, "P2", matrices["P2"])
        check_rigid(path, "R0_rect", matrices["R0_rect"])
        check_rigid(path, "Tr_velo_to_cam", matrices["Tr_velo_to_cam"])
        extra = {k: v for k, v in matrices.items() if k not in _REQUIRED}
        return cls(
            P2=matrices["P2"],
            R0_rect=matrices["R0_rect"],
            Tr_velo_to_cam=matrices["Tr_velo_to_cam"],
            extra=extra,
        )

    def to_text(self) -> str:
        """The file text, in KITTI's key order; absent extras are written as P2 / zeros."""
        values = {"P2": self.P2, "R0_rect": self.R0_rect, "Tr_velo_to_cam": self.Tr_velo_to_cam}
        lines = []
        for key, shape in _SHAPES.items():
            default = self.P2 if key.startswith("P") else np.zeros(shape)
            matrix = values.get(key, self.extra.get(key, default))
            lines.append(f"{key}: " + " ".join(f"{v:.12e}" for v in matrix.ravel()))
        return "\n".join(lines) + "\n"
