"""The bucketed points-in-boxes against the one-box-at-a-time reference `points_in_box`."""

import numpy as np

from cowin.geometry import point_indices_in_boxes, points_in_box, points_in_boxes


def reference(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    return np.stack([points_in_box(points, box) for box in boxes])


def random_boxes(rng: np.random.Generator, count: int, spread: float) -> np.ndarray:
    centres = rng.uniform(-spread, spread, size=(count, 3))
    sizes = rng.uniform([0.5, 0.5, 0.5], [12.0, 3.0, 3.0], size=(count, 3))
    yaw = rng.uniform(-np.pi, np.pi, size=(count, 1))
    return np.concatenate([centres, sizes, yaw], axis=1)


def test_matches_reference_on_random_scenes(rng: np.random.Generator) -> None:
    points = rng.uniform(-30, 30, size=(20000, 4)).astype(np.float32)
    points[:, 2] /= 10
    boxes = random_boxes(rng, 40, 25.0)
    boxes[:, 2] = 0.0
    inside = points_in_boxes(points, boxes)
    np.testing.assert_array_equal(inside, reference(points, boxes))
    assert inside.sum() > 200  # the scene really has points in boxes


def test_points_on_faces_and_corners_count() -> None:
    box = np.array([[2.0, 3.0, 0.0, 4.0, 2.0, 1.0, 0.0]])
    # Corners and face centres of the closed box, then just outside it.
    on = np.array([[0.0, 2.0, -0.5], [4.0, 4.0, 0.5], [2.0, 4.0, 0.0], [4.0, 3.0, 0.0]])
    out = on + np.array([[-1e-3, 0, 0], [0, 0, 1e-3], [0, 1e-3, 0], [1e-3, 0, 0]])
    result = point_indices_in_boxes(np.concatenate([on, out]), box)
    np.testing.assert_array_equal(result[0], [0, 1, 2, 3])


def test_far_apart_boxes_and_empty_inputs(rng: np.random.Generator) -> None:
    points = rng.uniform(-2000, 2000, size=(5000, 3))
    points[:, 2] = 0
    boxes = np.array([[-1900.0, -1900.0, 0, 300, 200, 2, 0.3], [1900.0, 1900.0, 0, 300, 200, 2, 1]])
    np.testing.assert_array_equal(points_in_boxes(points, boxes), reference(points, boxes))
    assert point_indices_in_boxes(points, np.zeros((0, 7))) == []
    empty = point_indices_in_boxes(np.zeros((0, 3)), boxes)
    assert [len(indices) for indices in empty] == [0, 0]
