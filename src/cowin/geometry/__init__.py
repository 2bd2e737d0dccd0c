"""Geometry shared by data, losses and eval: ROI, BEV grid, boxes, rasters, IoU, rectangles."""

from cowin.geometry.boxes import (
    bev_corners,
    box_corners_3d,
    points_in_box,
    points_in_boxes,
    rotate_boxes_z,
)
from cowin.geometry.grid import BevGrid, GridConfig, Roi
from cowin.geometry.inside import point_indices_in_boxes
from cowin.geometry.iou import bev_intersection, bev_iou, iou_3d
from cowin.geometry.raster import (
    instance_id_map,
    points_in_polygon,
    rasterize_polygon,
    rasterize_polygons,
)
from cowin.geometry.rect import (
    cell_corners,
    convex_hull,
    hull_min_area_rect,
    hulls_min_area_rects,
    lattice_hull,
    mask_cell_corners,
    mask_min_area_rect,
    min_area_rect,
    polygon_area,
)

__all__ = [
    "BevGrid",
    "GridConfig",
    "Roi",
    "bev_corners",
    "bev_intersection",
    "bev_iou",
    "box_corners_3d",
    "cell_corners",
    "convex_hull",
    "hull_min_area_rect",
    "hulls_min_area_rects",
    "instance_id_map",
    "iou_3d",
    "lattice_hull",
    "mask_cell_corners",
    "mask_min_area_rect",
    "min_area_rect",
    "point_indices_in_boxes",
    "points_in_box",
    "points_in_boxes",
    "points_in_polygon",
    "polygon_area",
    "rasterize_polygon",
    "rasterize_polygons",
    "rotate_boxes_z",
]
