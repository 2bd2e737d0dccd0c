"""`cowin.eval.kitti` against a slow, literal re-implementation of the devkit on random scenes.

The reference below follows formats.md §1.7-1.8 step by step: per frame, per threshold, per GT a
plain loop over detections; BEV footprints are shapely polygons built from KITTI's own corner
formula (x_c = x + cos(ry) dx + sin(ry) dz, z_c = z - sin(ry) dx + cos(ry) dz), so neither the
overlaps nor the matching share code with the vectorised implementation.
"""

import dataclasses
import math

import numpy as np
import pytest
from shapely.geometry import Polygon

from cowin.eval.kitti import (
    DIFFICULTIES,
    KittiAnnos,
    bev_overlap,
    evaluate_kitti,
    kitti_counts,
    score_thresholds,
)

MIN_HEIGHT, MAX_OCC, MAX_TRUNC = (40, 25, 25), (0, 1, 2), (0.15, 0.3, 0.5)
NEIGHBOUR = {"Car": "Van", "Pedestrian": "Person_sitting"}
TYPES = ["Car", "Van", "Truck", "Pedestrian", "Person_sitting", "Cyclist", "Misc", "DontCare"]
TYPE_WEIGHTS = [0.35, 0.1, 0.05, 0.2, 0.05, 0.1, 0.05, 0.1]


def footprint(anno: KittiAnnos, i: int) -> Polygon:
    _, w, length = anno.dimensions[i]
    x, _, z = anno.location[i]
    ry = anno.rotation_y[i]
    corners = []
    for dx, dz in [
        (length / 2, w / 2),
        (-length / 2, w / 2),
        (-length / 2, -w / 2),
        (length / 2, -w / 2),
    ]:
        corners.append(
            (x + math.cos(ry) * dx + math.sin(ry) * dz, z - math.sin(ry) * dx + math.cos(ry) * dz)
        )
    return Polygon(corners)


def ref_overlap(metric: str, gt: KittiAnnos, i: int, dt: KittiAnnos, j: int) -> float:
    if metric == "bbox":
        a, b = gt.bbox[i], dt.bbox[j]
        iw, ih = min(a[2], b[2]) - max(a[0], b[0]), min(a[3], b[3]) - max(a[1], b[1])
        if iw <= 0 or ih <= 0:
            return 0.0
        union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - iw * ih
        return iw * ih / union
    pa, pb = footprint(gt, i), footprint(dt, j)
    inter = pa.intersection(pb).area
    if metric == "bev":
        return inter / (pa.area + pb.area - inter) if inter > 0 else 0.0
    ya, ha, yb, hb = gt.location[i, 1], gt.dimensions[i, 0], dt.location[j, 1], dt.dimensions[j, 0]
    inter *= max(0.0, min(ya, yb) - max(ya - ha, yb - hb))
    union = np.prod(gt.dimensions[i]) + np.prod(dt.dimensions[j]) - inter
    return inter / union if inter > 0 else 0.0


def ref_dontcare(dt: KittiAnnos, j: int, gt: KittiAnnos, k: int) -> float:
    a, b = dt.bbox[j], gt.bbox[k]
    iw, ih = min(a[2], b[2]) - max(a[0], b[0]), min(a[3], b[3]) - max(a[1], b[1])
    return iw * ih / ((a[2] - a[0]) * (a[3] - a[1])) if iw > 0 and ih > 0 else 0.0


def ref_gt_flag(gt: KittiAnnos, i: int, cls: str, d: int) -> int:
    name = gt.name[i]
    height = gt.bbox[i, 3] - gt.bbox[i, 1]
    filtered = (
        gt.occluded[i] > MAX_OCC[d] or gt.truncated[i] > MAX_TRUNC[d] or height <= MIN_HEIGHT[d]
    )
    if name == cls:
        return 1 if filtered else 0
    return 1 if NEIGHBOUR.get(cls) == name else -1


def ref_dt_flag(dt: KittiAnnos, j: int, cls: str, d: int) -> int:
    if abs(dt.bbox[j, 3] - dt.bbox[j, 1]) < MIN_HEIGHT[d]:
        return 1
    return 0 if dt.name[j] == cls else -1


def ref_thresholds(scores: list[float], num_gt: int) -> list[float]:
    """The devkit's getThresholds, literally."""
    scores = sorted(scores, reverse=True)
    current, kept = 0.0, []
    for i, score in enumerate(scores):
        left = (i + 1) / num_gt
        right = (i + 2) / num_gt if i < len(scores) - 1 else left
        if (right - current) < (current - left) and i < len(scores) - 1:
            continue
        kept.append(score)
        current += 1 / 40.0
    return kept


