"""The region of interest and the BEV grid: metres <-> cells (rows are y, columns are x).

`GridConfig` is the one place a config writes them (``model.grid``): the encoders, the targets,
post-processing and evaluation all read the same ROI and cell size from it (§3.1).
"""

import math
from dataclasses import dataclass

import numpy as np
from jaxtyping import Bool, Float, Int

from cowin.errors import ConfigError

MAX_ROI_M = 1000.0  # the largest |coordinate| of a model's region of interest


@dataclass(frozen=True, kw_only=True)
class Roi:
    """An axis-aligned region of interest in the LiDAR frame, metres, open intervals (§3.1)."""

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    z_range: tuple[float, float]

    def __post_init__(self) -> None:
        for name in ("x_range", "y_range", "z_range"):
            low, high = getattr(self, name)
            if not low < high:
                raise ConfigError(
                    f"roi.{name} must be (low, high) with low < high, got {low, high}"
                )

    def contains(self, points: Float[np.ndarray, "N _D"]) -> Bool[np.ndarray, " N"]:
        """The paper's P_roi filter: strict inequalities on x, y and z (§3.1)."""
        x, y, z = points[:, 0], points[:, 1], points[:, 2]
        return (
            (x > self.x_range[0])
            & (x < self.x_range[1])
            & (y > self.y_range[0])
            & (y < self.y_range[1])
            & (z > self.z_range[0])
            & (z < self.z_range[1])
        )


def _cells(low: float, high: float, cell: float, axis: str) -> int:
    count = (high - low) / cell
    if not math.isfinite(count):  # an infinite or NaN bound (round() would raise on it)
        raise ConfigError(f"{axis} range ({low}, {high}) with {cell} m cells is not finite")
    rounded = round(count)
    if rounded < 1 or not math.isclose(count, rounded, rel_tol=0.0, abs_tol=1e-6):
        raise ConfigError(f"{axis} extent {high - low} m is not a whole number of {cell} m cells")
    return int(rounded)


@dataclass(frozen=True, kw_only=True)
class BevGrid:
    """A BEV raster over ``x_range x y_range`` with square cells of ``cell_size`` metres.

    The shape is derived, never stored: ``(ny, nx)``; cell (row, col) covers
    ``y in [y_min + row*cell, y_min + (row+1)*cell)`` and the same for x and col.
    """

    x_range: tuple[float, float]
    y_range: tuple[float, float]
    cell_size: float

    def __post_init__(self) -> None:
        if not self.cell_size > 0:
            raise ConfigError(f"cell_size must be positive, got {self.cell_size}")
        _cells(*self.x_range, self.cell_size, "x")
        _cells(*self.y_range, self.cell_size, "y")

    @classmethod
    def from_roi(cls, roi: Roi, cell_size: float) -> "BevGrid":
        return cls(x_range=roi.x_range, y_range=roi.y_range, cell_size=cell_size)

    @property
    def nx(self) -> int:
        return _cells(*self.x_range, self.cell_size, "x")

    @property
    def ny(self) -> int:
        return _cells(*self.y_range, self.cell_size, "y")

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``: rows along y, columns along x."""
        return (self.ny, self.nx)

    @property
    def cell_area(self) -> float:
        return self.cell_size * self.cell_size

    def cell_of(self, xy: Float[np.ndarray, "N _D"]) -> Int[np.ndarray, "N 2"]:
        """``(row, col)`` of the cell holding each point (may lie outside the grid)."""
        col = np.floor((xy[:, 0] - self.x_range[0]) / self.cell_size).astype(np.int64)
        row = np.floor((xy[:, 1] - self.y_range[0]) / self.cell_size).astype(np.int64)
        return np.stack([row, col], axis=1)

    def inside(self, cells: Int[np.ndarray, "N 2"]) -> Bool[np.ndarray, " N"]:
        """Whether each ``(row, col)`` lies on the grid."""
        return (
            (cells[:, 0] >= 0)
            & (cells[:, 0] < self.ny)
            & (cells[:, 1] >= 0)
            & (cells[:, 1] < self.nx)
        )

    def centre_of(self, cells: Int[np.ndarray, "N 2"]) -> Float[np.ndarray, "N 2"]:
        """``(x, y)`` in metres of the centre of each ``(row, col)`` cell."""
        x = self.x_range[0] + (cells[:, 1] + 0.5) * self.cell_size
        y = self.y_range[0] + (cells[:, 0] + 0.5) * self.cell_size
        return np.stack([x, y], axis=1)

    def x_centres(self) -> Float[np.ndarray, " X"]:
        return self.x_range[0] + (np.arange(self.nx) + 0.5) * self.cell_size

    def y_centres(self) -> Float[np.ndarray, " Y"]:
        return self.y_range[0] + (np.arange(self.ny) + 0.5) * self.cell_size


@dataclass(frozen=True, kw_only=True)
class GridConfig:
    """The model's ROI and square BEV cells (``model.grid``). Defaults: KITTI, Fig. 3, 400 x 400."""

    x_range: tuple[float, float] = (0.0, 80.0)  # metres, LiDAR frame
    y_range: tuple[float, float] = (-40.0, 40.0)
    z_range: tuple[float, float] = (-3.0, 1.0)
    cell_size: float = 0.2  # metres per BEV cell, along x and y alike

    def __post_init__(self) -> None:
        for name in ("x_range", "y_range", "z_range"):
            low, high = getattr(self, name)
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ConfigError(
                    f"model.grid.{name} must be finite (low, high) with low < high, got {low, high}"
                )
            if max(abs(low), abs(high)) > MAX_ROI_M:  # a LiDAR sees ~200 m; 1e5 m is a typo
                raise ConfigError(f"model.grid.{name} {low, high} lies beyond +-{MAX_ROI_M:g} m")
        if not (math.isfinite(self.cell_size) and self.cell_size > 0):
            raise ConfigError(f"model.grid.cell_size must be positive, got {self.cell_size}")
        for name in ("x_range", "y_range"):
            try:
                _cells(*getattr(self, name), self.cell_size, name[0])
            except ConfigError as err:  # say which key to change
                raise ConfigError(f"model.grid.{name}: {err}") from None

    @property
    def roi(self) -> Roi:
        return Roi(x_range=self.x_range, y_range=self.y_range, z_range=self.z_range)

    @property
    def bev(self) -> BevGrid:
        return BevGrid.from_roi(self.roi, self.cell_size)
