"""Golden, hand-computed cases of the official KITTI AP (formats.md §1.7-1.8).

Two facts of the protocol make the hand computations short:
* with n <= 40 valid GT and all matches found, every matched score becomes a threshold (recall
  steps of 1/n >= 1/40 are never skipped), so slot i holds the precision at the i-th best TP;
* detections scoring below the lowest threshold are dropped at every threshold.
"""

import math

import numpy as np
import pytest

from cowin.eval.kitti import KittiAnnos, evaluate_kitti, kitti_counts, score_thresholds

CAR = dict(h=1.5, w=1.6, l=4.0)


def obj(
    name="Car",
    *,
    x=0.0,
    z=20.0,
    ry=0.0,
    bbox=(100.0, 100.0, 200.0, 160.0),
    occ=0,
    trunc=0.0,
    score=0.0,
    dims=None,
):
    d = dims or (CAR["h"], CAR["w"], CAR["l"])
    return dict(name=name, x=x, z=z, ry=ry, bbox=bbox, occ=occ, trunc=trunc, score=score, dims=d)


def annos(*rows) -> KittiAnnos:
    n = len(rows)
    return KittiAnnos(
        name=np.array([r["name"] for r in rows], dtype=str),
        truncated=np.array([r["trunc"] for r in rows], dtype=float),
        occluded=np.array([r["occ"] for r in rows], dtype=np.int64),
        bbox=np.array([r["bbox"] for r in rows], dtype=float).reshape(n, 4),
        dimensions=np.array([r["dims"] for r in rows], dtype=float).reshape(n, 3),
        location=np.array([[r["x"], 1.6, r["z"]] for r in rows], dtype=float).reshape(n, 3),
        rotation_y=np.array([r["ry"] for r in rows], dtype=float),
        score=np.array([r["score"] for r in rows], dtype=float),
    )


def perfect_frames(n: int, top: float = 0.99):
    """n frames, each one valid Car and an exact detection; scores top, top - 0.01, ..."""
    gts = [annos(obj()) for _ in range(n)]
    dts = [annos(obj(score=top - 0.01 * i)) for i in range(n)]
    return gts, dts


def counts_at_lowest(gts, dts, cls="Car", metric="bev", difficulty="moderate"):
    c = kitti_counts(gts, dts, cls, metric, difficulty)
    return int(c.tp[-1]), int(c.fp[-1]), int(c.fn[-1])


def test_exact_match_gives_100_once_the_41_slots_can_fill():
    # n = 80 valid GT: recall steps of 1/80, every other score is a threshold -> 41 slots of 1.
    result = evaluate_kitti(*perfect_frames(80), ("Car",))
    for metric in ("bbox", "bev", "3d"):
        for difficulty in ("easy", "moderate", "hard"):
            assert result.ap("Car", metric, difficulty, "R40") == pytest.approx(100.0)
            assert result.ap("Car", metric, difficulty, "R11") == pytest.approx(100.0)


def test_r40_and_r11_differ_as_computed_by_hand_for_40_gt():
    # 40 thresholds fill slots 0..39 with precision 1, slot 40 stays 0:
    # R40 = 39/40, R11 = slots 0, 4, ..., 36 of 11 = 10/11.
    result = evaluate_kitti(*perfect_frames(40), ("Car",), metrics=("bev",))
    assert result.ap("Car", "bev", "moderate", "R40") == pytest.approx(100 * 39 / 40)
    assert result.ap("Car", "bev", "moderate", "R11") == pytest.approx(100 * 10 / 11)
    # a single GT matched: only slot 0 -> R40 = 0, R11 = 1/11
    single = evaluate_kitti([annos(obj())], [annos(obj(score=0.9))], ("Car",), metrics=("bev",))
    assert single.ap("Car", "bev", "moderate", "R40") == 0.0
    assert single.ap("Car", "bev", "moderate", "R11") == pytest.approx(100 / 11)


