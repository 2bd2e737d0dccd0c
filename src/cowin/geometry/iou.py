"""Exact IoU of rotated rectangles in BEV and of z-rotated 3D boxes, vectorised on the CPU.

The intersection area of two convex polygons is computed with Green's theorem: the boundary of
A ∩ B consists of the parts of A's edges inside B and of B's edges inside A, so
``area = 1/2 * sum over those segments of cross(start, end)``. Each edge is clipped against the
other polygon's half-planes (Cyrus-Beck). Edges of A are kept on B's closed boundary and edges of B
only in A's open interior, so a shared edge is counted once (identical boxes give IoU 1 exactly).
"""

import numpy as np
from jaxtyping import Float

from cowin.geometry.boxes import bev_corners

_PARALLEL_TOL = 1e-10  # |sin| of the angle below which two edges count as parallel
_ON_LINE_TOL = 1e-9  # m^2: |cross| below which a point counts as on an edge line (metre scale)


def _clipped_edge_area(
    edges_from: Float[np.ndarray, "N M 4 2 2"],
    other: Float[np.ndarray, "N M 4 2"],
    closed: bool,
) -> Float[np.ndarray, "N M"]:
    """Sum of cross(p_lo, p_hi)/2 over the parts of each edge inside the convex CCW ``other``."""
    a0, a1 = edges_from[..., 0, :], edges_from[..., 1, :]  # (N, M, 4, 2)
    d = a1 - a0
    b0 = other
    e = np.roll(other, -1, axis=2) - other  # (N, M, 4, 2) edges of the clipping polygon
    # f(t) = cross(e_j, a0 + t d - b0_j) = num + t * den, inside when f >= 0 (closed) or > 0 (open)
    rel = a0[:, :, :, None, :] - b0[:, :, None, :, :]  # (N, M, 4 edges, 4 half-planes, 2)
    ej = e[:, :, None, :, :]
    num = ej[..., 0] * rel[..., 1] - ej[..., 1] * rel[..., 0]
    den = ej[..., 0] * d[:, :, :, None, 1] - ej[..., 1] * d[:, :, :, None, 0]
    # Nearly parallel edges get the exact parallel treatment, and a point within float noise of an
    # edge line counts as on it: otherwise rounding can count a shared edge twice or not at all.
    length = np.hypot(ej[..., 0], ej[..., 1]) * np.hypot(d[:, :, :, None, 0], d[:, :, :, None, 1])
    parallel = np.abs(den) <= _PARALLEL_TOL * length
    den = np.where(parallel, 0.0, den)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -num / den
    t_lo = np.where(den > 0, t, 0.0).max(axis=3)  # (N, M, 4)
    t_hi = np.where(den < 0, t, 1.0).min(axis=3)
    t_lo = np.clip(t_lo, 0.0, 1.0)
    t_hi = np.clip(t_hi, 0.0, 1.0)
    on_line = np.abs(num) <= _ON_LINE_TOL
    if closed:  # keep A's edges on B's boundary, but only where both interiors lie on one side
        same_direction = ej[..., 0] * d[:, :, :, None, 0] + ej[..., 1] * d[:, :, :, None, 1] > 0
        outside = (num < -_ON_LINE_TOL) | (on_line & ~same_direction)
    else:
        outside = (num < 0) | on_line
    parallel_out = (parallel & outside).any(axis=3)
    keep = (t_hi > t_lo) & ~parallel_out
    p_lo = a0 + t_lo[..., None] * d
    p_hi = a0 + t_hi[..., None] * d
    cross = p_lo[..., 0] * p_hi[..., 1] - p_lo[..., 1] * p_hi[..., 0]
    return 0.5 * np.where(keep, cross, 0.0).sum(axis=2)


def bev_intersection(
    boxes_a: Float[np.ndarray, "N 5"], boxes_b: Float[np.ndarray, "M 5"]
) -> Float[np.ndarray, "N M"]:
    """Pairwise intersection areas (m^2) of BEV boxes ``(x, y, dx, dy, yaw)``."""
    n, m = len(boxes_a), len(boxes_b)
    if n == 0 or m == 0:
        return np.zeros((n, m))
    # Work relative to each pair's mid-point so cross products do not lose precision far away.
    centre = 0.5 * (boxes_a[:, None, :2] + boxes_b[None, :, :2])  # (N, M, 2)
    ca = bev_corners(boxes_a)[:, None] - centre[:, :, None]  # (N, M, 4, 2)
    cb = bev_corners(boxes_b)[None, :] - centre[:, :, None]
    edges_a = np.stack([ca, np.roll(ca, -1, axis=2)], axis=3)  # (N, M, 4, 2, 2)
    edges_b = np.stack([cb, np.roll(cb, -1, axis=2)], axis=3)
    area = _clipped_edge_area(edges_a, cb, closed=True) + _clipped_edge_area(
        edges_b, ca, closed=False
    )
    limit = np.minimum(
        (boxes_a[:, 2] * boxes_a[:, 3])[:, None], (boxes_b[:, 2] * boxes_b[:, 3])[None, :]
    )
    return np.clip(area, 0.0, limit)


def bev_iou(
    boxes_a: Float[np.ndarray, "N 5"], boxes_b: Float[np.ndarray, "M 5"]
) -> Float[np.ndarray, "N M"]:
    """Pairwise IoU of rotated BEV rectangles ``(x, y, dx, dy, yaw)``."""
    inter = bev_intersection(boxes_a, boxes_b)
    area_a = (boxes_a[:, 2] * boxes_a[:, 3])[:, None]
    area_b = (boxes_b[:, 2] * boxes_b[:, 3])[None, :]
    union = area_a + area_b - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)


def iou_3d(
    boxes_a: Float[np.ndarray, "N 7"], boxes_b: Float[np.ndarray, "M 7"]
) -> Float[np.ndarray, "N M"]:
    """Pairwise 3D IoU of boxes rotated about z: BEV intersection times the z overlap."""
    inter_bev = bev_intersection(boxes_a[:, [0, 1, 3, 4, 6]], boxes_b[:, [0, 1, 3, 4, 6]])
    za0, za1 = boxes_a[:, 2] - boxes_a[:, 5] / 2, boxes_a[:, 2] + boxes_a[:, 5] / 2
    zb0, zb1 = boxes_b[:, 2] - boxes_b[:, 5] / 2, boxes_b[:, 2] + boxes_b[:, 5] / 2
    dz = np.clip(np.minimum(za1[:, None], zb1[None]) - np.maximum(za0[:, None], zb0[None]), 0, None)
    inter = inter_bev * dz
    vol_a = np.prod(boxes_a[:, 3:6], axis=1)[:, None]
    vol_b = np.prod(boxes_b[:, 3:6], axis=1)[None, :]
    union = vol_a + vol_b - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
