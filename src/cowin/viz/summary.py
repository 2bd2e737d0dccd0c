"""What ``cowin inspect`` reports per frame: points, and per instance its box, mask cells, points.

Mask cells follow the project's footprint rule (conventions.py): the footprint is rasterised with
`cowin.geometry.rasterize_polygon` on a BEV grid whose cells are aligned to the LiDAR origin (cell
edges at multiples of ``cell_size``) and which covers the footprint, so the count equals what any
origin-aligned training grid of that cell size would give for the instance.
"""

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from jaxtyping import Float

from cowin.data.frame import Frame, Instance
from cowin.geometry import BevGrid, rasterize_polygon


@dataclass(frozen=True, kw_only=True)
class InstanceSummary:
    """One instance as ``cowin inspect`` prints it (LiDAR frame, metres, radians)."""

    class_name: str
    center: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float
    mask_cells: int
    num_points: int

    def to_json(self) -> dict[str, Any]:
        return {
            "class": self.class_name,
            "center": list(self.center),
            "size": list(self.size),
            "yaw": self.yaw,
            "mask_cells": self.mask_cells,
            "num_points": self.num_points,
        }


@dataclass(frozen=True, kw_only=True)
class FrameSummary:
    points: int
    instances: tuple[InstanceSummary, ...]

    def to_json(self) -> dict[str, Any]:
        return {"points": self.points, "instances": [inst.to_json() for inst in self.instances]}


def origin_aligned_grid(polygon: Float[np.ndarray, "V 2"], cell_size: float) -> BevGrid:
    """The smallest grid with cell edges at multiples of ``cell_size`` that covers ``polygon``."""
    low = np.floor(polygon.min(axis=0) / cell_size).astype(int)
    high = np.maximum(np.ceil(polygon.max(axis=0) / cell_size).astype(int), low + 1)
    return BevGrid(
        x_range=(low[0] * cell_size, high[0] * cell_size),
        y_range=(low[1] * cell_size, high[1] * cell_size),
        cell_size=cell_size,
    )


def instance_mask_cells(footprint: Float[np.ndarray, "V 2"], cell_size: float) -> int:
    """Number of origin-aligned BEV cells whose centre lies inside the footprint."""
    grid = origin_aligned_grid(footprint, cell_size)
    return int(np.count_nonzero(rasterize_polygon(grid, footprint)))


def _xyz(values: Float[np.ndarray, " 3"]) -> tuple[float, float, float]:
    x, y, z = (round(float(v), 4) for v in values)
    return x, y, z


def summarize_instance(instance: Instance, cell_size: float) -> InstanceSummary:
    box = instance.box
    return InstanceSummary(
        class_name=instance.class_name,
        center=_xyz(box[:3]),
        size=_xyz(box[3:6]),
        yaw=round(float(box[6]), 4),
        mask_cells=instance_mask_cells(instance.footprint, cell_size),
        num_points=instance.num_points,
    )


def summarize_frame(frame: Frame, cell_size: float = 0.2) -> FrameSummary:
    """The point count and one `InstanceSummary` per instance, in the frame's order."""
    if not (cell_size > 0 and math.isfinite(cell_size)):
        raise ValueError(f"cell_size must be a positive number, got {cell_size}")
    return FrameSummary(
        points=len(frame.points),
        instances=tuple(summarize_instance(inst, cell_size) for inst in frame.instances),
    )