def ref_counts(gts, dts, cls, metric, d, thr):
    frames = []
    for gt, dt in zip(gts, dts, strict=True):
        gf = [ref_gt_flag(gt, i, cls, d) for i in range(len(gt))]
        df = [ref_dt_flag(dt, j, cls, d) for j in range(len(dt))]
        ov = [
            [
                ref_overlap(metric, gt, i, dt, j) if gf[i] != -1 and df[j] != -1 else 0.0
                for j in range(len(dt))
            ]
            for i in range(len(gt))
        ]
        dc = [
            any(
                ref_dontcare(dt, j, gt, k) > thr for k in range(len(gt)) if gt.name[k] == "DontCare"
            )
            for j in range(len(dt))
        ]
        frames.append((gt, dt, gf, df, ov, dc))
    scores, num_valid = [], sum(f[2].count(0) for f in frames)
    for gt, dt, gf, df, ov, _ in frames:  # first pass: the highest score above the overlap
        used = [False] * len(dt)
        for i in range(len(gt)):
            if gf[i] == -1:
                continue
            best = None
            for j in range(len(dt)):
                if (
                    df[j] != -1
                    and not used[j]
                    and ov[i][j] > thr
                    and (best is None or dt.score[j] > dt.score[best])
                ):
                    best = j
            if best is not None:
                used[best] = True
                if gf[i] == 0 and df[best] == 0:
                    scores.append(dt.score[best])
    thresholds = ref_thresholds(scores, num_valid)[:41]
    rows = []
    for t in thresholds:
        tp = fp = fn = 0
        for gt, dt, gf, df, ov, dc in frames:
            used = [False] * len(dt)
            for i in range(len(gt)):
                if gf[i] == -1:
                    continue
                valid, ignored = None, None
                for j in range(len(dt)):
                    if df[j] == -1 or used[j] or dt.score[j] < t or not ov[i][j] > thr:
                        continue
                    if df[j] == 0 and (valid is None or ov[i][j] > ov[i][valid]):
                        valid = j
                    elif df[j] == 1 and ignored is None:
                        ignored = j
                chosen = valid if valid is not None else ignored
                if chosen is None:
                    fn += gf[i] == 0
                    continue
                used[chosen] = True
                tp += gf[i] == 0 and df[chosen] == 0
            for j in range(len(dt)):
                if df[j] == 0 and not used[j] and dt.score[j] >= t:
                    fp += not (metric == "bbox" and dc[j])
        rows.append((tp, fp, fn))
    return thresholds, rows, num_valid


def ref_ap(rows) -> tuple[float, float]:
    precision = [tp / (tp + fp) if tp + fp else 0.0 for tp, fp, _ in rows]
    envelope = [max(precision[i:]) for i in range(len(precision))] + [0.0] * (41 - len(rows))
    return sum(envelope[1:]) / 40 * 100, sum(envelope[0::4]) / 11 * 100


def random_scene(rng: np.random.Generator, n_frames: int) -> tuple[list, list]:
    gts, dts = [], []
    for _ in range(n_frames):
        rows_g, rows_d = [], []
        for _ in range(rng.integers(0, 7)):
            name = TYPES[rng.choice(len(TYPES), p=TYPE_WEIGHTS)]
            top = rng.uniform(100, 200)
            left = rng.uniform(0, 1000)
            height, width = rng.uniform(15, 80), rng.uniform(20, 120)
            h, w, length = rng.uniform(1.4, 1.8), rng.uniform(0.6, 2.0), rng.uniform(0.6, 4.5)
            loc = [rng.uniform(-8, 8), rng.uniform(1.4, 1.8), rng.uniform(5, 30)]
            ry = rng.uniform(-math.pi, math.pi)
            row = dict(
                name=name,
                trunc=rng.choice([0.0, 0.0, 0.2, 0.4, 0.6]),
                occ=int(rng.choice(4, p=[0.4, 0.3, 0.2, 0.1])),
                bbox=[left, top, left + width, top + height],
                dims=[h, w, length],
                loc=loc,
                ry=ry,
            )
            rows_g.append(row)
            for _ in range(rng.integers(0, 3)):  # jittered copies, sometimes of another class
                jit = dict(
                    row,
                    score=round(float(rng.uniform()), 2),
                    name=row["name"] if rng.uniform() < 0.8 else TYPES[rng.integers(6)],
                )
                jit["bbox"] = list(np.add(row["bbox"], rng.normal(0, 4, 4)))
                jit["loc"] = list(np.add(row["loc"], rng.normal(0, [0.2, 0.05, 0.2])))
                jit["ry"] = row["ry"] + rng.normal(0, 0.1)
                rows_d.append(jit)
        for _ in range(rng.integers(0, 3)):  # plain false positives
            left, top = rng.uniform(0, 1000), rng.uniform(100, 200)
            rows_d.append(
                dict(
                    name=TYPES[rng.integers(6)],
                    trunc=0.0,
                    occ=0,
                    bbox=[left, top, left + 50, top + rng.uniform(15, 60)],
                    dims=[1.5, 1.6, 3.9],
                    loc=[rng.uniform(-8, 8), 1.6, rng.uniform(5, 30)],
                    ry=rng.uniform(-3, 3),
                    score=round(float(rng.uniform()), 2),
                )
            )
        gts.append(to_annos(rows_g))
        dts.append(to_annos([r for r in rows_d if r["name"] != "DontCare"]))
    return gts, dts


