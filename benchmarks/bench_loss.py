# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""The point-sampled set loss at the KITTI size (issue 8): two ways to sample mask logits, and the
whole criterion, forward and backward, in one run.

Mask logits of P matched pairs at their own N points each (E = 64, 400 x 400, P = 40, N = 12,544):
(a) sample the E-wide pixel embedding at every pair's points, then the dot product (a gather per
channel); (b) form each pair's logit map, then sample it (`cowin.losses.point_sample`). Then
`SetCriterion` on B = 2 samples of 20 targets each over 7 supervised layers (Q = 100). Best of
``--repeats`` after a warm-up.

    python benchmarks/bench_loss.py [--repeats 2] [--threads 2]
"""

import argparse
import time

import torch
import torch.nn.functional as F


def best(run, repeats: int) -> tuple[float, float]:
    """Best forward and backward seconds of ``run`` (which returns a tensor to sum)."""
    times = []
    for _ in range(repeats + 1):  # the first is a warm-up
        start = time.perf_counter()
        out = run()
        middle = time.perf_counter()
        out.sum().backward()
        times.append((middle - start, time.perf_counter() - middle))
    return min(t[0] for t in times[1:]), min(t[1] for t in times[1:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    from cowin.losses.criterion import LossConfig, SetCriterion
    from cowin.losses.point_sample import sample_mask_logits
    from cowin.machine import describe_line
    from cowin.structures import Predictions, Targets

    print(describe_line())
    P, N, E, Y, X = 40, 12_544, 64, 400, 400
    gen = torch.Generator().manual_seed(0)
    pixel = torch.randn(E, Y, X, generator=gen, requires_grad=True)
    embedding = torch.randn(P, E, generator=gen, requires_grad=True)
    points = torch.rand(P, N, 2, generator=gen)

    def features_first() -> torch.Tensor:
        grid = 2.0 * points.reshape(1, P * N, 1, 2) - 1.0
        features = F.grid_sample(pixel[None], grid, align_corners=False)[0, :, :, 0]
        return torch.einsum("pe,epn->pn", embedding, features.unflatten(1, (P, N)))

    a = best(features_first, args.repeats)
    b = best(lambda: sample_mask_logits(embedding, pixel, points), args.repeats)
    print(
        f"(a) embedding sampled at each pair's points: forward {a[0]:.3f} s, backward {a[1]:.3f} s"
    )
    print(
        f"(b) logit maps of the pairs, then sampled:  forward {b[0]:.3f} s, backward {b[1]:.3f} s"
    )
    print(f"(a) / (b), forward + backward: {(a[0] + a[1]) / (b[0] + b[1]):.1f}x")

    B, Q, layers, M = 2, 100, 7, 20
    pixel_b = torch.randn(B, E, Y, X, generator=gen, requires_grad=True)
    embeddings = [torch.randn(B, Q, E, generator=gen, requires_grad=True) for _ in range(layers)]
    classes = [torch.randn(B, Q, 2, generator=gen, requires_grad=True) for _ in range(layers)]
    outputs = [Predictions(c, m, pixel_b) for c, m in zip(classes, embeddings, strict=True)]
    preds = Predictions(classes[-1], embeddings[-1], pixel_b, outputs[:-1])
    targets = []
    for _ in range(B):
        masks = torch.zeros(M, Y, X, dtype=torch.bool)
        for m in range(M):  # 20 car-sized footprints of 20 x 10 cells
            masks[m, 15 * m + 10 : 15 * m + 30, 100 + 5 * m : 110 + 5 * m] = True
        labels = torch.zeros(M, dtype=torch.long)
        targets.append(Targets(labels, masks, torch.zeros(Y, X, dtype=torch.bool)))
    criterion = SetCriterion(LossConfig(), num_classes=1)
    forward, backward = best(
        lambda: torch.stack(list(criterion(preds, targets).values())), args.repeats
    )
    print(
        f"SetCriterion, B={B}, Q={Q}, {layers} layers, {M} targets a sample: "
        f"forward {forward:.3f} s, backward {backward:.3f} s"
    )


if __name__ == "__main__":
    main()
