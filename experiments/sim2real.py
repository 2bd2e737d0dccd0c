"""Sim-to-real probes: which difference between the synthetic world and genuine scans costs a
checkpoint its accuracy on the genuine ones. Each probe changes one thing.

    python -m experiments.sim2real [--checkpoint checkpoints/cowin_synthetic.pt] [--name NAME]
                                   [--scenes 8]

writes ``docs/results/sim2real_probes_NAME.json`` (NAME: the checkpoint's file stem by default):

* ``genuine_kitti`` / ``genuine_semantickitti``: the genuine samples as they are: detections and
  false positives per scan (score >= the checkpoint's own threshold), false positives by what they
  sit on, centre-distance recall (1 m, 2 m), all-point BEV AP50 (KITTI: over vehicles with >= 10
  points, the others ignored), median heading error of matched vehicles, vehicles at BEV IoU >=
  0.7; SemanticKITTI also its BEV mask AP50 (its footprints from 3 scans cover only the seen part
  of many cars, so BEV box AP and centre recall stand beside it);
* synthetic validation scenes (``SYNTHETIC_VAL_SEED``, never trained on) holding >= 4 vehicles of
  >= 100 points: ``turned_vehicles`` (each vehicle turned in place by 10 / 20 / 30 / 45 deg and the
  scene re-cast: recall at BEV IoU 0.5 and centre recall), ``turned_scan`` (the whole scan turned
  about the sensor by 30 deg), ``isolation`` (the scene re-cast with all / 3 / 1 of its vehicles:
  recall of vehicles with >= 100 points);
* ``empty_street`` (those scenes with no vehicle: detections per scan), the same streets with the
  genuine SemanticKITTI clutter pasted in (``street_with_genuine_clutter``), genuine KITTI ground
  points alone (``genuine_ground_only``), and the genuine KITTI vehicles pasted into the empty
  synthetic streets, set on their ground (``genuine_cars_in_synthetic_street``: found of 12, and
  per vehicle its points, range, best BEV IoU and the nearest detection's centre, size and heading
  errors).

The genuine scans are a development check: nothing is trained or tuned on them. With the
positional arguments ``NAME CHECKPOINT`` the script runs the older intensity / density rewrites
of the genuine scans instead (experiments/sim2real_legacy.py; ``docs/results/sim2real_NAME.json``).
"""

import argparse
import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from experiments import probe_metrics as pm

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "real"
RESULTS = REPO / "docs" / "results"
ANGLES = (10, 20, 30, 45)
VEHICLE_IDS = (10, 13, 16, 18, 20, 252, 256, 257, 258, 259)
GROUND_IDS = (40, 44, 48, 49, 60, 72)  # road, parking, sidewalk, other-ground, markings, terrain
# Genuine SemanticKITTI clutter: everything that stands and is no vehicle and no person.
CLUTTER_IDS = (11, 15, 50, 51, 52, 70, 71, 80, 81, 99)


class Probe:
    """The checkpoint and what every probe shares: the ROI and the score threshold."""

    def __init__(self, checkpoint: Path, device: str, overrides: tuple[str, ...] = ()) -> None:
        import cowin

        self.predictor = cowin.load(checkpoint, device=device, overrides=overrides)
        self.roi = self.predictor.cfg.model.grid.roi
        self.threshold = self.predictor.cfg.postprocess.score_threshold

    def detect(self, points: np.ndarray):
        """The checkpoint's detections of one scan, those at or above its threshold."""
        found = self.predictor.predict(points)
        keep = found.scores >= self.threshold
        return found, keep

    def frame(self, points: np.ndarray, gt_boxes: np.ndarray, ignore: np.ndarray) -> pm.Frame:
        found, keep = self.detect(points)
        boxes = found.boxes[keep][:, [0, 1, 3, 4, 6]] if keep.any() else np.zeros((0, 5))
        return pm.Frame(boxes=boxes, scores=found.scores[keep], gt=gt_boxes, ignore=ignore)

    def in_roi(self, boxes: np.ndarray) -> np.ndarray:
        (x0, x1), (y0, y1) = self.roi.x_range, self.roi.y_range
        return (boxes[:, 0] >= x0) & (boxes[:, 0] < x1) & (boxes[:, 1] >= y0) & (boxes[:, 1] < y1)


