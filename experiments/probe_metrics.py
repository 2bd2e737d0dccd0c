"""Scores of the sim-to-real probes (experiments/sim2real.py), numpy only.

Detections and ground truth are BEV boxes ``(x, y, dx, dy, yaw)`` in the LiDAR frame. Matching is
greedy in decreasing score: a detection takes the unmatched ground-truth box of highest BEV IoU
at or above the threshold. AP is all-point interpolated (the area under the precision envelope,
PASCAL VOC 2010 on) over the detections of all frames pooled; ground truth flagged ``ignore``
(too few points) is neither found nor missed, and a detection matched to it does not count.
"""

from dataclasses import dataclass, field

import numpy as np

from cowin.data.synth.probes import yaw_difference
from cowin.geometry import bev_iou, points_in_polygon

FP_IOU = 0.1  # a detection overlapping no vehicle by this much ...
FP_DISTANCE = 2.0  # ... and with its centre this far from every one is a false positive


@dataclass
class Frame:
    """One scan's detections and ground truth (BEV boxes), as the probes score them."""

    boxes: np.ndarray  # (D, 5) detections
    scores: np.ndarray  # (D,)
    gt: np.ndarray  # (M, 5)
    ignore: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))  # (M,)

    def __post_init__(self) -> None:
        if len(self.ignore) != len(self.gt):
            self.ignore = np.zeros(len(self.gt), dtype=bool)


