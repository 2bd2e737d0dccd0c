"""CPU latency of the backbones at the KITTI size: SPCN (linear / softmax) vs ResNet-50 (issue 4).

Input: a random BEV map ``(1, 64, 400, 400)`` (the KITTI grid, 0.2 m cells) and 16 GGIT tokens of
width 64; ``torch.set_num_threads(2)``; eval mode, no grad; fp32 and bf16 autocast. Per variant:
one warm-up forward, then the min and the median of ``--repeats`` timed forwards, the variants
taking turns in this process so the ratios compare like with like. The attention-cost table of
`attention_cost` is printed for the default config (the paper's 400x is stage 1's ratio).

    python benchmarks/bench_backbone.py [--repeats 5] [--threads 2] [--json] [--bf16 auto|on|off]

bf16 rows only where the CPU has native bf16 (``--bf16 auto``), as in every benchmark here.

Guide (issue 4): the whole Co-Win forward <= 0.75 s, so the backbone should stay near 0.25 s.
"""

import argparse
import json
import statistics
import time

import torch


def timed_rounds(forwards: dict, repeats: int, synchronise=lambda: None) -> dict[str, list[float]]:
    """Seconds of each forward in each of ``repeats`` rounds, after one warm-up call each; the
    variants take turns, so a burst of load from other processes hits all of them alike.
    ``synchronise`` runs before and after each timed call: a GPU's queue (bench_gpu)."""
    for forward in forwards.values():
        forward()  # warm-up: allocator, oneDNN primitive caches
    times: dict[str, list[float]] = {name: [] for name in forwards}
    for _ in range(repeats):
        for name, forward in forwards.items():
            synchronise()
            start = time.perf_counter()
            forward()
            synchronise()
            times[name].append(time.perf_counter() - start)
    return times


def timed_interleaved(
    forwards: dict, repeats: int, synchronise=lambda: None
) -> dict[str, dict[str, float]]:
    """Min and median seconds of each forward over `timed_rounds` (the min is the most robust
    figure on a shared CPU)."""
    times = timed_rounds(forwards, repeats, synchronise)
    return {n: {"min_s": min(t), "median_s": statistics.median(t)} for n, t in times.items()}


def autocast(forward, dtype):
    def run():
        with torch.autocast("cpu", dtype=dtype):
            return forward()

    return run


def main() -> None:
    from cowin.machine import BF16_CHOICES, benchmark_precisions, describe, describe_line

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--bf16", choices=BF16_CHOICES, default="auto",
                        help="auto: the bf16 rows only where the CPU has native bf16")  # fmt: skip
    args = parser.parse_args()

    from cowin.backbone.cost import attention_cost
    from cowin.backbone.resnet import ResNet50Backbone, ResNet50Config
    from cowin.backbone.spcn import SpcnBackbone, SpcnConfig

    torch.set_num_threads(args.threads)
    precisions, skipped = benchmark_precisions(args.bf16)
    torch.manual_seed(0)
    bev, ggit = torch.randn(1, 64, 400, 400), torch.randn(1, 16, 64)
    models = {
        "spcn_linear": SpcnBackbone(SpcnConfig(), 64, 64),
        "spcn_softmax": SpcnBackbone(SpcnConfig(attention="softmax"), 64, 64),
        "spcn_linear_no_ggit": SpcnBackbone(SpcnConfig(use_ggit=False), 64, None),
        "spcn_linear_mlp2": SpcnBackbone(SpcnConfig(mlp_ratio=2.0), 64, 64),
        "resnet50": ResNet50Backbone(ResNet50Config(), 64),
    }
    forwards = {}
    for name, model in models.items():
        model.eval()
        forwards[f"{name}/fp32"] = lambda m=model: m(bev, ggit)
        if "bf16" in precisions:
            forwards[f"{name}/bf16"] = autocast(forwards[f"{name}/fp32"], torch.bfloat16)
    with torch.no_grad():
        results = timed_interleaved(forwards, args.repeats)
    params = {name: sum(p.numel() for p in m.parameters()) for name, m in models.items()}
    cost = attention_cost(SpcnConfig(), (400, 400))
    if args.json:
        record = {"machine": describe(), "latency": results, "params": params, "attention": cost}
        print(json.dumps(record, indent=1))
        return
    print(describe_line())
    if skipped:
        print(skipped)
    for key, value in results.items():
        print(f"{key:28s} min {value['min_s']:.3f} s  median {value['median_s']:.3f} s")
    spcn, resnet = results["spcn_linear/fp32"], results["resnet50/fp32"]
    print(f"resnet50 / spcn_linear (fp32, median): {resnet['median_s'] / spcn['median_s']:.2f}x")
    print("params:", params)
    for index, stage in enumerate(cost["stages"], 1):
        kept = {k: v for k, v in stage.items() if k.startswith(("ratio", "windows", "window"))}
        print(f"stage {index} attention:", kept)


if __name__ == "__main__":
    main()
