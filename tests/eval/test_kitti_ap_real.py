"""The KITTI AP on the genuine label files (frames 000000-000005, 000008).

Expected numbers come from per-box reasoning with the protocol's rules, not from the AP code: with
n <= 40 valid GT every matched score is a threshold, so perfect detections give
R40 = 100 (n - 1)/40 and R11 = 100 ceil(n/4)/11 (the 41 recall slots need n > 40 to fill).
"""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from cowin.data.kitti_label import KittiObject, read_label_file, write_label_file
from cowin.eval.kitti import DIFFICULTIES, evaluate_kitti, kitti_counts, load_annos

CLASSES = ("Car", "Pedestrian", "Cyclist", "Van", "Person_sitting", "Truck")
MIN_HEIGHT, MAX_OCC, MAX_TRUNC = (40, 25, 25), (0, 1, 2), (0.15, 0.3, 0.5)


def label_dir(real_data: Path) -> Path:
    return real_data / "kitti" / "training" / "label_2"


def frame_ids(real_data: Path) -> list[str]:
    return sorted(p.stem for p in label_dir(real_data).glob("*.txt"))


def is_valid(o: KittiObject, cls: str, d: int) -> bool:
    height = o.bbox[3] - o.bbox[1]
    return (
        o.type == cls
        and o.occluded <= MAX_OCC[d]
        and o.truncated <= MAX_TRUNC[d]
        and height > MIN_HEIGHT[d]
    )


def test_ground_truth_against_itself(real_data):
    ids = frame_ids(real_data)
    objects = [read_label_file(label_dir(real_data) / f"{i}.txt") for i in ids]
    gts = load_annos(label_dir(real_data), ids)
    result = evaluate_kitti(gts, gts, CLASSES)
    for c, cls in enumerate(CLASSES):
        for d, difficulty in enumerate(DIFFICULTIES):
            n = sum(is_valid(o, cls, d) for frame in objects for o in frame)
            assert result.num_valid_gt[c, d] == n
            for metric in ("bbox", "bev", "3d"):
                r40 = result.ap(cls, metric, difficulty, "R40")
                r11 = result.ap(cls, metric, difficulty, "R11")
                assert r40 == pytest.approx(100 * max(n - 1, 0) / 40)
                assert r11 == pytest.approx(100 * math.ceil(n / 4) / 11)
    assert result.num_valid_gt[0].tolist()[1] >= 5  # Cars at moderate: the case is not empty
    # enough copies of the frames fill all 41 slots: 100 for every class with valid GT
    tiled = gts * 45
    full = evaluate_kitti(tiled, tiled, CLASSES)
    has_gt = full.num_valid_gt > 0
    for m in range(3):
        np.testing.assert_allclose(full.ap_r40[:, m][has_gt], 100.0)
        np.testing.assert_allclose(full.ap_r11[:, m][has_gt], 100.0)
        assert (full.ap_r40[:, m][~has_gt] == 0).all()


def shifted(o: KittiObject, iou: float, score: float) -> KittiObject:
    """The box moved along its own length so that its BEV (and 3D) IoU with ``o`` is ``iou``."""
    length = o.dimensions[2]
    d = length * (1 - iou) / (1 + iou)  # aligned boxes: IoU = (l - d)/(l + d)
    ry = o.rotation_y
    move = np.array([d * math.cos(ry), 0.0, -d * math.sin(ry)])  # KITTI's length axis in x-z
    return dataclasses.replace(o, location=o.location + move, score=score)


def test_perturbed_predictions_score_as_the_protocol_says(real_data, tmp_path):
    ids = frame_ids(real_data)
    objects = [read_label_file(label_dir(real_data) / f"{i}.txt") for i in ids]
    # valid Cars at moderate, in order: k % 3 == 0 -> IoU 0.6 (FP + FN), 1 -> IoU 0.8 (TP),
    # 2 -> the first one dropped (FN), the others exact (TP). Ignored Cars and other classes are
    # copied exactly (consumed by their own GT, or skipped), and one far-away Car is added (FP).
    fp_scores = iter(np.linspace(0.99, 0.9, 20))
    tp_scores = iter(np.linspace(0.8, 0.1, 40))
    n_tp = n_fp = n_fn = 0
    k, dropped = 0, False
    for frame_id, frame in zip(ids, objects, strict=True):
        preds = []
        for o in frame:
            if o.type == "DontCare":
                continue
            if not is_valid(o, "Car", 1):
                preds.append(dataclasses.replace(o, score=0.5))
                continue
            if k % 3 == 0:
                preds.append(shifted(o, 0.6, next(fp_scores)))
                n_fp, n_fn = n_fp + 1, n_fn + 1
            elif k % 3 == 1:
                preds.append(shifted(o, 0.8, next(tp_scores)))
                n_tp += 1
            elif not dropped:
                dropped, n_fn = True, n_fn + 1
            else:
                preds.append(dataclasses.replace(o, score=next(tp_scores)))
                n_tp += 1
            k += 1
        if frame_id == ids[0]:
            far = dataclasses.replace(
                frame[0],
                type="Car",
                location=np.array([30.0, 1.6, 60.0]),
                bbox=np.array([10.0, 100.0, 60.0, 150.0]),
                score=0.995,
                occluded=0,
                truncated=0.0,
            )
            preds.append(far)
            n_fp += 1
        write_label_file(tmp_path / f"{frame_id}.txt", preds)
    assert dropped and n_tp >= 3 and n_fp >= 3
    gts = load_annos(label_dir(real_data), ids)
    dts = load_annos(tmp_path, ids, predictions=True)
    result = evaluate_kitti(gts, dts, ("Car",))
    precision = n_tp / (n_tp + n_fp)  # every FP outscores every TP: the envelope is flat
    for metric in ("bev", "3d"):
        counts = kitti_counts(gts, dts, "Car", metric, "moderate")
        assert (counts.tp[-1], counts.fp[-1], counts.fn[-1]) == (n_tp, n_fp, n_fn)
        assert len(counts.thresholds) == n_tp
        r40 = result.ap("Car", metric, "moderate", "R40")
        assert r40 == pytest.approx(100 * (n_tp - 1) / 40 * precision)
        r11 = result.ap("Car", metric, "moderate", "R11")
        assert r11 == pytest.approx(100 * math.ceil(n_tp / 4) / 11 * precision)
