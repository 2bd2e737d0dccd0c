"""GGIT's scan descriptors at batch 1: plain reductions against the former scatters (issue 11).

For a batch of one scan (inference), `cowin.encoder.ggit` sums and takes extremes over all rows
directly and forms the ground plane's normal equations as one matrix product; the former code
(kept below, verbatim, as the baseline) scattered every row into its sample with ``index_add_`` /
``scatter_reduce``, (N, 9) outer products included. Larger batches still scatter (batch 2 shows the
two agree in time too). Both run in one process, taking turns
(bench_backbone's `timed_interleaved`), on the in-ROI points of real-sized scans (KITTI
``000008.bin`` when the genuine samples are present, else bench_model's ring pattern), batch 1 and
a batch of 2 copies; it prints the ratio and the largest difference of the outputs. The machine
line comes first.

    python benchmarks/bench_ggit.py [--threads 1] [--repeats 20] [--config configs/kitti_cpu.yaml]
"""

import argparse
from pathlib import Path

import torch

# benchmarks/ is sys.path[0] when this file runs as a script
from bench_backbone import timed_interleaved
from bench_model import load_scan
from jaxtyping import Float, Int
from torch import Tensor

from cowin.encoder.ggit import fit_ground_plane, global_statistics, lowest_points
from cowin.geometry import Roi

REPO = Path(__file__).resolve().parents[1]


# ---------------------------------------------- the former code (before 2026-12-22), the baseline
def scatter_global_statistics(
    points: Float[Tensor, "N 4"], batch_index: Int[Tensor, " N"], batch_size: int, roi: Roi
) -> Float[Tensor, "B 21"]:
    """Moments of the in-ROI points of each sample (zeros for a sample with no point)."""
    low = points.new_tensor([roi.x_range[0], roi.y_range[0], roi.z_range[0]])
    high = points.new_tensor([roi.x_range[1], roi.y_range[1], roi.z_range[1]])
    far = torch.maximum(low.abs(), high.abs()).norm()
    quantities = torch.cat(
        [
            (points[:, :3] - low) / (high - low),
            points[:, 3:4],
            points[:, :3].norm(dim=1, keepdim=True) / far,
        ],
        dim=1,
    )  # (N, 5): x, y, z, intensity, range
    count = torch.bincount(batch_index, minlength=batch_size).float()
    n = count.clamp_min(1.0).unsqueeze(1)
    mean = quantities.new_zeros(batch_size, 5).index_add_(0, batch_index, quantities) / n
    deviation = (quantities - mean[batch_index]).square()
    std = (quantities.new_zeros(batch_size, 5).index_add_(0, batch_index, deviation) / n).sqrt()
    index = batch_index.unsqueeze(1).expand_as(quantities)
    low_q = quantities.new_zeros(batch_size, 5).scatter_reduce(
        0, index, quantities, "amin", include_self=False
    )
    high_q = quantities.new_zeros(batch_size, 5).scatter_reduce(
        0, index, quantities, "amax", include_self=False
    )
    return torch.cat([mean, std, low_q, high_q, torch.log1p(count).unsqueeze(1) / 10.0], dim=1)


def scatter_solve_plane(
    points: Tensor, weight: Tensor, batch_index: Tensor, batch_size: int
) -> tuple[Tensor, Tensor]:
    """Weighted least squares ``z = p x + q y + r`` per sample: (theta (B, 3), |residual| (M,))."""
    design = torch.cat([points[:, :2], torch.ones_like(points[:, :1])], dim=1)  # (M, 3): x, y, 1
    outer = (design.unsqueeze(2) * design.unsqueeze(1)).flatten(1) * weight.unsqueeze(1)
    normal = points.new_zeros(batch_size, 9).index_add_(0, batch_index, outer).view(-1, 3, 3)
    rhs = design * (weight * points[:, 2]).unsqueeze(1)
    rhs = points.new_zeros(batch_size, 3).index_add_(0, batch_index, rhs)
    ridge = 1e-6 * torch.eye(3, dtype=points.dtype, device=points.device)  # empty sample: theta 0
    theta = torch.linalg.solve(normal + ridge, rhs)
    return theta, (points[:, 2] - (design * theta[batch_index]).sum(1)).abs()