def shift_along_length(d: float, ry: float) -> dict:
    """Offsets moving a box by d along its length axis (KITTI: (cos ry, -sin ry) in x-z)."""
    return dict(x=d * math.cos(ry), z=20.0 - d * math.sin(ry), ry=ry)


@pytest.mark.parametrize("ry", [0.0, math.pi / 2, 0.6])
def test_shift_just_above_and_below_the_bev_threshold(ry):
    # two aligned l x w boxes shifted by d along l: IoU = (l - d)/(l + d); 0.7 at d = 0.3 l / 1.7
    d_edge = 0.3 * CAR["l"] / 1.7
    assert (CAR["l"] - 0.69) / (CAR["l"] + 0.69) > 0.7 > (CAR["l"] - 0.72) / (CAR["l"] + 0.72)
    base_gt, base_dt = annos(obj(ry=ry)), annos(obj(ry=ry, score=0.9))
    cases = (
        (0.69, (2, 0, 0)),
        (0.72, (1, 1, 1)),
        (d_edge - 1e-6, (2, 0, 0)),
        (d_edge + 1e-6, (1, 1, 1)),
    )
    for d, expected in cases:
        gt = annos(obj(ry=ry, z=20.0))
        dt = annos(obj(score=0.95, **shift_along_length(d, ry)))
        for metric in ("bev", "3d"):  # same heights: the 3D IoU equals the BEV IoU
            assert counts_at_lowest([base_gt, gt], [base_dt, dt], metric=metric) == expected
    # (at ry = pi/2 the length lies along z: swapping l and w would give IoU < 0.4 at d = 0.69)


def test_overlap_exactly_at_the_minimum_is_not_a_match():
    # 2D boxes: GT 100 x 100; detection inside it, 100 x 70 -> IoU 7000/10000 = 0.7 exactly
    gt_box, dt_box = (100.0, 100.0, 200.0, 200.0), (100.0, 100.0, 200.0, 170.0)
    gts = [annos(obj()), annos(obj(bbox=gt_box))]
    dts = [annos(obj(score=0.9)), annos(obj(bbox=dt_box, score=0.95))]
    assert counts_at_lowest(gts, dts, metric="bbox") == (1, 1, 1)
    assert counts_at_lowest(gts, dts, metric="bev") == (2, 0, 0)  # the footprints are equal
    wider = (100.0, 100.0, 200.0, 171.0)  # IoU 0.71
    dts[1] = annos(obj(bbox=wider, score=0.95))
    assert counts_at_lowest(gts, dts, metric="bbox") == (2, 0, 0)


def test_duplicate_detection_is_a_false_positive():
    # 1 GT, TP at 0.9, duplicate (IoU 0.8) at 0.8: threshold {0.9}; the 0.8 one is below it.
    gt = [annos(obj())]
    dup = obj(score=0.8, **shift_along_length(4.0 * 0.2 / 1.8, 0.0))
    result = evaluate_kitti(gt, [annos(obj(score=0.9), dup)], ("Car",), metrics=("bev",))
    assert result.ap("Car", "bev", "moderate", "R40") == 0.0
    assert result.ap("Car", "bev", "moderate", "R11") == pytest.approx(100 / 11)
    # scored above the exact box, the duplicate is the first pass's match (highest score), so the
    # only threshold is 0.95 and the exact box (0.9) is dropped there: with one GT a duplicate
    # can never count (the 40-GT case below shows it as an FP)
    dup_high = dict(dup, score=0.95)
    counts = kitti_counts(gt, [annos(obj(score=0.9), dup_high)], "Car", "bev")
    assert counts.thresholds.tolist() == [0.95]
    assert (counts.tp.tolist(), counts.fp.tolist(), counts.fn.tolist()) == ([1], [0], [0])


