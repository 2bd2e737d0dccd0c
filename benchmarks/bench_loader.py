"""Training steps per hour with the batches cast in the training process or by a loader worker.

Issue 27 buys a model with the steps two CPU cores take in two hours, and the streamed synthetic
world casts every training scan on the fly: with ``data.num_workers`` 0 the training process waits
for it at every step. Each arm, ``THREADS:WORKERS[:NICE]`` (torch's threads, ``data.num_workers``,
``data.worker_nice``), trains ``--config`` (default kitti_cpu) on the streamed world with the
trainer itself (`cowin.train.trainer.fit`) for ``--steps`` steps in a child process of its own
(no validation), and the arms take turns for ``--rounds`` rounds. An arm's figure is the time of
its logged steps after the first ``log_every`` window (which holds the start: the gt-sampling
database, forking the worker, the allocator's warm-up); the best round counts. Each arm's logged
losses are compared with those of the first arm with its thread count (the same batches in the
same order, the same loss points; another thread count sums in another order): the largest
relative gap is printed. On one thread every round of every arm must log the very same losses,
and the benchmark fails when one does not; on more, torch's CPU kernels do not add in a fixed
order, so even two rounds of one arm part in the last bits, and training carries that on.

    python -m benchmarks.bench_loader [--arms 2:0 2:1 2:1:10 1:1] [--steps 60] [--rounds 2]
        [--config kitti_cpu] [--set KEY=VALUE ...] [--json PATH]
"""

import argparse
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

from benchmarks.harness import REPO, begin, options, write_json

CHILD = [sys.executable, "-m", "benchmarks.bench_loader"]  # run from REPO


def parse_arm(text: str) -> tuple[int, int, int]:
    """``THREADS:WORKERS[:NICE]`` as three integers."""
    parts = [int(p) for p in text.split(":")]
    if len(parts) not in (2, 3) or min(parts) < 0 or parts[0] < 1:
        raise ValueError(f"arm {text!r}: expected THREADS:WORKERS[:NICE], threads >= 1")
    return parts[0], parts[1], parts[2] if len(parts) == 3 else 0


def child(config: str, arm: str, steps: int, out: Path, overrides: list[str]) -> dict:
    """Train one arm; its per-window seconds after the first window, and its logged losses."""
    from cowin.experiment import load_experiment
    from cowin.train.trainer import fit

    threads, workers, nice = parse_arm(arm)
    cfg = load_experiment(
        REPO / "configs" / f"{config}.yaml",
        [
            "data.format=synthetic",
            "data.root=''",
            f"train.steps={steps + 1}",
            f"train.threads={threads}",
            f"data.num_workers={workers}",
            f"data.worker_nice={nice}",
            "train.val_every=0",
            "train.checkpoint_every=0",
            *overrides,
        ],
    )
    fit(cfg, out, progress=False, stop_after=steps)
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    train = [row for row in rows if row["kind"] == "train"]
    samples = cfg.train.log_every * cfg.train.batch_size * cfg.train.accumulate
    return {
        "window_seconds": [samples / row["samples_per_second"] for row in train[1:]],
        "window_steps": cfg.train.log_every,
        "losses": {str(row["step"]): row["loss"] for row in train},
    }


def run_child(config: str, arm: str, steps: int, overrides: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as folder:
        command = [*CHILD, "--child", arm, "--config", config, "--steps", str(steps),
                   "--out", str(Path(folder) / "run"), "--set", *overrides]  # fmt: skip
        done = subprocess.run(command, cwd=REPO, capture_output=True, text=True)
        if done.returncode != 0:
            sys.exit(f"arm {arm} failed:\n{done.stderr.strip()}")
        return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = options(__doc__, repeats=None, threads=None, bf16=False)
    parser.add_argument("--arms", nargs="+", default=["2:0", "2:1", "2:1:10", "1:1"])
    parser.add_argument("--steps", type=int, default=60, help="training steps of each arm")
    parser.add_argument("--rounds", type=int, default=2, help="the arms take turns")
    parser.add_argument("--config", default="kitti_cpu")
    parser.add_argument("--set", nargs="*", default=[], help="overrides of every arm's config")
    parser.add_argument("--child", help=argparse.SUPPRESS)  # one arm's training, in a child
    parser.add_argument("--out", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args.config, args.child, args.steps, args.out, args.set)))
        return
    try:
        for arm in args.arms:
            parse_arm(arm)
    except ValueError as err:
        sys.exit(str(err))
    begin(args)
    results: dict[str, list[dict]] = {arm: [] for arm in args.arms}
    for _ in range(args.rounds):
        for arm in args.arms:
            results[arm].append(run_child(args.config, arm, args.steps, args.set))
    record = summarise(results)
    print_table(record, args.config)
    head = {"config": args.config, "steps": args.steps, "rounds": args.rounds, "set": args.set}
    write_json(args, head | record)
    single = [arm for arm, row in record["arms"].items() if parse_arm(arm)[0] == 1]
    if any(record["arms"][arm]["max_loss_gap"] > 0 for arm in single):
        sys.exit("a one-thread arm logged other losses than the first one-thread arm")


def seconds_per_step(round_: dict) -> float:
    """One round's mean seconds per step over its windows after the first."""
    return sum(round_["window_seconds"]) / (len(round_["window_seconds"]) * round_["window_steps"])


def loss_gap(losses: dict[str, float], reference: dict[str, float]) -> float:
    """The largest relative difference of one round's logged losses from the reference's."""
    if losses.keys() != reference.keys():
        return math.inf
    return max((abs(losses[k] - v) / max(abs(v), 1e-12) for k, v in reference.items()), default=0)


def summarise(results: dict[str, list[dict]]) -> dict:
    """Per arm: the best round's seconds per step, steps per hour, the ratio to the first arm, and
    the largest relative gap of its logged losses from the first arm with the same thread count."""
    first = next(iter(results))
    references: dict[int, dict] = {}
    for arm, rounds in results.items():
        references.setdefault(parse_arm(arm)[0], rounds[0]["losses"])
    arms = {}
    for arm, rounds in results.items():
        per_round = [seconds_per_step(r) for r in rounds]
        reference = references[parse_arm(arm)[0]]
        arms[arm] = {
            "seconds_per_step": min(per_round),
            "steps_per_hour": 3600.0 / min(per_round),
            "max_loss_gap": max(loss_gap(r["losses"], reference) for r in rounds),
            "rounds_seconds_per_step": per_round,
        }
    base = arms[first]["seconds_per_step"]
    for row in arms.values():
        row["speedup"] = base / row["seconds_per_step"]
    return {"baseline": first, "arms": arms}


def print_table(record: dict, config: str) -> None:
    print(f"config {config}; arms THREADS:WORKERS[:NICE], best round")
    print(f"{'arm':>8s} {'s/step':>8s} {'steps/h':>8s} {'speedup':>8s}  loss gap")
    for arm, row in record["arms"].items():
        print(
            f"{arm:>8s} {row['seconds_per_step']:8.3f} {row['steps_per_hour']:8.0f} "
            f"{row['speedup']:7.2f}x  {row['max_loss_gap']:.1e}"
        )


if __name__ == "__main__":
    main()