def scatter_fit_ground_plane(
    xyz: Float[Tensor, "N 3"], batch_index: Int[Tensor, " N"], batch_size: int, roi: Roi, *,
    cell: float, iterations: int, threshold: float,
) -> Float[Tensor, "B 5"]:  # fmt: skip
    """Per sample ``(a, b, c, d, inlier fraction)``: the ground ``a x + b y + c z + d = 0``.

    Fitted to the lowest point of every ``cell`` m block (`lowest_points`): iteration k keeps the
    candidates within ``threshold * 2^(iterations - k)`` of the previous fit (all of them in the
    first); the fraction counts candidates within ``threshold`` of the last fit. A final fit on
    every point within ``threshold`` of it removes the downward bias of taking minima.
    """
    lowest, lowest_batch = lowest_points(xyz, batch_index, batch_size, roi, cell)
    candidates = lowest.double()
    weight = torch.ones_like(candidates[:, 0])
    for k in range(iterations + 1):
        theta, residual = scatter_solve_plane(candidates, weight, lowest_batch, batch_size)
        weight = (residual < threshold * 2.0 ** (iterations - k - 1)).double()
    inliers = (residual < threshold).double()
    inliers = candidates.new_zeros(batch_size).index_add_(0, lowest_batch, inliers)
    total = torch.bincount(lowest_batch, minlength=batch_size).double()
    points = xyz.double()
    design = torch.cat([points[:, :2], torch.ones_like(points[:, :1])], dim=1)
    near = ((points[:, 2] - (design * theta[batch_index]).sum(1)).abs() < threshold).double()
    refined, _ = scatter_solve_plane(points, near, batch_index, batch_size)
    enough = torch.zeros_like(total).index_add_(0, batch_index, near) >= 3
    theta = torch.where(enough.unsqueeze(1), refined, theta)
    plane = torch.cat([-theta[:, :2], torch.ones_like(theta[:, :1]), -theta[:, 2:]], dim=1)
    plane = plane / plane[:, :3].norm(dim=1, keepdim=True)  # p x + q y + r = z -> unit normal
    fallback = plane.new_tensor([0.0, 0.0, 1.0, 0.0]).expand_as(plane)
    plane = torch.where((total < 3).unsqueeze(1), fallback, plane)
    fraction = torch.where(total >= 3, inliers / total.clamp_min(1.0), torch.zeros_like(total))
    return torch.cat([plane, fraction.unsqueeze(1)], dim=1).float()


# ------------------------------------------------------------------------------------ the run
def in_roi_batch(config: str, copies: int) -> tuple[Tensor, Tensor, Roi]:
    """``copies`` of the scan's in-ROI points, packed as a batch: (points, batch_index, roi)."""
    from cowin.experiment import load_experiment

    roi = load_experiment(config).model.grid.roi
    scan, _ = load_scan()
    points = torch.from_numpy(scan[roi.contains(scan)])
    index = torch.arange(copies).repeat_interleave(len(points))
    return points.repeat(copies, 1), index, roi


def descriptor_calls(points: Tensor, index: Tensor, copies: int, roi: Roi, ground: dict) -> dict:
    """The current and the former statistics and ground-plane fit of one packed batch."""
    xyz = points[:, :3]
    return {
        "statistics, current": lambda: global_statistics(points, index, copies, roi),
        "statistics, former": lambda: scatter_global_statistics(points, index, copies, roi),
        "ground plane, current": lambda: fit_ground_plane(
            xyz, index, copies, roi, **ground
        ),
        "ground plane, former": lambda: scatter_fit_ground_plane(
            xyz, index, copies, roi, **ground
        ),
    }


def main() -> None:
    from cowin.machine import describe_line

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--config", default=str(REPO / "configs" / "kitti_cpu.yaml"))
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(describe_line())
    ground = {"cell": 2.0, "iterations": 3, "threshold": 0.2}  # the AFN defaults
    for copies in (1, 2):
        points, index, roi = in_roi_batch(args.config, copies)
        calls = descriptor_calls(points, index, copies, roi, ground)
        with torch.no_grad():
            times = timed_interleaved(calls, args.repeats)
            results = {name: call() for name, call in calls.items()}
        print(f"batch {copies}: {len(points)} points; min (median) ms of {args.repeats} rounds")
        for name, t in times.items():
            print(f"  {name:<32}{t['min_s'] * 1000:8.2f} ({t['median_s'] * 1000:.2f})")
        for part in ("statistics", "ground plane"):
            new, old = f"{part}, current", f"{part}, former"
            ratio = times[old]["min_s"] / times[new]["min_s"]
            diff = (results[new] - results[old]).abs().max().item()
            print(f"  {part}: {ratio:.2f}x faster, outputs within {diff:.1e}")


if __name__ == "__main__":
    main()
