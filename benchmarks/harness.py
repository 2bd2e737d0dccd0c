"""What every benchmark shares: its options, the machine line printed first, one timing loop, JSON.

A benchmark builds its parser with `options` (``--repeats``, ``--threads``, ``--bf16
auto|on|off``, ``--json PATH``, plus its own), calls `begin` (torch's threads set, the CPU and its
bf16 support printed as the first line, the precisions to time), times its variants with
`timed_interleaved` (the variants take turns, so a burst of load from other processes hits all of
them alike; the min is the figure, the median beside it) and ends with `write_json`. The machines
here differ (an Intel with AMX, an AMD EPYC with AVX2 only, where bf16 is ~150x slower, one with
AVX512_BF16), so figures compare only within one run.

    python -m benchmarks.bench_model --repeats 5 --threads 2 --bf16 auto --json out.json
"""

import argparse
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cowin.files import relative_inside

REPO = Path(__file__).resolve().parents[1]
# The genuine samples: $COWIN_REAL_DATA, as the tests read them, else ../shared/data/real.
REAL = Path(os.environ.get("COWIN_REAL_DATA") or REPO.parent / "shared" / "data" / "real")
SCAN = REAL / "kitti" / "training" / "velodyne" / "000008.bin"  # 122,555 points, a busy street
SHIPPED = REPO / "checkpoints" / "cowin_synthetic.pt"


def options(
    doc: str | None, *, repeats: int | None = 5, threads: int | None = 2, bf16: bool = True
) -> argparse.ArgumentParser:
    """The parser every benchmark starts from: its docstring's first line, the shared options.

    ``repeats=None`` / ``threads=None`` / ``bf16=False``: a benchmark that times no rounds, sets no
    thread count (a GPU run, or numpy pinned to one thread) or runs fp32 only leaves that one out.
    """
    from cowin.machine import BF16_CHOICES

    parser = argparse.ArgumentParser(description=(doc or "").strip().splitlines()[0])
    if repeats is not None:
        parser.add_argument(
            "--repeats", type=int, default=repeats, help="timed rounds, after one warm-up each"
        )
    if threads is not None:
        parser.add_argument("--threads", type=int, default=threads, help="torch's thread count")
    if bf16:
        parser.add_argument(
            "--bf16",
            choices=BF16_CHOICES,
            default="auto",
            help="auto: the bf16 rows only where the CPU has native bf16 (AMX / AVX512_BF16)",
        )
    parser.add_argument("--json", type=Path, metavar="PATH", help="also write the figures here")
    return parser


@dataclass(frozen=True)
class Run:
    """What `begin` resolved: the precisions to time (``fp32``, and ``bf16`` where it runs) and,
    when bf16 is left out, the line that said why (None when it runs or has no ``--bf16``)."""

    precisions: tuple[str, ...]
    skipped: str | None = None


def begin(args: argparse.Namespace, *, torch: bool = True) -> Run:
    """Set torch's threads and print the machine line first (and why bf16 is left out, if it is).

    ``torch=False``: a numpy-only benchmark; the line names the CPU without importing torch.
    """
    from cowin.machine import benchmark_precisions, cpu_line

    if not torch:
        print(cpu_line())
        return Run(precisions=("fp32",))
    import torch as _torch

    from cowin.machine import describe_line

    if getattr(args, "threads", None) is not None:
        _torch.set_num_threads(args.threads)
    print(describe_line())
    if not hasattr(args, "bf16"):
        return Run(precisions=("fp32",))
    precisions, skipped = benchmark_precisions(args.bf16)
    if skipped:
        print(skipped)
    return Run(precisions=tuple(precisions), skipped=skipped)


def timed_rounds(
    calls: dict[str, Callable[[], object]],
    repeats: int,
    synchronise: Callable[[], object] = lambda: None,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, list[float]]:
    """Seconds of each call in each of ``repeats`` rounds, after one warm-up call each; the calls
    take turns. ``synchronise`` runs before and after each timed call (a GPU's queue); ``clock``
    is wall time unless a benchmark asks for CPU time (``time.process_time``)."""
    for call in calls.values():
        call()  # warm-up: the allocator, oneDNN's primitive caches, lazy initialisations
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, call in calls.items():
            synchronise()
            start = clock()
            call()
            synchronise()
            times[name].append(clock() - start)
    return times


def timed_interleaved(
    calls: dict[str, Callable[[], object]],
    repeats: int,
    synchronise: Callable[[], object] = lambda: None,
    clock: Callable[[], float] = time.perf_counter,
) -> dict[str, dict[str, float]]:
    """Min and median seconds of each call over `timed_rounds` (the min is the most robust figure
    on a shared CPU)."""
    times = timed_rounds(calls, repeats, synchronise, clock)
    return {n: {"min_s": min(t), "median_s": statistics.median(t)} for n, t in times.items()}


def with_bf16(call: Callable[[], object], device_type: str = "cpu") -> Callable[[], object]:
    """``call`` under bf16 autocast."""
    import torch

    def run() -> object:
        with torch.autocast(device_type, dtype=torch.bfloat16):
            return call()

    return run


def load_scan() -> tuple[Any, str]:
    """KITTI 000008's points (the genuine samples), else a LiDAR-like synthetic ring pattern."""
    from cowin.data.pointfile import read_bin_points

    if SCAN.is_file():
        return read_bin_points(SCAN), str(SCAN.name)
    return ring_scan(), "synthetic ring pattern"


def ring_scan(count: int = 120_000) -> Any:
    """A LiDAR-like synthetic scan: 64 beams, ground rings below the horizon, returns above."""
    import math

    import numpy as np

    rng = np.random.default_rng(0)
    beams, columns = 64, math.ceil(count / 64)
    elevation = np.deg2rad(np.linspace(-24.8, 2.0, beams))[:, None]
    azimuth = np.linspace(-np.pi, np.pi, columns, endpoint=False)[None, :]
    ground = 1.73 / np.maximum(np.tan(-elevation), 1e-3)  # range where a beam meets the ground
    rng_m = np.where(elevation < -0.02, np.minimum(ground, 80.0), rng.uniform(5, 70, (beams, 1)))
    rng_m = rng_m * (1.0 + 0.01 * rng.standard_normal((beams, columns)))
    x = rng_m * np.cos(elevation) * np.cos(azimuth)
    y = rng_m * np.cos(elevation) * np.sin(azimuth)
    z = rng_m * np.sin(elevation)
    points = np.stack([x, y, z, rng.uniform(0, 1, x.shape)], -1).reshape(-1, 4)[:count]
    return points.astype(np.float32)


def shown(path: str | Path) -> str:
    """``path`` as a benchmark's JSON writes it: relative to the repository where it lies inside."""
    return relative_inside(path, REPO)


def write_json(args: argparse.Namespace, record: dict[str, Any], *, torch: bool = True) -> None:
    """With ``--json PATH``: the record, with the machine and the command line, to ``PATH``."""
    if args.json is None:
        return
    from cowin.machine import cpu_bf16_flags, cpu_model

    if torch:
        from cowin.machine import describe

        machine: dict[str, Any] = describe()
    else:
        machine = {"cpu": cpu_model(), "cpu_bf16": list(cpu_bf16_flags())}
    full = {
        "command": " ".join(["python", "-m", _module_name(), *sys.argv[1:]]),
        "machine": machine,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(full | record, indent=2) + "\n")
    print(f"wrote {args.json}")


def _module_name() -> str:
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    return spec.name if spec is not None else Path(sys.argv[0]).stem
