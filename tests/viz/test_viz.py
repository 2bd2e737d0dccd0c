"""The BEV picture and the per-instance summary of ``cowin inspect`` (hand-computed cases)."""

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cowin.data.frame import Frame, Instance
from cowin.viz.bev import COMPLETE_COLOUR, OBSERVED_COLOUR, BevView, height_colours, render_bev
from cowin.viz.summary import instance_mask_cells, summarize_frame


def rectangle(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])


def test_mask_cells_hand_computed() -> None:
    # x in [-0.4, 0.6] holds centres -0.3..0.5 (5), y in [-0.2, 0.4] holds -0.1, 0.1, 0.3 (3).
    assert instance_mask_cells(rectangle(-0.4, -0.2, 0.6, 0.4), 0.2) == 15
    # Origin-aligned cells: x in [0.05, 0.35] holds the centres 0.1 and 0.3 only.
    assert instance_mask_cells(rectangle(0.05, 0.05, 0.35, 0.15), 0.2) == 2
    # A sliver between two centres holds none.
    assert instance_mask_cells(rectangle(0.11, 0.11, 0.29, 0.29), 0.2) == 0


def instance(kind: str, footprint: np.ndarray, observed: np.ndarray | None = None) -> Instance:
    centre = footprint.mean(axis=0)
    size = footprint.max(axis=0) - footprint.min(axis=0)
    return Instance(
        class_name="Car",
        box=np.array([*centre, 0.0, *size, 1.0, 0.0]),
        footprint=footprint,
        footprint_kind=kind,
        point_indices=np.array([0, 1]),
        observed_footprint=observed,
    )


def test_summary_fields() -> None:
    frame = Frame(
        frame_id="0",
        points=np.zeros((3, 4), dtype=np.float32),
        instances=(instance("complete", rectangle(-0.4, -0.2, 0.6, 0.4)),),
    )
    report = summarize_frame(frame, 0.2).to_json()
    assert report == {
        "points": 3,
        "instances": [
            {
                "class": "Car",
                "center": [0.1, 0.1, 0.0],
                "size": [1.0, 0.6, 1.0],
                "yaw": 0.0,
                "mask_cells": 15,
                "num_points": 2,
            }
        ],
    }


def test_picture_distinguishes_complete_and_observed(tmp_path: Path) -> None:
    points = np.array([[-5.0, -5.0, -2.5, 0.0], [-5.0, 5.0, 1.5, 0.0]], dtype=np.float32)
    complete = rectangle(1.0, 1.0, 5.0, 3.0)
    observed = rectangle(1.0, -4.0, 5.0, -2.0)
    frame = Frame(
        frame_id="0",
        points=points,
        instances=(
            instance("complete", complete),
            instance("observed", observed),
        ),
    )
    view = BevView(x_range=(-10.0, 10.0), y_range=(-10.0, 10.0), metres_per_pixel=0.1)
    render_bev(frame, tmp_path / "bev.png", view=view)
    pixels = np.asarray(Image.open(tmp_path / "bev.png").convert("RGB"))
    assert pixels.shape == (200, 200, 3)

    def colour_at(x: float, y: float) -> tuple[int, ...]:
        col, row = view.to_pixels(np.array([[x, y]]))[0]
        return tuple(int(v) for v in pixels[int(row), int(col)])

    # +y is up: y = 3 (top edge of the complete box) is row 70, y = -2 is row 120.
    along_top = [colour_at(x, 3.0) for x in np.arange(1.5, 4.6, 0.1)]
    assert all(c == COMPLETE_COLOUR for c in along_top)  # solid
    along_observed = [colour_at(x, -2.0) == OBSERVED_COLOUR for x in np.arange(1.05, 5.0, 0.1)]
    assert 0.3 < np.mean(along_observed) < 0.8  # dashed: dashes and gaps
    # Height colours: the low point is drawn dark blue, the high one bright.
    low, high = colour_at(-5.0, -5.0), colour_at(-5.0, 5.0)
    assert low[2] > low[0] and sum(high) > sum(low) + 200


def test_height_colours_ramp_ends() -> None:
    colours = height_colours(np.array([-10.0, -2.5, 1.5, 10.0]), (-2.5, 1.5))
    np.testing.assert_array_equal(colours[0], colours[1])  # clipped below
    np.testing.assert_array_equal(colours[2], colours[3])  # clipped above
    assert colours.dtype == np.uint8 and not np.array_equal(colours[0], colours[3])


def test_summary_rejects_bad_cell_size() -> None:
    frame = Frame(frame_id="0", points=np.zeros((0, 4), dtype=np.float32))
    with pytest.raises(ValueError, match="cell_size"):
        summarize_frame(frame, 0.0)
