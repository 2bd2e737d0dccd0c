# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""The loss's importance sampling of mask points (§3.4, Mask2Former's PointRend sampling): the
selection of the most uncertain candidates as landed (an unsorted ``topk``) against the former
sorted ``topk`` (as of 11fe2be, defined here), in one run, taking turns.

Sizes of one training sample at the shipped model's config (``configs/kitti_cpu.yaml``: 176 x 200
BEV, ``loss.num_points`` 12,544, oversample 3, importance 0.75): ``--pairs`` matched pairs, each
scoring 37,632 uniform candidates on its own logit map (E = 32). Per variant the whole
`importance_points` call (candidates, their uncertainty, the selection, fresh points) and the
selection alone; the selected sets must be equal. With ``--steps N``, also N whole training steps
at that config, batch 2 (bench_train's `build`: forward, loss, backward, AdamW), the criterion
using either selection, taking turns. The machine line comes first.

    python benchmarks/bench_importance.py [--pairs 20] [--repeats 20] [--threads 2] [--steps 0]
"""

import argparse
from collections.abc import Callable

import torch

# benchmarks/ is sys.path[0] when this file runs as a script
from bench_backbone import timed_interleaved

from cowin.losses import point_sample as ps
from cowin.machine import describe_line


def sorted_importance_points(
    uncertainty: Callable, pairs: int, num_points: int, *, oversample: float, importance: float,
    device: torch.device, generator: torch.Generator | None,
) -> torch.Tensor:  # fmt: skip
    """`importance_points` as of 11fe2be: the same, with a sorted topk."""
    num_uncertain = int(importance * num_points)
    candidates = ps.random_points(
        (pairs, int(oversample * num_points)), device=device, generator=generator
    )
    top = uncertainty(candidates).topk(num_uncertain, dim=1).indices
    chosen = torch.gather(candidates, 1, top[..., None].expand(-1, -1, 2))
    fresh = ps.random_points(
        (pairs, num_points - num_uncertain), device=device, generator=generator
    )
    return torch.cat([chosen, fresh], dim=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--num-points", type=int, default=12_544)
    parser.add_argument("--grid", type=int, nargs=2, default=(200, 176), metavar=("Y", "X"))
    parser.add_argument("--steps", type=int, default=0, help="training steps per variant")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(describe_line())
    torch.manual_seed(0)
    cpu = torch.device("cpu")
    Y, X = args.grid
    embedding, pixel = torch.randn(args.pairs, 32), torch.randn(32, Y, X)

    def uncertainty(candidates: torch.Tensor) -> torch.Tensor:  # as SetCriterion's
        return -ps.sample_mask_logits(embedding, pixel, candidates).abs()

    sizes = {"oversample": 3.0, "importance": 0.75, "device": cpu}
    S, K = int(3.0 * args.num_points), int(0.75 * args.num_points)
    scores = uncertainty(ps.random_points((args.pairs, S), device=cpu, generator=None))

    def points(function: Callable, seed: int = 0) -> torch.Tensor:
        generator = torch.Generator().manual_seed(seed)
        return function(uncertainty, args.pairs, args.num_points, generator=generator, **sizes)

    calls = {
        "select/sorted": lambda: scores.topk(K, dim=1),
        "select/unsorted": lambda: scores.topk(K, dim=1, sorted=False),
        "points/sorted": lambda: points(sorted_importance_points),
        "points/unsorted": lambda: points(ps.importance_points),
    }
    with torch.no_grad():
        landed, former = points(ps.importance_points), points(sorted_importance_points)
        same = all(
            set(map(tuple, landed[i, :K].tolist())) == set(map(tuple, former[i, :K].tolist()))
            for i in range(args.pairs)
        ) and torch.equal(landed[:, K:], former[:, K:])
        times = timed_interleaved(calls, args.repeats)
    print(f"{args.pairs} pairs, {S:,} candidates each, {K:,} kept; grid {Y} x {X}; "
          f"best (median) of {args.repeats} rounds, ms")  # fmt: skip
    for part in ("select", "points"):
        old, new = times[f"{part}/sorted"], times[f"{part}/unsorted"]
        print(f"{part:<8} sorted {old['min_s'] * 1e3:7.2f} ({old['median_s'] * 1e3:7.2f})  "
              f"unsorted {new['min_s'] * 1e3:7.2f} ({new['median_s'] * 1e3:7.2f})  "
              f"{old['min_s'] / new['min_s']:.2f}x")  # fmt: skip
    print(f"the same points chosen: {same}")
    if not same:
        raise SystemExit("the unsorted selection chose other points than the sorted one")
    if args.steps:
        steps = timed_interleaved(training_steps(), args.steps)
        old, new = steps["sorted"], steps["unsorted"]
        print(f"training step, kitti_cpu, batch 2: sorted {old['min_s']:.3f} s "
              f"({old['median_s']:.3f}), unsorted {new['min_s']:.3f} s ({new['median_s']:.3f}), "
              f"{old['min_s'] / new['min_s']:.2f}x")  # fmt: skip


def training_steps() -> dict[str, Callable[[], None]]:
    """A whole training step whose criterion selects with either topk (`criterion`'s import of
    `importance_points` swapped for the step)."""
    from bench_train import build

    from cowin.losses import criterion as criterion_module

    model, criterion, optimizer, data = build("kitti_cpu", 2)

    def step(selection: Callable) -> None:
        landed = criterion_module.importance_points
        criterion_module.importance_points = selection
        try:
            terms = criterion(model(data.points), data.targets)
            sum(terms.values()).backward()
            optimizer.step()
            optimizer.zero_grad(set_to_none=True)
        finally:
            criterion_module.importance_points = landed

    return {
        "sorted": lambda: step(sorted_importance_points),
        "unsorted": lambda: step(ps.importance_points),
    }


if __name__ == "__main__":
    main()
