"""The post-processing of one scan on its masks' crops against the former dense pass (issue 11).

`Predictor.decode_sample` turns the network's output into detections (§3.5): the kept queries'
masks, their components, mask NMS, boxes, footprints and heights. It used to run on whole-grid
``(D, Y, X)`` masks (a dense sigmoid, a float NMS product, a Qhull hull of every cell corner per
mask) and took a third of a trained model's scan-to-detections time; it now runs on each mask's
crop (`cowin.postprocess.detections`). The baseline is that former pass as of commit ce52633,
defined here (`former_decode`); both take turns in one process
(`benchmarks.harness.timed_interleaved`) on the shipped checkpoint's output for one real-sized
scan (KITTI ``000008.bin`` when the genuine samples are present, else the harness's ring pattern).
It prints the ratio, and checks on every genuine scan present that both give the same
detections: labels and masks equal, scores within 1e-5, boxes within 1e-9 (or, where several
rectangles have the least area, one of the same area, whose height may then differ: other points
lie inside it), footprints with the same vertices. Both fit the box as the former pass did, the
least rectangle of the hull (``postprocess.box_fit=hull``; the moment fit that is the default now
is timed by neither), and both keep every mask (``postprocess.min_mask_area=0``: the former pass
had no smallest mask). The machine line comes first.

    python -m benchmarks.bench_decode [--threads 2] [--repeats 20] [--checkpoint PATH]
        [--json PATH]
"""

import numpy as np
import torch
from scipy import ndimage

from benchmarks.harness import (
    SCAN,
    SHIPPED,
    begin,
    load_scan,
    options,
    shown,
    timed_interleaved,
    write_json,
)
from cowin.decoder.heads import kept_mask_logits
from cowin.geometry import bev_corners, cell_corners, convex_hull, point_indices_in_boxes
from cowin.postprocess.detections import (
    EIGHT_NEIGHBOURS,
    heading_towards,
    kept_queries,
    query_scores,
)
from cowin.postprocess.heights import DEFAULT_BOTTOM, DEFAULT_HEIGHT, MIN_SPAN


def former_rect(hull: np.ndarray) -> np.ndarray:
    """`cowin.geometry.hull_min_area_rect` as of ce52633 (the least area by argmin)."""
    if len(hull) == 1:
        return np.array([hull[0, 0], hull[0, 1], 0.0, 0.0, 0.0])
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2))
    cos, sin = np.cos(angles), np.sin(angles)
    u = hull[:, 0:1] * cos + hull[:, 1:2] * sin
    v = -hull[:, 0:1] * sin + hull[:, 1:2] * cos
    extent_u, extent_v = u.max(axis=0) - u.min(axis=0), v.max(axis=0) - v.min(axis=0)
    best = int(np.argmin(extent_u * extent_v))
    mid_u = 0.5 * (u[:, best].max() + u[:, best].min())
    mid_v = 0.5 * (v[:, best].max() + v[:, best].min())
    c, s = cos[best], sin[best]
    length, width, yaw = extent_u[best], extent_v[best], angles[best]
    if width > length:
        length, width, yaw = width, length, yaw + np.pi / 2
    yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2
    return np.array([mid_u * c - mid_v * s, mid_u * s + mid_v * c, length, width, yaw])


def former_components(masks: np.ndarray, probs: np.ndarray) -> np.ndarray:
    """Each whole-grid mask's heaviest 8-connected piece, labelled on its bounding slices."""
    out = np.zeros(masks.shape, dtype=bool)
    for d, (mask, prob) in enumerate(zip(masks, probs, strict=True)):
        rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
        if len(rows) == 0:
            continue
        crop = slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)
        regions, count = ndimage.label(mask[crop], structure=EIGHT_NEIGHBOURS)
        mass = ndimage.sum_labels(prob[crop], regions, index=np.arange(1, count + 1))
        out[d][crop] = regions == 1 + int(np.argmax(mass))
    return out


def former_nms(masks: torch.Tensor, scores: torch.Tensor, threshold: float) -> torch.Tensor:
    order = torch.argsort(scores, descending=True, stable=True)
    flat = masks[order].flatten(1).to(torch.float32)  # (D, Y*X)
    inter = flat @ flat.T
    area = flat.sum(dim=1)
    iou = inter / (area[:, None] + area[None, :] - inter).clamp(min=1.0)
    suppressed = torch.zeros(len(order), dtype=torch.bool)
    kept = []
    for i in range(len(order)):
        if not suppressed[i]:
            kept.append(i)
            suppressed |= iou[i] > threshold
    return order[torch.tensor(kept, dtype=torch.long)]


def former_heights(bev_boxes: np.ndarray, points: np.ndarray, z_range) -> np.ndarray:
    boxes = np.zeros((len(bev_boxes), 7))
    boxes[:, [0, 1, 3, 4, 6]] = bev_boxes
    boxes[:, 2], boxes[:, 5] = 0.5 * sum(z_range), z_range[1] - z_range[0]
    xyz = np.asarray(points[:, :3], dtype=np.float64)  # the former float64 copy of the scan
    bottoms = np.full(len(boxes), DEFAULT_BOTTOM)
    tops = bottoms + DEFAULT_HEIGHT
    for d, indices in enumerate(point_indices_in_boxes(xyz, boxes)):
        heights = xyz[indices, 2]
        if len(indices) >= 3 and heights.max() - heights.min() >= MIN_SPAN:
            bottoms[d], tops[d] = heights.min(), heights.max()
    boxes[:, 2], boxes[:, 5] = 0.5 * (bottoms + tops), tops - bottoms
    return boxes


