"""Polygons and the minimum-area oriented rectangle of a point set or a BEV mask."""

import numpy as np
from jaxtyping import Bool, Float, Int
from scipy.spatial import ConvexHull, QhullError

from cowin.geometry.grid import BevGrid


def polygon_area(polygon: Float[np.ndarray, "V 2"]) -> float:
    """Signed shoelace area: positive for counter-clockwise vertices."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def unique_points(points: Float[np.ndarray, "N 2"]) -> Float[np.ndarray, "U 2"]:
    """``np.unique(points, axis=0)``, the same rows in the same (x, then y) order, without its
    structured-dtype sort: that sort was two thirds of a BEV mask's hull (issue 11)."""
    if len(points) == 0:
        return points.reshape(0, 2)
    ordered = points[np.lexsort((points[:, 1], points[:, 0]))]
    new = np.empty(len(ordered), dtype=bool)
    new[0] = True
    np.any(ordered[1:] != ordered[:-1], axis=1, out=new[1:])
    return ordered[new]


def convex_hull(points: Float[np.ndarray, "N 2"]) -> Float[np.ndarray, "V 2"]:
    """Counter-clockwise convex hull; degenerate sets (< 3 points, collinear): their extremes."""
    unique = unique_points(points)
    if len(unique) >= 3:
        try:
            hull = ConvexHull(unique)
            return unique[hull.vertices]  # scipy gives 2D hulls counter-clockwise
        except QhullError:
            pass
    if len(unique) <= 1:
        return unique
    direction = unique[-1] - unique[0]
    order = np.argsort(unique @ direction)
    return unique[[order[0], order[-1]]]


def min_area_rect(points: Float[np.ndarray, "N 2"]) -> Float[np.ndarray, " 5"]:
    """The minimum-area rectangle ``(x, y, length, width, yaw)`` enclosing ``points``.

    ``length >= width`` and ``yaw`` (the direction of the longer side) lies in [-pi/2, pi/2): the
    rectangle alone cannot tell front from back; `cowin.inference` resolves the heading.
    """
    return hull_min_area_rect(convex_hull(points))


def hull_min_area_rect(hull: Float[np.ndarray, "V 2"]) -> Float[np.ndarray, " 5"]:
    """`min_area_rect` of a convex polygon's vertices (`convex_hull`'s output), by calipers."""
    if len(hull) == 1:
        return np.array([hull[0, 0], hull[0, 1], 0.0, 0.0, 0.0])
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2))  # calipers
    cos, sin = np.cos(angles), np.sin(angles)
    u = hull[:, 0:1] * cos + hull[:, 1:2] * sin  # (V, A) coordinate along each candidate axis
    v = -hull[:, 0:1] * sin + hull[:, 1:2] * cos
    extent_u = u.max(axis=0) - u.min(axis=0)
    extent_v = v.max(axis=0) - v.min(axis=0)
    best = int(np.argmin(extent_u * extent_v))
    mid_u = 0.5 * (u[:, best].max() + u[:, best].min())
    mid_v = 0.5 * (v[:, best].max() + v[:, best].min())
    c, s = cos[best], sin[best]
    centre = np.array([mid_u * c - mid_v * s, mid_u * s + mid_v * c])
    length, width, yaw = extent_u[best], extent_v[best], angles[best]
    if width > length:
        length, width, yaw = width, length, yaw + np.pi / 2
    yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2
    return np.array([centre[0], centre[1], length, width, yaw])


def mask_cell_corners(grid: BevGrid, mask: Bool[np.ndarray, "Y X"]) -> Float[np.ndarray, "N 2"]:
    """The metre coordinates of the four corners of every cell in ``mask``."""
    return cell_corners(grid, *np.nonzero(mask))


def cell_corners(
    grid: BevGrid, rows: Int[np.ndarray, " N"], cols: Int[np.ndarray, " N"]
) -> Float[np.ndarray, "M 2"]:
    """The metre coordinates of the four corners of the cells ``(rows, cols)``: (4N, 2)."""
    size = grid.cell_size
    x0 = grid.x_range[0] + cols * size
    y0 = grid.y_range[0] + rows * size
    xs = np.concatenate([x0, x0 + size, x0 + size, x0])
    ys = np.concatenate([y0, y0, y0 + size, y0 + size])
    return np.stack([xs, ys], axis=1).astype(np.float64)


def mask_min_area_rect(grid: BevGrid, mask: Bool[np.ndarray, "Y X"]) -> Float[np.ndarray, " 5"]:
    """The oriented rectangle of a BEV mask: ``min_area_rect`` of its cells' corners (metres)."""
    if not mask.any():
        raise ValueError("mask_min_area_rect needs a non-empty mask")
    return min_area_rect(mask_cell_corners(grid, mask))