def test_duplicate_among_40_gt_by_hand():
    # 40 exact TPs scored 0.99..0.60; a duplicate of frame 0 (IoU 0.8) scored 0.985.
    # slot 0 (t = 0.99): 1/1; slot i >= 1: (i+1)/(i+2), envelope -> 40/41 for slots 1..39.
    gts, dts = perfect_frames(40)
    dup = obj(score=0.985, **shift_along_length(4.0 * 0.2 / 1.8, 0.0))
    dts[0] = annos(obj(score=0.99), dup)
    result = evaluate_kitti(gts, dts, ("Car",), metrics=("bev",))
    assert result.ap("Car", "bev", "moderate", "R40") == pytest.approx(100 * 39 * (40 / 41) / 40)
    assert result.ap("Car", "bev", "moderate", "R11") == pytest.approx(100 * (1 + 9 * 40 / 41) / 11)


def test_missed_object_is_a_false_negative():
    gts, dts = perfect_frames(3)
    gts.append(annos(obj()))
    dts.append(annos())
    assert counts_at_lowest(gts, dts) == (3, 0, 1)
    # 4 valid GT, 3 thresholds of precision 1: R40 = 2/40, R11 = slot 0 only = 1/11
    result = evaluate_kitti(gts, dts, ("Car",), metrics=("bev",))
    assert result.ap("Car", "bev", "moderate", "R40") == pytest.approx(100 * 2 / 40)
    assert result.ap("Car", "bev", "moderate", "R11") == pytest.approx(100 / 11)


def test_neighbour_class_is_ignored_but_other_classes_are_false_positives():
    base_gt, base_dt = annos(obj()), annos(obj(score=0.9))
    on_van = ([base_gt, annos(obj("Van"))], [base_dt, annos(obj(score=0.95))])
    on_truck = ([base_gt, annos(obj("Truck"))], [base_dt, annos(obj(score=0.95))])
    for metric in ("bbox", "bev", "3d"):
        assert counts_at_lowest(*on_van, metric=metric) == (1, 0, 0)
        assert counts_at_lowest(*on_truck, metric=metric) == (1, 1, 0)
    # Van has no neighbour: a Van detection on a Car is an FP when evaluating Van
    van_eval = (
        [annos(obj("Van")), annos(obj())],
        [annos(obj("Van", score=0.9)), annos(obj("Van", score=0.95))],
    )
    assert counts_at_lowest(*van_eval, cls="Van") == (1, 1, 0)
    # Person_sitting is Pedestrian's neighbour
    ped = dict(dims=(1.7, 0.6, 0.8))
    on_sitting = (
        [annos(obj("Pedestrian", **ped)), annos(obj("Person_sitting", **ped))],
        [annos(obj("Pedestrian", score=0.9, **ped)), annos(obj("Pedestrian", score=0.95, **ped))],
    )
    assert counts_at_lowest(*on_sitting, cls="Pedestrian") == (1, 0, 0)


def test_minimum_2d_height_ignores_a_30px_gt_for_easy_only():
    small = (100.0, 100.0, 150.0, 130.0)  # 30 px high: <= 40 (easy), > 25 (moderate)
    gts = [annos(obj()), annos(obj(bbox=small))]
    dts = [annos(obj(score=0.9)), annos(obj(bbox=small, score=0.95))]
    assert counts_at_lowest(gts, dts, difficulty="easy") == (1, 0, 0)  # neither TP nor FN
    assert counts_at_lowest(gts, dts, difficulty="moderate") == (2, 0, 0)
    assert counts_at_lowest(gts, dts, difficulty="hard") == (2, 0, 0)
    # the same GT missed: FN only from moderate on
    gts_miss, dts_miss = gts, [dts[0], annos()]
    assert counts_at_lowest(gts_miss, dts_miss, difficulty="easy") == (1, 0, 0)
    assert counts_at_lowest(gts_miss, dts_miss, difficulty="moderate") == (1, 0, 1)


def test_occlusion_and_truncation_limits():
    gts = [annos(obj()), annos(obj(occ=1)), annos(obj(trunc=0.4)), annos(obj(occ=3))]
    dts = [annos() for _ in gts]
    valid = {
        d: kitti_counts(gts, dts, "Car", "bev", d).num_valid_gt
        for d in ("easy", "moderate", "hard")
    }
    assert valid == {"easy": 1, "moderate": 2, "hard": 3}  # occlusion 3 is never evaluated


