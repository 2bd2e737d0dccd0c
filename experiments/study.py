"""The convergence study at a fixed budget: which recipe learns most in 1,800 CPU steps.

Every row is ``configs/kitti_cpu.yaml`` (the CPU-budget Co-Win) trained 1,800 steps on the streamed
synthetic world and validated on the same 50 held-out scenes, changing one thing; each row runs
with the seeds asked (two for any row that is to be kept). A run's folder is ``RUNS/ROW_sSEED``;
a finished run is not run again, so the study resumes where it stopped. The JSON (``--json``,
default ``docs/results/study.json``) holds per row and seed the final validation metrics, the
periodic validations, the wall time, the machine and the command.

    python -m experiments.study --rows all --seeds 0,1 [--runs runs/study] [--threads 2]
    python -m experiments.study --list
    python -m experiments.study --rows all --seeds 0,1 --collect   # the JSON of the finished runs

``--collect`` writes each run's command from its own options: give it the ``--threads`` (and
``--steps``, ``--set``) the runs were started with.

Two studies may run side by side on the two cores (``--threads 1``, each its own ``--json``);
``--collect`` then writes one JSON from every finished run folder, training nothing.
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

from cowin.files import relative_inside

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "configs" / "kitti_cpu.yaml"

# Each row: what it changes against the paper's recipe (the first row), and where it comes from.
ROWS: dict[str, tuple[list[str], str]] = {
    "recipe": ([], "configs/kitti_cpu.yaml as it is: lr 3e-4, warmup 200, batch 2"),
    "lr_1e-3": (["train.lr=1.0e-3"], "a higher learning rate"),
    "lr_2e-3": (["train.lr=2.0e-3"], "a higher learning rate still"),
    "lr_1e-4": (["train.lr=1.0e-4"], "MaskBEV's learning rate"),
    "warmup_50": (["train.warmup_steps=50"], "a shorter warmup"),
    "batch_4": (["train.accumulate=2"], "batch 4 by accumulating 2 micro-batches of 2"),
    "points_4096": (["loss.num_points=4096", "loss.match_points=4096"], "fewer loss points"),
    "points_3136": (
        ["loss.num_points=3136", "loss.match_points=3136"],
        "a quarter of the loss points (MaskBEV's 12,544 / 4)",
    ),
    "cheap_loss": (
        ["loss.num_points=3136", "loss.match_points=3136", "loss.oversample=1.0"],
        "a quarter of the points, no oversampled candidates (uniform points)",
    ),
    "mask_weight_2": (
        ["loss.bce_weight=2.0", "loss.dice_weight=2.0", "loss.cost_bce=2.0", "loss.cost_dice=2.0"],
        "lighter mask terms against the class term",
    ),
    "last_layer_only": (["loss.deep_supervision=false"], "no deep supervision"),
    "query_selection": (
        ["model.decoder.query_selection=true"],
        "initial queries and reference masks from the top-scored memory tokens (Mask DINO)",
    ),
    "denoising": (
        ["model.decoder.denoising=true"],
        "noised ground-truth footprints as extra queries in training (DN-DETR, Mask DINO)",
    ),
}


def run_dir(runs: Path, row: str, seed: int) -> Path:
    return runs / f"{row}_s{seed}"


def shown(path: Path) -> str:
    """``path`` as the study's JSON writes it: relative to the repository where it lies inside."""
    return relative_inside(path, REPO)


def train_command(args: argparse.Namespace, row: str, seed: int) -> list[str]:
    overrides = [
        *ROWS[row][0],
        f"train.seed={seed}",
        f"train.steps={args.steps}",
        f"train.threads={args.threads}",
        f"data.synthetic.val_scenes={args.val_scenes}",
        "data.val_frames=0",
        *args.set,
    ]
    sets = [item for o in overrides for item in ("--set", o)]
    return [
        sys.executable, "-m", "cowin", "train", "--config", shown(args.config),
        "--data", "synthetic", "--out", shown(run_dir(args.runs, row, seed)), "--no-progress",
        *sets,
    ]  # fmt: skip


def finished(folder: Path, steps: int) -> dict | None:
    """The run's summary when it ran its whole schedule, else None."""
    path = folder / "summary.json"
    if not path.is_file():
        return None
    summary = json.loads(path.read_text())
    return summary if summary["step"] >= steps and not summary["stopped_by_budget"] else None


def run_row(args: argparse.Namespace, row: str, seed: int) -> dict | None:
    """Train the row (unless its run finished) and return its result; with ``--collect``, the
    result of a finished run only (None otherwise)."""
    folder = run_dir(args.runs, row, seed)
    command = train_command(args, row, seed)
    if args.collect and finished(folder, args.steps) is None:
        return None
    if finished(folder, args.steps) is None:
        if (folder / "last.pt").is_file():  # an interrupted run continues where it stopped
            command = [*command[:4], "--out", shown(folder), "--resume", "--no-progress"]
        print("+", " ".join(command[1:]), flush=True)
        subprocess.run(command, cwd=REPO, check=True)
    summary = finished(folder, args.steps)
    assert summary is not None, folder
    validation = [
        json.loads(line)
        for line in (folder / "metrics.jsonl").read_text().splitlines()
        if '"kind": "val"' in line
    ]
    return {
        "row": row,
        "seed": seed,
        "changes": ROWS[row][0],
        "why": ROWS[row][1],
        "metrics": summary["final_metrics"],
        "validation": validation,
        "seconds": summary["seconds"],
        "machine": summary["machine"],
        "command": " ".join(["python", *command[1:]]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", default="all", help=f"a comma list of {', '.join(ROWS)}")
    parser.add_argument("--seeds", default="0", help="a comma list of training seeds")
    parser.add_argument("--runs", type=Path, default=REPO / "runs" / "study")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--config", type=Path, default=CONFIG, help="every row's base config")
    parser.add_argument("--steps", type=int, default=1800, help="every row's schedule")
    parser.add_argument("--val-scenes", type=int, default=50, help="the same val scenes for all")
    parser.add_argument("--set", action="append", default=[], help="an override for every row")
    parser.add_argument("--json", type=Path, default=REPO / "docs" / "results" / "study.json")
    parser.add_argument("--list", action="store_true", help="print the rows and stop")
    parser.add_argument("--collect", action="store_true", help="train nothing: finished runs")
    args = parser.parse_args()
    if args.list:
        for name, (changes, why) in ROWS.items():
            print(f"{name:18s} {' '.join(changes) or '(none)'}  # {why}")
        return
    rows = list(ROWS) if args.rows == "all" else args.rows.split(",")
    unknown = [row for row in rows if row not in ROWS]
    if unknown:
        sys.exit(f"unknown row(s) {', '.join(unknown)}: expected {', '.join(ROWS)}")
    seeds = [int(s) for s in args.seeds.split(",")]
    done = json.loads(args.json.read_text())["runs"] if args.json.is_file() else []
    for row in rows:
        for seed in seeds:
            result = run_row(args, row, seed)
            if result is None:
                continue
            done = [r for r in done if (r["row"], r["seed"]) != (row, seed)] + [result]
            record = {"steps": args.steps, "config": shown(args.config), "runs": done}
            args.json.write_text(json.dumps(record, indent=2) + "\n")
            ap50 = result["metrics"].get("mask_ap50", float("nan"))
            print(f"{row} seed {seed}: mask AP50 {ap50:.2f} in {result['seconds'] / 60:.0f} min")


if __name__ == "__main__":
    main()