def to_annos(rows: list[dict]) -> KittiAnnos:
    n = len(rows)
    return KittiAnnos(
        name=np.array([r["name"] for r in rows], dtype=str),
        truncated=np.array([r["trunc"] for r in rows], dtype=float),
        occluded=np.array([r["occ"] for r in rows], dtype=np.int64),
        bbox=np.array([r["bbox"] for r in rows], dtype=float).reshape(n, 4),
        dimensions=np.array([r["dims"] for r in rows], dtype=float).reshape(n, 3),
        location=np.array([r["loc"] for r in rows], dtype=float).reshape(n, 3),
        rotation_y=np.array([r["ry"] for r in rows], dtype=float),
        score=np.array([r.get("score", 0.0) for r in rows], dtype=float),
    )


def test_bev_overlap_matches_shapely_polygons_from_the_devkit_corner_formula(rng):
    gt = random_scene(rng, 1)[0][0]
    while len(gt) < 3:
        gt = random_scene(rng, 1)[0][0]
    moved = gt.location + rng.normal(0, 0.5, gt.location.shape)
    turned = gt.rotation_y + rng.normal(0, 0.4, len(gt))
    dt = dataclasses.replace(gt, location=moved, rotation_y=turned)
    ours = bev_overlap(gt, dt)
    expected = np.array(
        [[ref_overlap("bev", gt, i, dt, j) for j in range(len(dt))] for i in range(len(gt))]
    )
    assert (expected > 0.05).sum() >= 3  # the scene really has overlapping, rotated pairs
    np.testing.assert_allclose(ours, expected, atol=1e-9)


def test_score_thresholds_match_the_devkit_loop(rng):
    for num_gt in (1, 7, 40, 41, 57, 80, 333):
        scores = rng.uniform(size=int(rng.integers(1, num_gt + 1)))
        expected = ref_thresholds(list(scores), num_gt)[:41]
        np.testing.assert_array_equal(score_thresholds(scores, num_gt), expected)


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("metric", ["bbox", "bev", "3d"])
def test_counts_and_ap_match_the_literal_reference(seed, metric):
    gts, dts = random_scene(np.random.default_rng(seed), 60)
    thr = {"bbox": 0.7, "bev": 0.5, "3d": 0.3}[metric]  # lower BEV/3D minima give more matches
    result = evaluate_kitti(gts, dts, ("Car", "Pedestrian"), metrics=(metric,))
    checked = 0
    for cls in ("Car", "Pedestrian", "Van"):
        for d, difficulty in enumerate(DIFFICULTIES):
            thresholds, rows, num_valid = ref_counts(gts, dts, cls, metric, d, thr)
            counts = kitti_counts(gts, dts, cls, metric, difficulty, min_overlap=thr)
            assert counts.num_valid_gt == num_valid
            np.testing.assert_array_equal(counts.thresholds, thresholds)
            assert list(zip(counts.tp, counts.fp, counts.fn, strict=True)) == rows
            checked += len(rows)
    assert checked >= 15  # not trivial: many thresholds were compared
    thresholds, rows, _ = ref_counts(gts, dts, "Car", metric, 1, 0.7)
    r40, r11 = ref_ap(rows)
    assert result.ap("Car", metric, "moderate", "R40") == pytest.approx(r40, abs=1e-9)
    assert result.ap("Car", metric, "moderate", "R11") == pytest.approx(r11, abs=1e-9)
    assert len(rows) >= 2 and rows[-1][1] > 0  # some TPs and some FPs at the official minimum
