"""Seconds per training step and peak memory (issue 8), with the forward time in the same run.

For each config (``configs/kitti.yaml``, ``configs/synthetic.yaml``), batch size (1, 2) and
precision (fp32; bf16 autocast only where the CPU has native bf16, or with ``--bf16 on``), one
child process builds the model, the set criterion and AdamW, takes real samples of the streamed
synthetic world (held-out scenes, 120k-point scans, targets on the config's grid) and times, in
``--repeats`` rounds after a warm-up, (a) the forward pass in training mode without autograd and
(b) a whole training step: forward, the point-sampled loss over every decoder layer, backward,
AdamW. The best round counts (the machine is shared; other load only adds time). Peak memory is
the child's ``ru_maxrss`` (Python and torch included). Threads: ``--threads`` (default 2).

    python benchmarks/bench_train.py [--configs kitti synthetic] [--batches 1 2] [--repeats 3]
        [--bf16 auto|on|off] [--json FILE]

Targets on the 2-core CPU (issue 8): a step at most 3x the forward time of the same batch; peak
RSS at most 6 GB at the kitti config, batch 2.
"""

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def build(config: str, batch: int):
    import torch

    from cowin.data.collate import collate
    from cowin.data.dataset import build_dataset
    from cowin.experiment import load_experiment
    from cowin.losses.criterion import SetCriterion
    from cowin.model import bev_grid, build_model
    from cowin.train.optim import build_optimizer

    cfg = load_experiment(REPO / "configs" / f"{config}.yaml", ["data.format=synthetic"])
    torch.manual_seed(0)
    model = build_model(cfg.model).train()
    criterion = SetCriterion(cfg.loss, cfg.model.num_classes)
    optimizer = build_optimizer(model, cfg.train)
    dataset = build_dataset(
        cfg.data,
        cfg.targets,
        cfg.augment,
        cfg.model.grid.roi,
        bev_grid(cfg.model),
        "val",
        seed=0,
    )
    batch_data = collate([dataset[i] for i in range(batch)])
    return model, criterion, optimizer, batch_data


def child(config: str, batch: int, bf16: bool, repeats: int, threads: int) -> dict:
    import torch

    torch.set_num_threads(threads)
    model, criterion, optimizer, data = build(config, batch)
    autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16)

    def forward() -> None:
        with torch.no_grad(), autocast:
            model(data.points)

    def step() -> None:
        with autocast:
            preds = model(data.points)
        terms = criterion(preds, data.targets)
        sum(terms.values()).backward()
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)

    times: dict[str, list[float]] = {"forward": [], "step": []}
    forward(), step()  # warm-up (allocator, lazy inits)
    for _ in range(repeats):
        for name, run in (("forward", forward), ("step", step)):
            start = time.perf_counter()
            run()
            times[name].append(time.perf_counter() - start)
    best = {name: min(values) for name, values in times.items()}
    return {
        "config": config,
        "batch": batch,
        "precision": "bf16" if bf16 else "fp32",
        "forward_s": best["forward"],
        "step_s": best["step"],
        "step_over_forward": best["step"] / best["forward"],
        "steps_per_hour": 3600.0 / best["step"],
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "points": int(data.points.points.shape[0]),
        "targets": sum(t.num_instances for t in data.targets),
    }


def run_child(config: str, batch: int, bf16: bool, repeats: int, threads: int) -> dict:
    args = [
        sys.executable,
        __file__,
        "--child",
        config,
        str(batch),
        str(int(bf16)),
        str(repeats),
        str(threads),
    ]
    done = subprocess.run(args, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"child {config} batch {batch} failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    from cowin.machine import BF16_CHOICES, benchmark_precisions, describe_line

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--configs", nargs="+", default=["kitti", "synthetic"])
    parser.add_argument("--batches", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--bf16", choices=BF16_CHOICES, default="auto")
    parser.add_argument("--json", type=Path, help="also write the rows to this file")
    args = parser.parse_args()

    print(describe_line())
    chosen, skipped = benchmark_precisions(args.bf16)
    precisions = [precision == "bf16" for precision in chosen]
    if skipped:
        print(skipped)
    rows = []
    header = f"{'config':<10}{'batch':>6}{'prec':>6}{'fwd s':>9}{'step s':>9}{'step/fwd':>10}"
    print(header + f"{'steps/h':>9}{'peak MB':>9}")
    for config in args.configs:
        for batch in args.batches:
            for bf16 in precisions:
                row = run_child(config, batch, bf16, args.repeats, args.threads)
                rows.append(row)
                print(
                    f"{config:<10}{batch:>6}{row['precision']:>6}{row['forward_s']:>9.3f}"
                    f"{row['step_s']:>9.3f}{row['step_over_forward']:>10.2f}"
                    f"{row['steps_per_hour']:>9.0f}{row['peak_rss_mb']:>9.0f}",
                    flush=True,
                )
    worst = max(row["step_over_forward"] for row in rows)
    print(f"worst step / forward: {worst:.2f} (target <= 3)")
    kitti2 = [r for r in rows if r["config"] == "kitti" and r["batch"] == 2]
    if kitti2:
        print(
            f"kitti batch 2 peak RSS: {max(r['peak_rss_mb'] for r in kitti2):.0f} MB "
            "(target <= 6000)"
        )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        config, batch, bf16, repeats, threads = sys.argv[2:7]
        print(json.dumps(child(config, int(batch), bool(int(bf16)), int(repeats), int(threads))))
    else:
        main()
