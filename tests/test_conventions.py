"""Conventions: angle wrapping, BEV box layout, the SemanticKITTI label encoding."""

import numpy as np
import pytest

from cowin.conventions import (
    bev_boxes,
    join_semantickitti_label,
    no_object_index,
    split_semantickitti_label,
    wrap_angle,
)


def test_wrap_angle_range_and_equivalence() -> None:
    angles = np.array([-7.0, -np.pi, 0.0, np.pi, 3.5, 10.0])
    wrapped = wrap_angle(angles)
    assert np.all(wrapped >= -np.pi) and np.all(wrapped < np.pi)
    assert np.allclose(np.cos(wrapped), np.cos(angles)) and np.allclose(
        np.sin(wrapped), np.sin(angles)
    )
    assert wrap_angle(np.array([np.pi]))[0] == pytest.approx(-np.pi)
    just_below = np.nextafter(-np.pi, -4.0)  # the modulo rounds this one up to 2 pi
    assert -np.pi <= wrap_angle(just_below) < np.pi
    assert -np.pi <= wrap_angle(np.array([just_below]))[0] < np.pi


def test_bev_boxes_drop_height() -> None:
    boxes = np.array([[1.0, 2, 3, 4, 5, 6, 0.5]])
    assert bev_boxes(boxes).tolist() == [[1.0, 2, 4, 5, 0.5]]


def test_semantickitti_label_split_join_round_trip(rng: np.random.Generator) -> None:
    semantic = rng.integers(0, 260, 100)
    instance = rng.integers(0, 65536, 100)
    packed = join_semantickitti_label(semantic, instance)
    assert packed.dtype == np.uint32
    got_semantic, got_instance = split_semantickitti_label(packed)
    assert np.array_equal(got_semantic, semantic) and np.array_equal(got_instance, instance)
    # By hand: instance 3, class 10 (car) -> 3 * 65536 + 10.
    assert join_semantickitti_label(np.array([10]), np.array([3]))[0] == 196618


def test_join_rejects_out_of_range_ids() -> None:
    with pytest.raises(ValueError):
        join_semantickitti_label(np.array([70000]), np.array([0]))


def test_no_object_is_last_index() -> None:
    assert no_object_index(3) == 3