def counts_in_boxes(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    from cowin.geometry import points_in_boxes

    if len(boxes) == 0:
        return np.zeros(0, dtype=np.int64)
    return points_in_boxes(points.astype(np.float64), boxes).sum(axis=1)


def roi_vehicles(probe: Probe, scan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A synthetic scan's vehicles in the ROI: actor indices, 3D boxes, points in the ROI."""
    vehicles = [i for i in scan.frame.instances if i.class_name in ("Car", "Van", "Truck")]
    actors = np.array([int(i.track_id) - 1 for i in vehicles], dtype=np.int64)
    boxes = np.array([i.box for i in vehicles]).reshape(-1, 7)
    inside = probe.in_roi(boxes)
    points = scan.frame.points[probe.roi.contains(scan.frame.points)]
    return actors[inside], boxes[inside], counts_in_boxes(points, boxes[inside])


def synthetic_truth(probe: Probe, scan, min_points: int) -> tuple[np.ndarray, np.ndarray]:
    """BEV boxes of a synthetic scan's vehicles in the ROI; ignored under ``min_points``."""
    _, boxes, counts = roi_vehicles(probe, scan)
    return boxes[:, [0, 1, 3, 4, 6]], counts < min_points


def pick_scenes(probe: Probe, count: int) -> list:
    """The first validation scenes with >= 4 vehicles of >= 100 points in the ROI."""
    from cowin.data.config import SYNTHETIC_VAL_SEED
    from cowin.data.synth.probes import probe_scene

    chosen, index = [], 0
    while len(chosen) < count and index < 40 * count:
        scene = probe_scene(SYNTHETIC_VAL_SEED, index)
        _, sparse = synthetic_truth(probe, scene.cast(), 100)
        if (~sparse).sum() >= 4:
            chosen.append(scene)
        index += 1
    return chosen


def score(frames: list[pm.Frame]) -> dict:
    return {
        "recall_iou50": pm.recall(frames, 0.5),
        "centre_recall_2m": pm.centre_recall(frames, 2.0),
        "vehicles": int(sum((~f.ignore).sum() for f in frames)),
        "detections_per_scan": float(np.mean([len(f.boxes) for f in frames])),
    }


def turned_vehicles(probe: Probe, scenes: list) -> dict:
    from cowin.data.synth.probes import turned_vehicles as turn

    out = {}
    for angle in (0, *ANGLES):
        frames = []
        for s in scenes:
            scan = s.cast(turn(s.scene, np.radians(angle)))
            gt, ignore = synthetic_truth(probe, scan, 20)
            frames.append(probe.frame(scan.frame.points, gt, ignore))
        out[f"{angle}deg"] = score(frames)
    base = out["0deg"]["recall_iou50"]
    for angle in ANGLES:
        out[f"{angle}deg"]["of_unturned"] = (
            out[f"{angle}deg"]["recall_iou50"] / base if base else None
        )
    return out


def turned_scan(probe: Probe, scenes: list, angle: float = 30.0) -> dict:
    from cowin.data.synth.probes import turn_scan

    frames = []
    for s in scenes:
        scan = s.cast()
        boxes = np.array(
            [i.box for i in scan.frame.instances if i.class_name in ("Car", "Van", "Truck")]
        )
        points, boxes = turn_scan(scan.frame.points, boxes.reshape(-1, 7), np.radians(angle))
        boxes = boxes[probe.in_roi(boxes)]
        counts = counts_in_boxes(points[probe.roi.contains(points)], boxes)
        frames.append(probe.frame(points, boxes[:, [0, 1, 3, 4, 6]], counts < 20))
    return {f"{angle:.0f}deg": score(frames)}


def isolation(probe: Probe, scenes: list) -> dict:
    """All / 3 / 1 of each scene's vehicles re-cast; the recall of the >= 100-point ones."""
    from cowin.data.synth.probes import is_vehicle, some_vehicles

    out = {}
    for kept in ("all", 3, 1):
        frames = []
        for s in scenes:
            vehicles = np.flatnonzero(is_vehicle(s.scene))
            if kept != "all":  # kept vehicles drawn from those with >= 100 points in the ROI
                actors, _, counts = roi_vehicles(probe, s.cast())
                rng = np.random.default_rng(s.index)
                vehicles = rng.choice(actors[counts >= 100], size=kept, replace=False)
            scan = s.cast(some_vehicles(s.scene, np.asarray(vehicles)))
            gt, ignore = synthetic_truth(probe, scan, 100)
            frames.append(probe.frame(scan.frame.points, gt, ignore))
        out[str(kept)] = score(frames)
    base = out["all"]["recall_iou50"]
    out["lone_of_all"] = out["1"]["recall_iou50"] / base if base else None
    return out


def empty_streets(probe: Probe, scenes: list) -> tuple[dict, list[np.ndarray]]:
    from cowin.data.synth.probes import without_vehicles

    clouds = [s.cast(without_vehicles(s.scene)).frame.points for s in scenes]
    counts = [int(probe.detect(p)[1].sum()) for p in clouds]
    return {"detections_per_scan": float(np.mean(counts)), "per_scan": counts}, clouds


def genuine_kitti(probe: Probe, root: Path) -> tuple[dict, list]:
    """The genuine KITTI frames as they are (module docstring), and the frames for later probes."""
    from cowin.data.kitti import camera_fov_mask
    from cowin.data.synth.realism import ground_mask, real_kitti_frames

    frames, scored, sits = real_kitti_frames(root), [], {}
    for frame in frames:
        vehicles = [i for i in frame.instances if i.class_name in ("Car", "Van", "Truck")]
        gt = np.array([i.box for i in vehicles]).reshape(-1, 7)
        found, keep = probe.detect(frame.points)
        keep &= camera_fov_mask(found.boxes[:, :3], frame.calib) if len(found) else keep
        entry = pm.Frame(
            boxes=found.boxes[keep][:, [0, 1, 3, 4, 6]].reshape(-1, 5),
            scores=found.scores[keep],
            gt=gt[:, [0, 1, 3, 4, 6]],
            ignore=np.array([i.num_points < 10 for i in vehicles], dtype=bool),
        )
        scored.append(entry)
        polygons = [p for p, k in zip(found.polygons, keep, strict=True) if k]
        ground = ground_mask(frame.points)
        for d in np.flatnonzero(pm.false_positives(entry)):
            where = pm.what_it_sits_on(polygons[d], frame.points, ground, None)
            sits[where] = sits.get(where, 0) + 1
    return genuine_summary(scored, sits), frames


def genuine_summary(frames: list[pm.Frame], sits: dict) -> dict:
    every = [pm.Frame(boxes=f.boxes, scores=f.scores, gt=f.gt) for f in frames]  # >= 1 point
    yaw = np.concatenate([pm.yaw_errors(f, 0.5) for f in every] or [np.zeros(0)])
    best = np.concatenate([pm.best_ious(f) for f in every] or [np.zeros(0)])
    return {
        "scans": len(frames),
        "vehicles": int(sum(len(f.gt) for f in frames)),
        "detections_per_scan": float(np.mean([len(f.boxes) for f in frames])),
        "false_positives_per_scan": float(np.mean([pm.false_positives(f).sum() for f in frames])),
        "false_positives_by_what_they_sit_on": dict(sorted(sits.items(), key=lambda kv: -kv[1])),
        "centre_recall_1m": pm.centre_recall(every, 1.0),
        "centre_recall_2m": pm.centre_recall(every, 2.0),
        "bev_ap50_min10_points": pm.average_precision(frames, 0.5),
        "bev_ap50_all": pm.average_precision(every, 0.5),
        "median_yaw_error_deg": float(np.median(yaw)) if len(yaw) else None,
        "vehicles_at_iou70": int(np.sum(best >= 0.7)),
    }


def genuine_semantickitti(probe: Probe, root: Path) -> tuple[dict, list[np.ndarray]]:
    """The genuine SemanticKITTI scans: as KITTI's, plus the BEV mask AP50; and their clutter."""
    from cowin.data.synth.realism import ground_mask, real_semantickitti_frames
    from cowin.eval.masks import mask_ap
    from cowin.inference.frames import frame_name, gt_frame_record

    frames = real_semantickitti_frames(root)
    folder = root / "semantickitti" / "sequences" / "00" / "labels"
    scored, sits, gts, preds, clutter = [], {}, [], [], []
    for frame in frames:
        labels = np.fromfile(folder / f"{frame.frame_id}.label", dtype=np.uint32) & 0xFFFF
        found, keep = probe.detect(frame.points)
        gt = np.array([i.box for i in frame.instances]).reshape(-1, 7)[:, [0, 1, 3, 4, 6]]
        entry = pm.Frame(
            boxes=found.boxes[keep][:, [0, 1, 3, 4, 6]].reshape(-1, 5),
            scores=found.scores[keep],
            gt=gt,
        )
        scored.append(entry)
        polygons = [p for p, k in zip(found.polygons, keep, strict=True) if k]
        ground = ground_mask(frame.points)
        for d in np.flatnonzero(pm.false_positives(entry)):
            where = pm.what_it_sits_on(polygons[d], frame.points, ground, labels)
            sits[where] = sits.get(where, 0) + 1
        gts.append(gt_frame_record(frame, probe.predictor.cfg, view_only=False))
        preds.append(found.to_record(frame_name(frame)))
        clutter.append(frame.points[np.isin(labels, CLUTTER_IDS)])
    summary = genuine_summary(scored, sits)
    summary["mask_ap50"] = 100.0 * mask_ap(gts, preds).overall.ap50
    return summary, clutter


def street_with_clutter(probe: Probe, streets: list[np.ndarray], clutter: list) -> dict:
    """Each empty street with one genuine scan's standing clutter pasted in."""
    counts = []
    for k, street in enumerate(streets):
        points = np.concatenate([street, clutter[k % len(clutter)]]).astype(np.float32)
        counts.append(int(probe.detect(points)[1].sum()))
    return {"detections_per_scan": float(np.mean(counts)), "per_scan": counts}


def ground_only(probe: Probe, frames: list) -> dict:
    """The genuine KITTI frames' ground points alone (`cowin.data.synth.realism.ground_mask`)."""
    from cowin.data.synth.realism import ground_mask

    counts = [int(probe.detect(f.points[ground_mask(f.points)])[1].sum()) for f in frames]
    return {"detections_per_scan": float(np.mean(counts)), "per_scan": counts}


def cars_in_street(probe: Probe, frames: list, streets: list[np.ndarray]) -> dict:
    """The genuine KITTI vehicles pasted, frame by frame, into the empty synthetic streets."""
    from cowin.data.synth.probes import paste_vehicles

    scored, rows = [], []
    for k, frame in enumerate(frames):
        vehicles = [i for i in frame.instances if i.class_name in ("Car", "Van", "Truck")]
        if not vehicles:
            continue
        boxes = np.stack([i.box for i in vehicles])
        clouds = [frame.points[i.point_indices] for i in vehicles]
        points, boxes = paste_vehicles(streets[k % len(streets)], clouds, boxes)
        scored.append(probe.frame(points, boxes[:, [0, 1, 3, 4, 6]], np.zeros(len(boxes), bool)))
        rows += [
            {"frame": frame.frame_id, "points": len(cloud),
             "range_m": round(float(np.hypot(*box[:2])), 1)} | row
            for cloud, box, row in zip(clouds, boxes, pm.vehicle_report(scored[-1]), strict=True)
        ]  # fmt: skip
    found = sum(int((pm.match(f, 0.5)[1] >= 0).sum()) for f in scored)
    near = sum(round(pm.centre_recall([f], 2.0) * len(f.gt)) for f in scored)
    total = sum(len(f.gt) for f in scored)
    return {
        "vehicles": total,
        "found_iou50": found,
        "found_centre_2m": near,
        "per_vehicle": rows,
    }


def run_suite(args: argparse.Namespace) -> dict:
    probe = Probe(args.checkpoint, args.device, tuple(args.set))
    scenes = pick_scenes(probe, args.scenes)
    kitti, kitti_frames = genuine_kitti(probe, args.real)
    semantic, clutter = genuine_semantickitti(probe, args.real)
    empty, streets = empty_streets(probe, scenes)
    return {
        "genuine_kitti": kitti,
        "genuine_semantickitti": semantic,
        "synthetic_scenes": [s.index for s in scenes],
        "turned_vehicles": turned_vehicles(probe, scenes),
        "turned_scan": turned_scan(probe, scenes),
        "isolation": isolation(probe, scenes),
        "empty_street": empty,
        "street_with_genuine_clutter": street_with_clutter(probe, streets, clutter),
        "genuine_ground_only": ground_only(probe, kitti_frames),
        "genuine_cars_in_synthetic_street": cars_in_street(probe, kitti_frames, streets),
        "score_threshold": probe.threshold,
        "postprocess": asdict(probe.predictor.cfg.postprocess),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("legacy", nargs="*", help="NAME CHECKPOINT: the older genuine rewrites")
    parser.add_argument(
        "--checkpoint", type=Path, default=REPO / "checkpoints" / "cowin_synthetic.pt"
    )
    parser.add_argument("--name", default=None, help="the JSON's name (default: the file stem)")
    parser.add_argument("--scenes", type=int, default=8, help="synthetic scenes to probe")
    parser.add_argument("--real", type=Path, default=REAL)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--probes", default=None, help="legacy mode: comma-separated subset")
    parser.add_argument("--work", type=Path, default=REPO / "runs" / "results" / "sim2real")
    parser.add_argument("--post", choices=("ours", "literal"), default="ours")
    parser.add_argument(
        "--set", action="append", default=[], help="an override, e.g. postprocess.box_fit=hull"
    )
    args = parser.parse_args()
    if not args.real.is_dir():
        sys.exit(f"no genuine scans at {args.real}: the probes need ../shared/data/real")
    if args.legacy:
        from experiments.sim2real_legacy import run

        args.name, args.checkpoint = args.legacy[0], Path(args.legacy[1])
        return run(args)
    start = time.perf_counter()
    name = args.name or args.checkpoint.stem
    results = run_suite(args)
    from cowin.machine import describe

    payload = {
        "command": f"python -m experiments.sim2real --checkpoint {args.checkpoint} "
        f"--name {name} --scenes {args.scenes}" + "".join(f" --set {o}" for o in args.set),
        "checkpoint": str(args.checkpoint),
        "seconds": time.perf_counter() - start,
        "machine": describe(),
        "probes": results,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"sim2real_probes_{name}.json"
    path.write_text(json.dumps(payload, indent=2, default=float) + "\n")
    print(json.dumps(results, indent=2, default=float))
    print(f"wrote {path.relative_to(REPO)}")


if __name__ == "__main__":
    main()
