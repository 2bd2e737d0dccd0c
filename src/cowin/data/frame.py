"""The one `Frame` type that every loader (and the synthetic world) returns.

Everything is in the LiDAR frame (conventions.py). Footprints are polygons in metres; a BEV mask is
derived from a polygon with `cowin.geometry.rasterize_polygon` and the project's footprint rule.
"""

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from jaxtyping import Float, Float32, Int

from cowin.data.calib import KittiCalib
from cowin.geometry.rect import polygon_area

FootprintKind = Literal["observed", "complete"]


@dataclass(frozen=True, kw_only=True)
class Instance:
    """One labelled object of a frame.

    ``footprint`` is the instance's best footprint: ``complete`` (from a 3D box, or from points
    aggregated over a sequence) or only ``observed`` (from this scan's points). Where both are
    known, ``observed_footprint`` holds the scan's own one, for the boundary-completion
    analysis (§3.3).
    """

    class_name: str
    box: Float[np.ndarray, " 7"]
    footprint: Float[np.ndarray, "V 2"]
    footprint_kind: FootprintKind
    point_indices: Int[np.ndarray, " P"]
    track_id: str = ""
    observed_footprint: Float[np.ndarray, "V2 2"] | None = None
    truncation: float | None = None  # KITTI: 0 (inside the image) .. 1 (leaving it)
    occlusion: int | None = None  # KITTI: 0 visible, 1 partly, 2 largely occluded, 3 unknown
    alpha: float | None = None  # KITTI observation angle
    bbox_2d: Float[np.ndarray, " 4"] | None = None  # KITTI image_2 box (left, top, right, bottom)
    difficulty: int | None = None  # Waymo detection difficulty as stored (0 unset, 1, 2)
    in_camera_fov: bool | None = None
    score: float | None = None  # predictions only

    @property
    def num_points(self) -> int:
        return len(self.point_indices)

    @property
    def visibility(self) -> float | None:
        """Observed / complete footprint area, where both are known (§3.3 boundary completion)."""
        if self.observed_footprint is None or self.footprint_kind != "complete":
            return None
        complete = abs(polygon_area(self.footprint))
        return abs(polygon_area(self.observed_footprint)) / complete if complete > 0 else 0.0


@dataclass(frozen=True, kw_only=True)
class IgnoreRegion:
    """A region whose detections count neither as TP nor FP (KITTI DontCare, Waymo NLZ).

    KITTI DontCare rows carry only an image box (``bbox_2d``); a BEV polygon is set where known.
    """

    kind: str
    polygon: Float[np.ndarray, "V 2"] | None = None
    bbox_2d: Float[np.ndarray, " 4"] | None = None


@dataclass(frozen=True, kw_only=True)
class Frame:
    """One LiDAR scan with its labels, in the LiDAR frame.

    ``points``: ``(N, 4)`` float32 ``x, y, z, intensity``. ``pose``: world-from-LiDAR (4x4) where
    the dataset has poses. ``sources``: the files the frame was read from.
    """

    frame_id: str
    points: Float32[np.ndarray, "N 4"]
    instances: tuple[Instance, ...] = ()
    ignore_regions: tuple[IgnoreRegion, ...] = ()
    sequence: str | None = None
    pose: Float[np.ndarray, "4 4"] | None = None
    calib: KittiCalib | None = None
    sources: tuple[str, ...] = field(default_factory=tuple)

    @property
    def boxes(self) -> Float[np.ndarray, "M 7"]:
        """All instance boxes, ``(M, 7)``."""
        if not self.instances:
            return np.zeros((0, 7))
        return np.stack([inst.box for inst in self.instances])
