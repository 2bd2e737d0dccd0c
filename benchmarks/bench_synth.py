"""Speed and memory of the synthetic LiDAR: a benchmark, not a test.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python -m benchmarks.bench_synth [--scans 100]
        [--json PATH]

In this process (one core) it prints: scans/s and rays/s of the ray cast alone (with the noise
and the motion distortion) over ``CAST_SCENES`` scenes of different layouts; of single-scan
scenes as the training stream makes them (scene build, cast, ground truth); and of the whole
pipeline of one SemanticKITTI sequence of ``--scans`` scans written to disk (scene, cast, noise,
ground truth, files), points per scan, and the resident memory (VmRSS) every tenth of the run,
so the trend shows whether memory grows with the number of scans. Goal: >= 5 scans of 120k
points per second per core, peak RSS < 1 GB for 10,000 scans.
"""

import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.harness import begin, options, write_json


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def report(name: str, scans: int, wall: float, cpu: float, points: float) -> dict[str, float]:
    """Per wall second and per CPU second of this process (= per core: the run is single-threaded,
    and CPU time stays honest on a machine shared with other jobs); printed and returned."""
    rays = 64 * 2048 * scans
    print(
        f"{name:<13}: {scans / wall:5.2f} scans/s wall, {scans / cpu:5.2f} scans/s per CPU-s "
        f"({rays / cpu / 1e3:4.0f}k rays/CPU-s), {points:7.0f} points/scan, {scans} scans"
    )
    return {
        "scans": scans,
        "scans_per_wall_s": scans / wall,
        "scans_per_cpu_s": scans / cpu,
        "points_per_scan": points,
    }


CAST_SCENES = 6


def bench_cast(scans: int) -> dict[str, float]:
    """The ray cast and sensor model alone, on the poses of ``CAST_SCENES`` sequences."""
    from cowin.data.synth.sensor import LidarConfig, scan
    from cowin.data.synth.sequence import motion_at
    from cowin.data.synth.world import build_scene

    config = LidarConfig()
    rng = np.random.default_rng(1)
    points, cpu, wall, done = 0, 0.0, 0.0, 0
    per_scene = max(scans // CAST_SCENES, 1)
    for index in range(CAST_SCENES):
        layout_rng = np.random.default_rng([0, index])
        scene = build_scene(layout_rng, 0.1 * per_scene)
        grid = config.grid(layout_rng)
        start, clock = time.perf_counter(), time.process_time()
        for k in range(per_scene):
            t = 0.1 * k
            pose = scene.ego_pose(t)
            solids = scene.solids_at(t, near=pose[:2, 3], radius=config.max_range + 5.0)
            motion = motion_at(scene, t)
            points += len(
                scan(config, solids, scene.ground, pose, rng, grid=grid, motion=motion).points
            )
        wall, cpu, done = (
            wall + time.perf_counter() - start,
            cpu + time.process_time() - clock,
            done + per_scene,
        )
    return report("cast only", done, wall, cpu, points / done)


def bench_training_stream(scenes: int) -> dict[str, float]:
    """Single-scan scenes as ``data.format=synthetic`` streams them (build + cast + truth)."""
    from cowin.data.synth.sequence import generate_sequence

    start, clock, points = time.perf_counter(), time.process_time(), 0
    for index in range(scenes):
        points += len(next(generate_sequence(0, index, 1)).frame.points)
    wall, cpu = time.perf_counter() - start, time.process_time() - clock
    return report("1-scan scenes", scenes, wall, cpu, points / scenes)


def bench_pipeline(scans: int, out: Path) -> dict[str, object]:
    from cowin.data.synth.generate import GenerateJob, write_scene

    job = GenerateJob(format="semantickitti", out=out, scenes=1, scans=scans, seed=0)
    marks: list[tuple[int, float]] = []
    count = [0]

    def on_scan() -> None:
        count[0] += 1
        if count[0] % max(scans // 10, 1) == 0:
            marks.append((count[0], rss_mb()))

    start, cpu = time.perf_counter(), time.process_time()
    write_scene(job, 0, on_scan=on_scan)
    elapsed, cpu = time.perf_counter() - start, time.process_time() - cpu
    files = sorted((out / "sequences" / "00" / "velodyne").glob("*.bin"))
    points = sum(p.stat().st_size for p in files) / 16 / len(files)
    figures: dict[str, object] = dict(report("pipeline", scans, elapsed, cpu, points))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print("RSS trend (scans: MB): " + ", ".join(f"{n}: {mb:.0f}" for n, mb in marks))
    print(f"peak RSS  : {peak:.0f} MB")
    return figures | {"rss_mb_by_scans": dict(marks), "peak_rss_mb": peak}


def main() -> None:
    # numpy only, one process: no torch threads or precisions to choose
    parser = options(__doc__, repeats=None, threads=None, bf16=False)
    parser.add_argument("--scans", type=int, default=100)
    parser.add_argument(
        "--out", type=Path, default=None, help="where to write (default: a temp dir)"
    )
    args = parser.parse_args()
    begin(args, torch=False)  # the CPUs here differ: compare within one run
    record: dict[str, object] = {
        "cast_only": bench_cast(min(args.scans, 36)),
        "training_stream": bench_training_stream(min(args.scans, 20)),
    }
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        record["pipeline"] = bench_pipeline(args.scans, args.out)
    else:
        with tempfile.TemporaryDirectory() as tmp:
            record["pipeline"] = bench_pipeline(args.scans, Path(tmp))
    write_json(args, record, torch=False)


if __name__ == "__main__":
    main()
