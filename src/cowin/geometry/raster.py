"""Rasterising footprint polygons into BEV instance masks (conventions.py: the footprint rule).

A cell belongs to a polygon when its centre is inside it, by the even-odd rule with half-open
boundaries, so polygons that tile the plane share no cell. Work per polygon is limited to its
bounding window of cells; no Python loop over cells.
"""

import numpy as np
from jaxtyping import Bool, Float, Int

from cowin.geometry.grid import BevGrid
from cowin.validate import check_allocation


def points_in_polygon(
    xy: Float[np.ndarray, "N 2"], polygon: Float[np.ndarray, "V 2"]
) -> Bool[np.ndarray, " N"]:
    """Even-odd test of each point against a simple polygon (any orientation), half-open edges."""
    x, y = xy[:, 0:1], xy[:, 1:2]  # (N, 1)
    x0, y0 = polygon[None, :, 0], polygon[None, :, 1]  # (1, V)
    x1, y1 = np.roll(x0, -1, axis=1), np.roll(y0, -1, axis=1)
    straddles = (y0 > y) != (y1 > y)  # (N, V): the edge crosses the horizontal line through y
    # Each edge is evaluated from its lower end, so two polygons that share an edge (walked in
    # opposite directions) round its crossings identically and never both claim, or both miss, a
    # point on it.
    up = y0 <= y1
    xa, ya = np.where(up, x0, x1), np.where(up, y0, y1)
    xb, yb = np.where(up, x1, x0), np.where(up, y1, y0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = xa + (y - ya) * (xb - xa) / (yb - ya)
    crossings = straddles & (x < x_cross)
    return (np.count_nonzero(crossings, axis=1) % 2) == 1


def _window(grid: BevGrid, polygon: Float[np.ndarray, "V 2"]) -> tuple[slice, slice] | None:
    """The rows and columns whose centres may fall inside ``polygon``'s bounding box.

    One cell of slack on each side: the division here and the centres of `BevGrid.x_centres`
    round differently, and a centre exactly on the polygon's low edge belongs to it.
    """
    size = grid.cell_size
    col0 = int(np.ceil((polygon[:, 0].min() - grid.x_range[0]) / size - 0.5)) - 1
    col1 = int(np.floor((polygon[:, 0].max() - grid.x_range[0]) / size - 0.5)) + 2
    row0 = int(np.ceil((polygon[:, 1].min() - grid.y_range[0]) / size - 0.5)) - 1
    row1 = int(np.floor((polygon[:, 1].max() - grid.y_range[0]) / size - 0.5)) + 2
    col0, row0 = max(col0, 0), max(row0, 0)
    col1, row1 = min(col1, grid.nx), min(row1, grid.ny)
    if col0 >= col1 or row0 >= row1:
        return None
    return slice(row0, row1), slice(col0, col1)


def _paint(grid: BevGrid, polygon: Float[np.ndarray, "V 2"], mask: Bool[np.ndarray, "Y X"]) -> None:
    """Set the cells of ``mask`` whose centres lie inside ``polygon``, touching only its window."""
    window = _window(grid, polygon)
    if window is None or len(polygon) < 3:
        return
    rows, cols = window
    cx, cy = np.meshgrid(grid.x_centres()[cols], grid.y_centres()[rows])  # (y, x) like the map
    inside = points_in_polygon(np.stack([cx.ravel(), cy.ravel()], axis=1), polygon)
    mask[rows, cols] = inside.reshape(cx.shape)


def rasterize_polygon(grid: BevGrid, polygon: Float[np.ndarray, "V 2"]) -> Bool[np.ndarray, "Y X"]:
    """The footprint mask ``(Y, X)`` of one polygon in metres."""
    check_allocation("a BEV mask", grid.shape, 1)  # a grid fitted to an absurd polygon
    mask = np.zeros(grid.shape, dtype=bool)
    _paint(grid, polygon, mask)
    return mask


def rasterize_polygons(
    grid: BevGrid, polygons: list[Float[np.ndarray, "V 2"]]
) -> Bool[np.ndarray, "M Y X"]:
    """One boolean mask per polygon, ``(M, Y, X)``; overlapping polygons may share cells."""
    check_allocation("BEV masks", (len(polygons), *grid.shape), 1)
    masks = np.zeros((len(polygons), *grid.shape), dtype=bool)
    for m, polygon in enumerate(polygons):
        _paint(grid, polygon, masks[m])
    return masks


def instance_id_map(masks: Bool[np.ndarray, "M Y X"]) -> Int[np.ndarray, "Y X"]:
    """Collapse masks to one id map: 0 background, ``m + 1`` for mask m (later masks win)."""
    ids = np.zeros(masks.shape[1:], dtype=np.int32)
    for m in range(len(masks)):
        ids[masks[m]] = m + 1
    return ids