def former_decode(model, outputs, scan: np.ndarray) -> dict:
    """`Predictor.decode_sample` as of ce52633, on whole-grid masks."""
    knobs, grid = model.cfg.postprocess, model.grid
    class_scores, labels = query_scores(outputs.class_logits[0])
    kept = kept_queries(class_scores, knobs.score_threshold)
    logits = kept_mask_logits(outputs.mask_embedding[0], outputs.pixel_embedding[0], kept)
    probs = logits.float().sigmoid()  # (D, Y, X)
    masks = torch.from_numpy(
        former_components((probs > knobs.mask_threshold).numpy(), probs.numpy())
    )
    flat = masks.flatten(1).to(torch.float32)
    cells = flat.sum(dim=1)
    scores = class_scores[kept] * (probs.flatten(1) * flat).sum(dim=1) / cells.clamp(min=1)
    index = torch.nonzero(cells > 0).flatten()
    index = index[former_nms(masks[index], scores[index], knobs.nms_iou)]
    masks_np = masks[index].numpy()
    boxes, polygons = np.zeros((len(index), 5)), []
    for d, mask in enumerate(masks_np):
        rows, cols = np.nonzero(mask)
        hull = convex_hull(cell_corners(grid, rows, cols))
        box = former_rect(hull)
        centroid = grid.centre_of(np.stack([rows, cols], axis=1)).mean(axis=0)
        box[4] = heading_towards(centroid, box, knobs.heading_margin)
        boxes[d] = box
        polygons.append(bev_corners(box[None])[0] if knobs.footprint == "box" else hull)
    roi = model.cfg.model.grid.roi
    return {
        "labels": labels[kept][index].numpy(),
        "scores": scores[index].numpy().astype(np.float64),
        "masks": masks_np,
        "boxes": former_heights(boxes, scan[roi.contains(scan)], roi.z_range),
        "polygons": polygons,
    }


def same_detections(former: dict, now) -> tuple[bool, int]:
    """Equal (see the module docstring), and how many boxes were a tie of least area."""
    if not (
        np.array_equal(former["labels"], now.labels) and np.array_equal(former["masks"], now.masks)
    ):
        return False, 0
    if not np.allclose(former["scores"], now.scores, rtol=1e-5, atol=1e-6):
        return False, 0
    ties = 0
    for a, b in zip(former["boxes"], now.boxes, strict=True):
        if not np.allclose(a, b, atol=1e-9):  # a tie: another rectangle, other points inside
            if abs(a[3] * a[4] - b[3] * b[4]) > 1e-9:
                return False, ties
            ties += 1
    for p, q in zip(former["polygons"], now.polygons, strict=True):
        turns = [np.roll(p, k, axis=0) for k in range(len(p))]
        if len(p) != len(q) or not any(np.allclose(t, q, atol=1e-9) for t in turns):
            return False, ties
    return True, ties


def main() -> None:
    import cowin
    from cowin.data.pointfile import read_bin_points

    parser = options(__doc__, repeats=20, threads=2, bf16=False)
    parser.add_argument("--checkpoint", default=str(SHIPPED))
    args = parser.parse_args()
    begin(args)
    # the former pass's box fit, every mask kept (the module docstring)
    former = ["postprocess.box_fit=hull", "postprocess.min_mask_area=0"]
    model = cowin.load(args.checkpoint, precision="fp32", overrides=former)
    scan, name = load_scan()
    outputs = model.forward([scan])
    found = model.decode_sample(outputs, 0, scan)
    times = timed_interleaved(
        {
            "former (whole-grid masks)": lambda: former_decode(model, outputs, scan),
            "crops": lambda: model.decode_sample(outputs, 0, scan),
        },
        args.repeats,
    )
    checked, detections, ties, same = 0, 0, 0, True
    for path in sorted(SCAN.parent.glob("*.bin")) or [None]:
        points = scan if path is None else read_bin_points(path)
        out = model.forward([points])
        now = model.decode_sample(out, 0, points)
        equal, tied = same_detections(former_decode(model, out, points), now)
        same &= equal
        checked, ties = checked + 1, ties + tied
        detections += len(now.labels)
    old, new = times["former (whole-grid masks)"], times["crops"]
    print(f"{name}: {len(found.labels)} detections; min (median) ms of {args.repeats} rounds")
    for label, t in times.items():
        print(f"  {label:<28}{t['min_s'] * 1000:8.2f} ({t['median_s'] * 1000:.2f})")
    ratio = new["min_s"] / old["min_s"]
    print(f"  crops / former: {ratio:.2f} ({1 / ratio:.2f}x "
          f"faster); same detections on {checked} scans ({detections} detections, {ties} ties of "
          f"least area broken otherwise): {same}")  # fmt: skip
    record = {
        "checkpoint": shown(args.checkpoint),
        "scan": name,
        "detections": len(found.labels),
        "repeats": args.repeats,
        "times": times,
        "same_detections": {"scans": checked, "detections": detections, "ties": ties, "same": same},
    }
    write_json(args, record)


if __name__ == "__main__":
    main()