def test_dontcare_absorbs_bbox_false_positives_only():
    dc = obj(
        "DontCare",
        bbox=(500.0, 100.0, 600.0, 160.0),
        dims=(-1.0, -1.0, -1.0),
        x=-1000.0,
        z=-1000.0,
        ry=-10.0,
        occ=-1,
        trunc=-1.0,
    )
    inside = obj(score=0.95, x=8.0, bbox=(510.0, 105.0, 590.0, 155.0))  # all its area inside DC
    gts, dts = [annos(obj(), dc)], [annos(obj(score=0.9), inside)]
    assert counts_at_lowest(gts, dts, metric="bbox") == (1, 0, 0)
    assert counts_at_lowest(gts, dts, metric="bev") == (1, 1, 0)
    assert counts_at_lowest(gts, dts, metric="3d") == (1, 1, 0)


def test_small_detection_of_any_class_is_ignored():
    # a Pedestrian detection 20 px high overlapping a 26 px Car GT (moderate: valid GT) is an
    # ignored detection (height < 25 whatever the class): it absorbs the GT, no FN, no FP.
    gt_box, dt_box = (100.0, 100.0, 200.0, 126.0), (100.0, 103.0, 200.0, 123.0)
    gts = [annos(obj()), annos(obj(bbox=gt_box))]
    dts = [annos(obj(score=0.9)), annos(obj("Pedestrian", bbox=dt_box, score=0.95))]
    assert counts_at_lowest(gts, dts, metric="bbox") == (1, 0, 0)


def test_empty_frames():
    gts, dts = perfect_frames(3)
    with_empty = evaluate_kitti([*gts, annos()], [*dts, annos()], ("Car",))
    np.testing.assert_array_equal(with_empty.ap_r40, evaluate_kitti(gts, dts, ("Car",)).ap_r40)
    nothing = evaluate_kitti([annos(), annos()], [annos(), annos()])
    assert (nothing.ap_r40 == 0).all() and (nothing.ap_r11 == 0).all()
    assert (nothing.num_valid_gt == 0).all()
    # detections in a frame without GT are false positives
    assert counts_at_lowest([*gts, annos()], [*dts, annos(obj(score=0.995))]) == (3, 1, 0)


def test_loose_overlaps_accept_a_box_at_iou_0_6():
    d = 4.0 * 0.4 / 1.6  # IoU (l - d)/(l + d) = 0.6
    gts, dts = [annos(obj())], [annos(obj(score=0.9, **shift_along_length(d, 0.0)))]
    official = evaluate_kitti(gts, dts, ("Car",), metrics=("bev", "3d"))
    loose = evaluate_kitti(gts, dts, ("Car",), metrics=("bev", "3d"), overlaps="loose")
    assert official.ap_r11.max() == 0.0
    assert loose.ap_r11[0, :, 1].tolist() == pytest.approx([100 / 11, 100 / 11])
    assert loose.min_overlaps.tolist() == [[0.5, 0.5]]


def test_score_thresholds_follow_recall_steps():
    # n <= 40: every score is a threshold; n = 80: every other one (41 thresholds)
    scores = np.linspace(1.0, 0.01, 80)
    assert score_thresholds(scores[:7], 7).tolist() == scores[:7].tolist()
    kept = score_thresholds(scores, 80)
    assert len(kept) == 41
    assert kept[0] == scores[0] and kept[-1] == scores[-1]


def test_bad_arguments_raise_cowin_errors():
    from cowin.errors import CowinError

    with pytest.raises(CowinError, match="unknown KITTI class"):
        evaluate_kitti([annos()], [annos()], ("Tram",))
    with pytest.raises(CowinError, match="2 ground-truth frames but 1"):
        evaluate_kitti([annos(), annos()], [annos()])
    with pytest.raises(CowinError, match="unknown metric"):
        evaluate_kitti([annos()], [annos()], metrics=("aos",))
