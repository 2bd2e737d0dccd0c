"""Tests of the §3.5 post-processing: threshold, mask NMS, boxes with headings, footprints."""

import math

import numpy as np
import pytest
import torch

from cowin.errors import ConfigError
from cowin.geometry import BevGrid, bev_corners, polygon_area, rasterize_polygon
from cowin.postprocess import postprocess
from cowin.postprocess.detections import EIGHT_NEIGHBOURS, MaskCrop, mask_crops, mask_nms
from cowin.records import read_frame, write_frame

GRID = BevGrid(x_range=(0.0, 20.0), y_range=(-10.0, 10.0), cell_size=0.2)
BIG = 10.0  # a logit whose sigmoid/softmax is ~1


def _mask(box):
    return rasterize_polygon(GRID, bev_corners(np.asarray(box, np.float64)[None])[0])


def _mask_logits(masks):
    logits = torch.full((len(masks), *GRID.shape), -BIG)
    for q, mask in enumerate(masks):
        logits[q][torch.from_numpy(mask)] = BIG
    return logits


def _class_logits(probabilities):
    """Logits (Q, 2) whose softmax gives ``p`` for the one real class."""
    p = torch.tensor(probabilities, dtype=torch.float32)
    return torch.stack([torch.log(p), torch.log1p(-p)], dim=1)


CAR = (8.0, 1.0, 4.5, 1.8, 0.3)


def test_nms_removes_duplicate_and_keeps_neighbour():
    shifted = (8.2, 1.0, 4.5, 1.8, 0.3)  # IoU with CAR well above 0.5
    neighbour = (8.0, 4.0, 4.5, 1.8, 0.3)  # beside it, no overlap
    masks = [_mask(CAR), _mask(shifted), _mask(neighbour)]
    detections = postprocess(
        _class_logits([0.9, 0.95, 0.7]), _mask_logits(masks), GRID, mask_score=False
    )
    assert len(detections.labels) == 2
    assert detections.scores == pytest.approx([0.95, 0.7], abs=1e-5)  # the best of the pair wins
    assert np.array_equal(detections.masks[0], masks[1])
    assert np.array_equal(detections.masks[1], masks[2])