def ious(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    return bev_iou(a, b)


def match(frame: Frame, threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Per detection the ground-truth index it matches (-1: none), per ground truth its
    detection (-1: missed), greedy by score."""
    overlap = ious(frame.boxes, frame.gt)
    of_det = np.full(len(frame.boxes), -1)
    of_gt = np.full(len(frame.gt), -1)
    for d in np.argsort(-frame.scores, kind="stable"):
        free = np.where(of_gt < 0, overlap[d], -1.0) if len(frame.gt) else np.zeros(0)
        if len(free) and free.max() >= threshold:
            g = int(free.argmax())
            of_det[d], of_gt[g] = g, d
    return of_det, of_gt


def recall(frames: list[Frame], threshold: float = 0.5) -> float:
    """Found / all ground truth not ignored, at BEV IoU ``threshold``."""
    found = total = 0
    for frame in frames:
        _, of_gt = match(frame, threshold)
        keep = ~frame.ignore
        found += int(np.sum(of_gt[keep] >= 0))
        total += int(keep.sum())
    return found / total if total else float("nan")


def centre_recall(frames: list[Frame], radius: float = 2.0) -> float:
    """Share of the ground truth with a detection centre within ``radius`` metres."""
    found = total = 0
    for frame in frames:
        keep = ~frame.ignore
        if len(frame.boxes) and keep.any():
            gap = np.hypot(
                *(frame.gt[keep, None, :2] - frame.boxes[None, :, :2]).transpose(2, 0, 1)
            )
            found += int(np.sum(gap.min(axis=1) <= radius))
        total += int(keep.sum())
    return found / total if total else float("nan")


def average_precision(frames: list[Frame], threshold: float = 0.5) -> float:
    """All-point interpolated AP over the pooled detections (module docstring)."""
    scores, hits = [], []
    total = 0
    for frame in frames:
        of_det, _ = match(frame, threshold)
        matched_ignored = (
            (of_det >= 0) & frame.ignore[np.maximum(of_det, 0)]
            if len(frame.gt)
            else np.zeros(len(of_det), bool)
        )
        counted = ~matched_ignored
        scores.append(frame.scores[counted])
        hits.append(of_det[counted] >= 0)
        total += int((~frame.ignore).sum())
    if total == 0:
        return float("nan")
    order = np.argsort(-np.concatenate(scores), kind="stable")
    tp = np.concatenate(hits)[order].astype(np.float64)
    recall_curve = np.cumsum(tp) / total
    precision = np.cumsum(tp) / np.arange(1, len(tp) + 1)
    envelope = np.maximum.accumulate(precision[::-1])[::-1] if len(tp) else precision
    steps = np.diff(np.concatenate([[0.0], recall_curve]))
    return float(np.sum(steps * envelope))


def false_positives(frame: Frame) -> np.ndarray:
    """Detections that overlap no vehicle (BEV IoU < 0.1) and lie > 2 m from every one."""
    if len(frame.boxes) == 0:
        return np.zeros(0, dtype=bool)
    if len(frame.gt) == 0:
        return np.ones(len(frame.boxes), dtype=bool)
    overlap = ious(frame.boxes, frame.gt).max(axis=1)
    gap = np.hypot(*(frame.boxes[:, None, :2] - frame.gt[None, :, :2]).transpose(2, 0, 1)).min(1)
    return (overlap < FP_IOU) & (gap > FP_DISTANCE)


def yaw_errors(frame: Frame, threshold: float = 0.5) -> np.ndarray:
    """Heading error (deg, folded to 0..90) of every matched detection."""
    of_det, _ = match(frame, threshold)
    d = np.flatnonzero(of_det >= 0)
    return yaw_difference(frame.boxes[d, 4], frame.gt[of_det[d], 4])


def best_ious(frame: Frame) -> np.ndarray:
    """Each ground truth's best BEV IoU with any detection."""
    overlap = ious(frame.boxes, frame.gt)
    return overlap.max(axis=0) if len(frame.boxes) else np.zeros(len(frame.gt))


def vehicle_report(frame: Frame) -> list[dict]:
    """Per ground-truth vehicle: its best BEV IoU with any detection, and the detection nearest
    its centre (distance, length and width minus the truth's, heading error): what tells a shape
    miss (centre found, IoU low) from a missed car."""
    rows = []
    best = best_ious(frame)
    for g, truth in enumerate(frame.gt):
        row = {"best_iou": round(float(best[g]), 3)}
        if len(frame.boxes):
            gaps = np.hypot(*(frame.boxes[:, :2] - truth[:2]).T)
            near = int(np.argmin(gaps))
            found = frame.boxes[near]
            row |= {
                "centre_distance_m": round(float(gaps[near]), 2),
                "length_error_m": round(float(found[2] - truth[2]), 2),
                "width_error_m": round(float(found[3] - truth[3]), 2),
                "yaw_error_deg": round(float(yaw_difference(found[4:], truth[4:])[0]), 1),
            }
        rows.append(row)
    return rows


def what_it_sits_on(
    polygon: np.ndarray, points: np.ndarray, ground: np.ndarray, labels: np.ndarray | None
) -> str:
    """What a false positive's footprint holds: a SemanticKITTI class name where the scan has
    labels, else by height above the local ground (``ground`` flags the ground points)."""
    inside = points_in_polygon(points[:, :2].astype(np.float64), polygon)
    standing = inside & ~ground
    if not standing.any():
        return "bare ground"
    if labels is not None:
        values, counts = np.unique(labels[standing], return_counts=True)
        return SEMANTIC_NAMES.get(
            int(values[counts.argmax()]), f"class {int(values[counts.argmax()])}"
        )
    base = points[inside & ground, 2].min() if (inside & ground).any() else points[inside, 2].min()
    top = points[standing, 2].max() - base
    return (
        "low (< 1 m)"
        if top < 1.0
        else "vehicle height (1-2.5 m)"
        if top < 2.5
        else "tall (> 2.5 m)"
    )


SEMANTIC_NAMES = {
    0: "unlabelled", 1: "outlier", 10: "car", 11: "bicycle", 13: "bus", 15: "motorcycle",
    18: "truck", 20: "other-vehicle", 30: "person", 31: "bicyclist", 40: "road", 44: "parking",
    48: "sidewalk", 49: "other-ground", 50: "building", 51: "fence", 52: "other-structure",
    60: "lane-marking", 70: "vegetation", 71: "trunk", 72: "terrain", 80: "pole",
    81: "traffic-sign", 99: "other-object", 252: "moving car", 253: "moving bicyclist",
    254: "moving person", 255: "moving motorcyclist", 257: "moving bus", 258: "moving truck",
    259: "moving other-vehicle",
}  # fmt: skip
