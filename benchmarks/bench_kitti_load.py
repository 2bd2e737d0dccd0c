"""Benchmark: load a 120k-point KITTI frame with 30 instances, ROI-filter it, rasterise footprints.

Issue 2, item 11: target <= 15 ms per frame on one core. Writes a synthetic frame in the KITTI
layout to a temporary folder, then times ``load_kitti_frame`` + ``Roi.contains`` + rasterising every
footprint on a 0.2 m grid (median of repeats), with numpy/BLAS and torch pinned to one thread.
Also times each step alone, and the bucketed `cowin.geometry.point_indices_in_boxes` against a
naive scan of all points per box (`points_in_box` in a loop), in the same run.

    python benchmarks/bench_kitti_load.py [--repeats 50]
"""

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_name] = "1"  # before numpy is imported, or BLAS has already started its threads

import argparse  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

from cowin.data.calib import KittiCalib  # noqa: E402
from cowin.data.kitti import lidar_box_to_kitti_object, load_kitti_frame, write_kitti_sample  # noqa: E402
from cowin.geometry import (  # noqa: E402
    BevGrid,
    Roi,
    point_indices_in_boxes,
    points_in_box,
    rasterize_polygons,
)
from cowin.machine import cpu_line  # noqa: E402

ROI = Roi(x_range=(0.0, 70.4), y_range=(-40.0, 40.0), z_range=(-3.0, 1.0))  # KITTI's usual ROI
GRID = BevGrid.from_roi(ROI, 0.2)
# 000008's calibration, rounded: KITTI-like P2, R0_rect and Tr_velo_to_cam.
CALIB = KittiCalib(
    P2=np.array([[721.54, 0, 609.56, 44.857], [0, 721.54, 172.85, 0.2164], [0, 0, 1, 0.0027]]),
    R0_rect=np.array(
        [[0.99992, 0.00984, -0.00744], [-0.00987, 0.99994, -0.00428], [0.00740, 0.00435, 0.99996]]
    ),
    Tr_velo_to_cam=np.array(
        [
            [0.00023, -0.99994, -0.01040, -0.00399],
            [0.01045, 0.01040, -0.99989, -0.07631],
            [0.99994, 0.00012, 0.01045, -0.27178],
        ]
    ),
)


def synthetic_scene(
    rng: np.random.Generator, num_points: int, num_boxes: int
) -> tuple[np.ndarray, np.ndarray]:
    """A ground disc with 30 parked-car-sized boxes, each holding some of the points."""
    boxes = np.zeros((num_boxes, 7))
    boxes[:, 0] = rng.uniform(5, 65, num_boxes)
    boxes[:, 1] = rng.uniform(-30, 30, num_boxes)
    boxes[:, 2] = -0.9
    boxes[:, 3:6] = rng.normal([4.0, 1.7, 1.5], [0.4, 0.1, 0.1], size=(num_boxes, 3))
    boxes[:, 6] = rng.uniform(-np.pi, np.pi, num_boxes)
    on_objects = num_points // 4
    per_box = on_objects // num_boxes
    local = rng.uniform(-0.5, 0.5, size=(per_box * num_boxes, 3))
    local *= np.repeat(boxes[:, 3:6], per_box, 0)  # uniform inside each box, in its own frame
    yaw = np.repeat(boxes[:, 6], per_box)
    xy = np.stack(
        [
            np.cos(yaw) * local[:, 0] - np.sin(yaw) * local[:, 1],
            np.sin(yaw) * local[:, 0] + np.cos(yaw) * local[:, 1],
        ],
        axis=1,
    )
    objects = np.concatenate([xy, local[:, 2:]], axis=1) + np.repeat(boxes[:, :3], per_box, 0)
    rest = num_points - len(objects)
    radius, angle = rng.uniform(2, 80, rest), rng.uniform(-np.pi, np.pi, rest)
    height = rng.normal(-1.7, 0.2, rest)
    ground = np.stack([radius * np.cos(angle), radius * np.sin(angle), height], axis=1)
    xyz = np.concatenate([ground, objects])
    points = np.concatenate([xyz, rng.uniform(0, 1, (num_points, 1))], axis=1).astype(np.float32)
    return points, boxes


def median_ms(step: Callable[[], object], repeats: int) -> tuple[float, float]:
    """Median wall-clock and median CPU (process) time in ms; CPU time is robust to a busy host."""
    step()  # warm up (file cache, imports)
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        step()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return 1000 * statistics.median(wall), 1000 * statistics.median(cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=50)
    args = parser.parse_args()
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    print(cpu_line())  # the CPUs here differ: compare within one run
    rng = np.random.default_rng(0)
    points, boxes = synthetic_scene(rng, 120_000, 30)
    objects = [lidar_box_to_kitti_object(box, CALIB, "Car") for box in boxes]
    with tempfile.TemporaryDirectory() as folder:
        write_kitti_sample(folder, "000000", points, objects, CALIB)
        frame = load_kitti_frame(folder, "000000")

        def pipeline() -> None:
            loaded = load_kitti_frame(folder, "000000")
            roi_points = loaded.points[ROI.contains(loaded.points)]
            masks = rasterize_polygons(GRID, [inst.footprint for inst in loaded.instances])
            assert len(roi_points) > 0 and masks.any()

        total = median_ms(pipeline, args.repeats)
        steps = {
            "load_kitti_frame": median_ms(lambda: load_kitti_frame(folder, "000000"), args.repeats),
            "  of which points in boxes (bucketed)": median_ms(
                lambda: point_indices_in_boxes(frame.points, frame.boxes), args.repeats
            ),
            "Roi.contains + select": median_ms(
                lambda: frame.points[ROI.contains(frame.points)], args.repeats
            ),
            "rasterise 30 footprints": median_ms(
                lambda: rasterize_polygons(GRID, [inst.footprint for inst in frame.instances]),
                args.repeats,
            ),
            "naive per-box scan": median_ms(
                lambda: [points_in_box(frame.points, box) for box in frame.boxes], args.repeats
            ),
        }
    print(
        f"frame: {len(frame.points)} points, {len(frame.instances)} instances, "
        f"{sum(i.num_points for i in frame.instances)} points in boxes; grid {GRID.shape}"
    )
    print(f"{'step':<40} {'wall':>7}    {'cpu':>7}")
    for name, (wall, cpu) in steps.items():
        print(f"{name:<40} {wall:7.2f} ms {cpu:7.2f} ms")
    fast = steps["  of which points in boxes (bucketed)"][0]
    ratio = steps["naive per-box scan"][0] / fast
    print(f"bucketed points-in-boxes is {ratio:.1f}x faster than the naive per-box scan")
    wall, cpu = total
    verdict = "meets" if wall <= 15.0 else "MISSES"
    print(
        f"load + ROI + rasterise: {wall:.2f} ms per frame wall ({cpu:.2f} ms CPU), median of "
        f"{args.repeats}, 1 thread; {verdict} the 15 ms target"
    )


if __name__ == "__main__":
    main()
