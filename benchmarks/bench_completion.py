"""Benchmark: build the complete-footprint aggregation of a long synthetic SemanticKITTI sequence.

Writes (cheaply, into a temporary folder) a sequence of ``--scans`` small scans: the sensor drives
0.5 m per scan along a straight road lined with parked cars every 8 m on both sides (about a dozen
within 30 m of every scan), plus one moving car; each scan holds ``--points`` ground points and the
sensor-facing sides of the cars in range. Then it builds the aggregation once
(`cowin.data.completion_cache.load_completion`, streaming the scans) and reports wall time, peak
RSS (``resource.getrusage``) and, with ``--tracemalloc``, the peak of traced allocations during the
build. The target (issue 2, item 6): a 4,500-scan sequence within 4 GB.

    python benchmarks/bench_completion.py --scans 4500
    python benchmarks/bench_completion.py --scans 200        # quick run
"""

import argparse
import resource
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from cowin.conventions import join_semantickitti_label
from cowin.data.completion import SequenceCompletion
from cowin.data.completion_cache import completion_rows, load_completion
from cowin.data.semantickitti import write_calib, write_poses
from cowin.data.semantickitti_io import camera_poses, transform_points, write_scan

TR = np.array([[0.0, -1, 0, 0.0], [0, 0, -1, -0.08], [1, 0, 0, -0.27], [0, 0, 0, 1]])
CAR_LENGTH, CAR_WIDTH = 4.2, 1.8
STEP, SPACING, RANGE = 0.5, 8.0, 30.0


def _pose(s: int) -> np.ndarray:
    pose = np.eye(4)
    yaw = 0.02 * np.sin(0.01 * s)  # a gentle wiggle, so poses are not pure translations
    pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    pose[:3, 3] = [STEP * s, 0.0, 1.7]
    return pose


def _car_faces(cx: float, cy: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """(start, end, outward normal) of a parked car's four sides, heading along x."""
    hx, hy = CAR_LENGTH / 2, CAR_WIDTH / 2
    c = np.array([[cx - hx, cy - hy], [cx + hx, cy - hy], [cx + hx, cy + hy], [cx - hx, cy + hy]])
    normals = np.array([[0.0, -1], [1, 0], [0, 1], [-1, 0]])
    return [(c[i], c[(i + 1) % 4], normals[i]) for i in range(4)]


def _car_points(cx: float, cy: float, sensor: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """About 150 points on the sides of a car that face the sensor (world frame)."""
    parts = []
    for start, end, normal in _car_faces(cx, cy):
        if np.dot(sensor - start, normal) <= 0:
            continue  # the sensor is behind this side
        t = rng.uniform(0, 1, (75, 1))
        xy = start + t * (end - start)
        parts.append(np.c_[xy, rng.uniform(0.2, 1.5, len(xy))])
    return np.concatenate(parts)


def _scan(s: int, num_points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """World points and labels of scan s: ground, parked cars in range, one moving car."""
    sensor = _pose(s)[:2, 3]
    ground = np.c_[
        rng.uniform(-RANGE, RANGE, (num_points, 2)) + sensor, rng.normal(0, 0.02, num_points)
    ]
    parts, labels = (
        [ground],
        [join_semantickitti_label(np.full(num_points, 40), np.zeros(num_points, np.int64))],
    )
    first = int(np.ceil((sensor[0] - RANGE) / SPACING))
    for slot in range(max(first, 0), int((sensor[0] + RANGE) / SPACING) + 1):
        for side, cy in ((0, -5.0), (1, 5.0)):
            car = _car_points(slot * SPACING, cy, sensor, rng)
            parts.append(car)
            labels.append(
                join_semantickitti_label(
                    np.full(len(car), 10), np.full(len(car), 2 * slot + side + 1)
                )
            )
    mover = _car_points(sensor[0] + 12.0, 1.8, sensor, rng)  # overtaking at the same speed
    parts.append(mover)
    labels.append(join_semantickitti_label(np.full(len(mover), 252), np.full(len(mover), 65000)))
    return np.concatenate(parts), np.concatenate(labels)


def write_sequence(root: Path, num_scans: int, num_points: int) -> Path:
    """Write the synthetic sequence ``root/sequences/00`` scan by scan (never all in memory)."""
    seq = root / "sequences" / "00"
    rng = np.random.default_rng(0)
    for s in range(num_scans):
        world, labels = _scan(s, num_points, rng)
        xyz = transform_points(np.linalg.inv(_pose(s)), world)
        write_scan(seq, f"{s:06d}", np.c_[xyz, np.zeros(len(xyz))].astype(np.float32), labels)
    poses = np.stack([_pose(s) for s in range(num_scans)])
    write_poses(seq / "poses.txt", camera_poses(poses, TR))
    write_calib(seq / "calib.txt", {"P0": np.eye(4), "Tr": TR})
    return seq


def _peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # Linux: KiB


def _report(completion: SequenceCompletion, build_s: float, cached_s: float, scans: int) -> None:
    complete = sum(fp is not None for fp in completion.footprints)
    areas = [r.complete_area for r in completion_rows(completion)]
    dynamic = int(completion.dynamic.sum())
    print(f"build: {build_s:.1f} s ({1000 * build_s / scans:.2f} ms/scan)")
    print(f"cached load: {cached_s:.2f} s")
    print(f"objects: {len(completion.keys)}, dynamic: {dynamic}, complete: {complete}")
    print(f"median complete area: {np.median(areas):.2f} m^2 (true {CAR_LENGTH * CAR_WIDTH:.2f})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scans", type=int, default=4500)
    parser.add_argument("--points", type=int, default=5000, help="ground points per scan")
    parser.add_argument("--tracemalloc", action="store_true", help="trace allocations (slower)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        start = time.perf_counter()
        seq = write_sequence(root, args.scans, args.points)
        mib = sum(p.stat().st_size for p in seq.rglob("*")) / 2**20
        print(f"wrote {args.scans} scans ({mib:.0f} MiB) in {time.perf_counter() - start:.1f} s")
        rss_before = _peak_rss_mib()
        if args.tracemalloc:
            tracemalloc.start()
        start = time.perf_counter()
        completion = load_completion(root, "00", cache_dir=root / "cache")
        build_s = time.perf_counter() - start
        traced = tracemalloc.get_traced_memory()[1] / 2**20 if args.tracemalloc else float("nan")
        tracemalloc.stop()
        start = time.perf_counter()
        load_completion(root, "00", cache_dir=root / "cache")
        cached_s = time.perf_counter() - start
    _report(completion, build_s, cached_s, args.scans)
    peak = _peak_rss_mib()
    print(f"peak RSS: {peak:.0f} MiB (before the build: {rss_before:.0f} MiB)")
    print(f"traced peak during the build: {traced:.0f} MiB; within 4 GB: {peak < 4096}")


if __name__ == "__main__":
    main()
