"""Box math in the LiDAR frame: corners, footprints, points inside (conventions.py: box layout)."""

import numpy as np
from jaxtyping import Bool, Float

from cowin.conventions import wrap_angle
from cowin.geometry.inside import point_indices_in_boxes


def bev_corners(boxes: Float[np.ndarray, "M 5"]) -> Float[np.ndarray, "M 4 2"]:
    """Footprint corners of BEV boxes ``(x, y, dx, dy, yaw)``, counter-clockwise.

    Order: front-left, rear-left, rear-right, front-right (front = +dx/2 along the heading).
    """
    x, y, dx, dy, yaw = (boxes[:, i] for i in range(5))
    local = np.array([[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]])  # (4, 2) unit box
    lx = local[None, :, 0] * dx[:, None]  # (M, 4)
    ly = local[None, :, 1] * dy[:, None]
    cos, sin = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    cx = x[:, None] + cos * lx - sin * ly
    cy = y[:, None] + sin * lx + cos * ly
    return np.stack([cx, cy], axis=-1)


def box_corners_3d(boxes: Float[np.ndarray, "M 7"]) -> Float[np.ndarray, "M 8 3"]:
    """The 8 corners of 3D boxes: the 4 bottom corners (``bev_corners`` order), then the 4 top."""
    footprint = bev_corners(boxes[:, [0, 1, 3, 4, 6]])  # (M, 4, 2)
    bottom = (boxes[:, 2] - boxes[:, 5] / 2)[:, None, None]
    top = (boxes[:, 2] + boxes[:, 5] / 2)[:, None, None]
    low = np.concatenate([footprint, np.broadcast_to(bottom, (len(boxes), 4, 1))], axis=2)
    high = np.concatenate([footprint, np.broadcast_to(top, (len(boxes), 4, 1))], axis=2)
    return np.concatenate([low, high], axis=1)


def points_in_box(
    points: Float[np.ndarray, "N _D"], box: Float[np.ndarray, " 7"]
) -> Bool[np.ndarray, " N"]:
    """Whether each point lies inside the closed 3D box (rotated about z)."""
    d = points[:, :3] - box[None, :3]
    cos, sin = np.cos(box[6]), np.sin(box[6])
    along = d[:, 0] * cos + d[:, 1] * sin  # coordinate along the heading
    across = -d[:, 0] * sin + d[:, 1] * cos
    return (
        (np.abs(along) <= box[3] / 2)
        & (np.abs(across) <= box[4] / 2)
        & (np.abs(d[:, 2]) <= box[5] / 2)
    )


def points_in_boxes(
    points: Float[np.ndarray, "N _D"], boxes: Float[np.ndarray, "M 7"]
) -> Bool[np.ndarray, "M N"]:
    """``points_in_box`` for several boxes at once, as an ``(M, N)`` mask."""
    inside = np.zeros((len(boxes), len(points)), dtype=bool)
    for m, indices in enumerate(point_indices_in_boxes(points, boxes)):
        inside[m, indices] = True
    return inside


def rotate_boxes_z(boxes: Float[np.ndarray, "M 7"], angle: float) -> Float[np.ndarray, "M 7"]:
    """Rotate boxes about the LiDAR origin's z axis by ``angle`` radians."""
    cos, sin = np.cos(angle), np.sin(angle)
    out = boxes.copy()
    out[:, 0] = cos * boxes[:, 0] - sin * boxes[:, 1]
    out[:, 1] = sin * boxes[:, 0] + cos * boxes[:, 1]
    out[:, 6] = wrap_angle(boxes[:, 6] + angle)
    return out