def _crop(mask: np.ndarray) -> MaskCrop:
    """``mask`` (Y, X) on its bounding crop, as `mask_crops` gives it."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    cut = mask[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1]
    return MaskCrop(int(rows[0]), int(cols[0]), cut, cut.astype(np.float32))


def test_mask_nms_against_brute_force(rng):
    masks = rng.random((12, 6, 6)) < 0.5
    masks[3] = False
    masks[3, 4:, 1:3] = True  # a small mask in a corner: its crop's offsets matter
    scores = rng.random(12).astype(np.float32)
    kept = mask_nms([_crop(m) for m in masks], scores, 0.3, (6, 6)).tolist()
    expected = []
    for i in np.argsort(-scores, kind="stable"):
        ious = [(masks[i] & masks[j]).sum() / max((masks[i] | masks[j]).sum(), 1) for j in expected]
        if all(iou <= 0.3 for iou in ious):
            expected.append(int(i))
    assert kept == expected


def test_mask_crops_equal_the_dense_threshold(rng):
    # Logits crowded around each threshold's logit: the crop, found on the logits with a slack,
    # must hold every cell whose float32 sigmoid clears the threshold (and only those).
    for threshold in (0.3, 0.5, 0.77):
        centre = math.log(threshold / (1 - threshold))
        logits = torch.full((5, *GRID.shape), -BIG)
        logits[:, 20:40, 30:60] = centre + torch.from_numpy(
            rng.normal(0.0, 1e-6, (5, 20, 30)).astype(np.float32)
        )
        logits[4] = -BIG  # an empty mask is None
        crops = mask_crops(logits, threshold, "all")
        assert crops[4] is None
        for d in range(4):
            pasted = np.zeros(GRID.shape, dtype=bool)
            crops[d].paste(pasted)
            assert np.array_equal(pasted, (logits[d].sigmoid() > threshold).numpy())


def test_score_threshold_and_no_object():
    masks = [_mask(CAR), _mask((8.0, 5.0, 4.5, 1.8, 0.0))]
    detections = postprocess(_class_logits([0.6, 0.4]), _mask_logits(masks), GRID, mask_score=False)
    assert len(detections.labels) == 1
    assert detections.scores[0] == pytest.approx(0.6, abs=1e-5)
    strict = postprocess(_class_logits([0.6, 0.4]), _mask_logits(masks), GRID, score_threshold=0.7)
    assert len(strict.labels) == 0


def test_mask_score_option():
    logits = _mask_logits([_mask(CAR)])
    logits[logits > 0] = math.log(4.0)  # sigmoid = 0.8 inside the mask
    plain = postprocess(_class_logits([0.9]), logits, GRID, mask_score=False)
    weighted = postprocess(_class_logits([0.9]), logits, GRID)  # the default
    assert plain.scores[0] == pytest.approx(0.9, abs=1e-5)
    assert weighted.scores[0] == pytest.approx(0.9 * 0.8, abs=1e-5)


def test_masks_under_the_smallest_area_are_dropped():
    speck = np.zeros(GRID.shape, dtype=bool)
    speck[10:14, 20:25] = True  # 20 cells of 0.2 m: 0.8 m2
    masks = [_mask(CAR), speck]
    logits, scores = _mask_logits(masks), _class_logits([0.9, 0.95])
    assert len(postprocess(scores, logits, GRID, min_mask_area=0.0).labels) == 2  # every mask
    for kept in (postprocess(scores, logits, GRID, min_mask_area=1.0),
                 postprocess(scores, logits, GRID)):  # the default, 3 m2 # fmt: skip
        assert len(kept.labels) == 1 and np.array_equal(kept.masks[0], masks[0])
    assert len(postprocess(scores, logits, GRID, min_mask_area=0.8).labels) == 2  # 0.8 m2 stays
    assert len(postprocess(scores, logits, GRID, min_mask_area=20.0).labels) == 0
    with pytest.raises(ConfigError, match=r"postprocess.min_mask_area must be >= 0 m2, got -1"):
        postprocess(scores, logits, GRID, min_mask_area=-1.0)


def test_the_smallest_area_counts_the_kept_component_only():
    # A query over CAR and a far speck: the speck is not its largest piece, and the area rule
    # sees CAR's cells alone; with every piece kept the two together pass a larger bound.
    speck = np.zeros(GRID.shape, dtype=bool)
    speck[80:84, 80:85] = True
    logits = _mask_logits([_mask(CAR) | speck])
    area = _mask(CAR).sum() * GRID.cell_size**2
    largest = postprocess(_class_logits([0.9]), logits, GRID, min_mask_area=area + 0.4)
    assert len(largest.labels) == 0
    every = postprocess(
        _class_logits([0.9]), logits, GRID, min_mask_area=area + 0.4, components="all"
    )
    assert len(every.labels) == 1


HALF_CAR = (14.0, -5.0, 2.2, 1.8, 0.0)  # far from CAR, half its length


def test_largest_component_keeps_the_heaviest_piece():
    # One query spread over CAR (certain) and a longer box (probability 0.55 per cell): the
    # longer piece has more cells but less probability mass, so CAR is kept.
    long_box = (14.0, -5.0, 6.0, 1.8, 0.0)
    logits = _mask_logits([_mask(CAR) | _mask(long_box)])
    logits[0][torch.from_numpy(_mask(long_box))] = math.log(0.55 / 0.45)
    assert _mask(long_box).sum() > _mask(CAR).sum()
    kept = postprocess(_class_logits([0.9]), logits, GRID)
    assert np.array_equal(kept.masks[0], _mask(CAR))
    whole = postprocess(_class_logits([0.9]), logits, GRID, components="all")
    assert np.array_equal(whole.masks[0], _mask(CAR) | _mask(long_box))


def test_largest_component_per_query():
    # Query 0 covers CAR and HALF_CAR, query 1 HALF_CAR alone: each query keeps its own heaviest
    # piece, so query 0's footprint (the hull of its mask) no longer spans both vehicles.
    masks = [_mask(CAR) | _mask(HALF_CAR), _mask(HALF_CAR)]
    detections = postprocess(_class_logits([0.9, 0.8]), _mask_logits(masks), GRID)
    assert len(detections.labels) == 2
    assert np.array_equal(detections.masks[0], _mask(CAR))
    assert np.array_equal(detections.masks[1], _mask(HALF_CAR))
    assert polygon_area(detections.polygons[0]) < 2 * CAR[2] * CAR[3]


def test_largest_component_joins_diagonal_cells():
    mask = np.zeros(GRID.shape, dtype=bool)
    mask[10, 10] = mask[11, 11] = mask[12, 12] = True  # touching at corners only: one piece
    mask[30, 30] = True  # a single far cell: a second, lighter piece
    detections = postprocess(_class_logits([0.9]), _mask_logits([mask]), GRID, min_mask_area=0.0)
    expected = mask.copy()
    expected[30, 30] = False
    assert np.array_equal(detections.masks[0], expected)


@pytest.mark.parametrize("box_fit", ["hull", "moments", "soft_moments"])
def test_box_of_rasterised_rectangle(box_fit):
    detections = postprocess(
        _class_logits([0.9]), _mask_logits([_mask(CAR)]), GRID, box_fit=box_fit
    )
    x, y, length, width, heading = detections.boxes[0]
    cell = GRID.cell_size
    assert math.hypot(x - CAR[0], y - CAR[1]) <= cell
    # The cells' corners reach at most one cell diagonal past the true rectangle.
    assert abs(length - CAR[2]) <= cell * math.sqrt(2)
    assert abs(width - CAR[3]) <= cell * math.sqrt(2)
    assert abs(heading - CAR[4]) <= 0.05  # symmetric mask: the +x direction is kept
    # The hull of the cells' corners covers the cells (and, fitted to it, lies inside the box).
    hull_area = polygon_area(detections.polygons[0])
    assert detections.masks[0].sum() * cell**2 <= hull_area
    if box_fit == "hull":
        assert hull_area <= length * width + 1e-9


def test_heading_points_to_the_heavier_half():
    # A trapezoid, wide at x = 6 and narrow at x = 10: its mass lies on the -x side.
    trapezoid = np.array([[6.0, -1.0], [10.0, -0.4], [10.0, 0.4], [6.0, 1.0]])
    mask = rasterize_polygon(GRID, trapezoid)
    detections = postprocess(_class_logits([0.9]), _mask_logits([mask]), GRID)
    assert math.cos(detections.boxes[0, 4]) < -0.99


COARSE = BevGrid(x_range=(0.0, 40.0), y_range=(-20.0, 20.0), cell_size=0.4)  # kitti_cpu's cell


def _box_errors(box_fit: str, seed: int = 0, count: int = 200) -> np.ndarray:
    """(count, 3): heading error (degrees, mod 180), length and width errors (m) of the boxes of
    rasterised cars of random size, place and heading on 0.4 m cells."""
    rng = np.random.default_rng(seed)
    errors = []
    for _ in range(count):
        car = np.array(
            [[*rng.uniform((10, -10, 3.5, 1.6), (30, 10, 5.0, 2.0)), rng.uniform(-1.6, 1.6)]]
        )
        mask = rasterize_polygon(COARSE, bev_corners(car)[0])
        logits = torch.full((1, *COARSE.shape), -BIG)
        logits[0][torch.from_numpy(mask)] = BIG
        box = postprocess(_class_logits([0.9]), logits, COARSE, box_fit=box_fit).boxes[0]
        turn = (box[4] - car[0, 4] + math.pi / 2) % math.pi - math.pi / 2
        errors.append([abs(math.degrees(turn)), box[2] - car[0, 2], box[3] - car[0, 3]])
    return np.asarray(errors)


def test_moment_boxes_are_unbiased_where_the_hull_rectangle_overshoots():
    hull, moments = _box_errors("hull"), _box_errors("moments")
    # The least rectangle of the staircase hull is a fraction of a cell too long and too wide ...
    assert hull[:, 1].mean() > 0.2 and hull[:, 2].mean() > 0.2
    # ... the moments' sides are within a few centimetres on average, and spread less.
    assert abs(moments[:, 1].mean()) < 0.05 and abs(moments[:, 2].mean()) < 0.06
    assert moments[:, 1].std() < hull[:, 1].std() and moments[:, 2].std() < hull[:, 2].std()
    # Headings: the hull's edge angles miss by more in its tail.
    assert np.percentile(moments[:, 0], 90) < np.percentile(hull[:, 0], 90)
    assert np.percentile(moments[:, 0], 90) < 3.0


@pytest.mark.parametrize("box_fit", ["moments", "soft_moments"])
def test_moment_box_of_a_row_of_cells_and_of_one_cell(box_fit):
    row = np.zeros(GRID.shape, dtype=bool)
    row[50, 40:60] = True  # 20 cells along x: 4 m by 0.2 m
    one = np.zeros(GRID.shape, dtype=bool)
    one[10, 10] = True
    detections = postprocess(  # specks: below the default smallest mask
        _class_logits([0.9, 0.8]),
        _mask_logits([row, one]),
        GRID,
        box_fit=box_fit,
        min_mask_area=0.0,
    )
    cell = GRID.cell_size
    assert detections.boxes[0, 2:] == pytest.approx([20 * cell, cell, 0.0], abs=1e-6)
    assert detections.boxes[1, 2:4] == pytest.approx([cell, cell], abs=1e-6)


def test_moment_heading_points_to_the_heavier_half():
    trapezoid = np.array([[6.0, -1.0], [10.0, -0.4], [10.0, 0.4], [6.0, 1.0]])
    mask = rasterize_polygon(GRID, trapezoid)
    detections = postprocess(_class_logits([0.9]), _mask_logits([mask]), GRID, box_fit="moments")
    assert math.cos(detections.boxes[0, 4]) < -0.99


def test_soft_moments_follow_the_probabilities():
    # A binary square says nothing of a heading; probabilities falling off across its +45 degree
    # diagonal (every cell still above the threshold) do.
    mask = np.zeros(GRID.shape, dtype=bool)
    mask[40:50, 40:50] = True
    rows, cols = np.nonzero(mask)
    across = np.abs((rows - 44.5) - (cols - 44.5))  # 0 on the diagonal, 9 at two corners
    logits = torch.full((1, *GRID.shape), -BIG)
    logits[0, rows, cols] = torch.from_numpy((6.0 - 0.5 * across).astype(np.float32))
    binary = postprocess(_class_logits([0.9]), logits, GRID, box_fit="moments").boxes[0]
    soft = postprocess(_class_logits([0.9]), logits, GRID, box_fit="soft_moments").boxes[0]
    assert binary[2] == pytest.approx(binary[3])  # a square: its sides, whatever its axis
    turn = (soft[4] - math.pi / 4 + math.pi / 2) % math.pi - math.pi / 2
    assert abs(turn) < 0.02


def test_box_footprint_option():
    detections = postprocess(
        _class_logits([0.9]), _mask_logits([_mask(CAR)]), GRID, footprint="box"
    )
    assert detections.polygons[0] == pytest.approx(bev_corners(detections.boxes[:1])[0])


def test_empty_inputs():
    detections = postprocess(torch.zeros((0, 2)), torch.zeros((0, *GRID.shape)), GRID)
    assert detections.masks.shape == (0, *GRID.shape)
    assert detections.boxes.shape == (0, 5)
    assert detections.polygons == []
    blank = postprocess(_class_logits([0.9]), torch.full((1, *GRID.shape), -BIG), GRID)
    assert len(blank.labels) == 0  # a confident query with an empty mask has no footprint


def test_record_round_trip(tmp_path):
    detections = postprocess(_class_logits([0.9]), _mask_logits([_mask(CAR)]), GRID)
    write_frame(tmp_path / "f.npz", detections.to_record("f", ("vehicle",)))
    record = read_frame(tmp_path / "f.npz")
    assert np.array_equal(record.masks, detections.masks)
    assert record.boxes[:, [0, 1, 3, 4, 6]] == pytest.approx(detections.boxes)
    assert np.isnan(record.boxes[:, [2, 5]]).all()


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_matches_cpu():
    masks = [_mask(CAR), _mask((8.2, 1.0, 4.5, 1.8, 0.3)), _mask((8.0, 4.0, 4.5, 1.8, 0.3))]
    class_logits, mask_logits = _class_logits([0.9, 0.95, 0.7]), _mask_logits(masks)
    on_cpu = postprocess(class_logits, mask_logits, GRID, mask_score=True)
    on_gpu = postprocess(class_logits.cuda(), mask_logits.cuda(), GRID, mask_score=True)
    assert np.array_equal(on_gpu.masks, on_cpu.masks)
    assert on_gpu.scores == pytest.approx(on_cpu.scores, abs=1e-6)
    assert on_gpu.boxes == pytest.approx(on_cpu.boxes)


def test_largest_components_match_labelling_the_whole_grid(rng):
    # Labelling runs on each mask's crop; on the whole grid it must pick the same piece.
    from scipy import ndimage

    probs = rng.uniform(0, 1, (6, *GRID.shape)).astype(np.float32)
    probs[4] = 0.0  # an empty mask stays empty
    probs[5] = 0.0
    probs[5, 20:24, 30:33] = 0.99  # a single piece away from the border
    logits = torch.logit(torch.from_numpy(probs).double()).float()
    crops = mask_crops(logits, 0.93, "largest")  # scattered cells: many pieces per mask
    for d, crop in enumerate(crops):
        sure = (logits[d].sigmoid() > 0.93).numpy()
        regions, count = ndimage.label(sure, structure=EIGHT_NEIGHBOURS)
        if count == 0:
            assert crop is None
            continue
        found = np.zeros(GRID.shape, dtype=bool)
        crop.paste(found)
        mass = ndimage.sum_labels(logits[d].sigmoid().numpy(), regions, np.arange(1, count + 1))
        assert np.array_equal(found, regions == 1 + int(np.argmax(mass)))
