"""``torchrun`` with 2 gloo processes takes the same steps as one process with the same batch.

The tiny model has BatchNorm in the AFN denoiser, whose batch statistics differ between one batch
of 2 and two batches of 1; so the single process runs batches of 1 with ``accumulate=2`` (the same
global batch of 2, the same micro-batches as the two ranks), and every cell is a loss and matching
point (no random point sampling), so both runs compute the same sums in different orders.
"""

import os
import subprocess
import sys
from pathlib import Path

import torch

REPO = Path(__file__).resolve().parents[2]
GRID = [
    "model.grid.x_range=[0.0, 12.8]",
    "model.grid.y_range=[-6.4, 6.4]",
    "model.grid.cell_size=0.4",
]
COMMON = [
    "--config",
    str(REPO / "configs" / "tiny.yaml"),
    "--data",
    "synthetic",
    "--no-progress",
    *(arg for item in GRID for arg in ("--set", item)),
    "--set",
    "data.synthetic.train_scenes=8",
    "--set",
    "data.synthetic.val_scenes=1",
    "--set",
    "train.steps=3",
    "--set",
    "train.batch_size=1",
    "--set",
    "train.val_every=0",
    "--set",
    "train.threads=1",
    "--set",
    "loss.all_cells=true",
    "--set",
    "train.lr=1.0e-3",
    "--set",
    "train.warmup_steps=0",
]
TOLERANCE = 1e-4  # absolute, on parameters of order 0.1 after 3 AdamW steps at lr 1e-3


def run(args: list[str]) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]


def max_difference(a: dict, b: dict) -> float:
    return max(
        float((a[name] - b[name]).abs().max())
        for name in a
        if a[name].is_floating_point() and "running" not in name
    )


def test_two_gloo_processes_match_one(tmp_path: Path) -> None:
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2"]
    run([*torchrun, "-m", "cowin", "train", *COMMON, "--out", str(tmp_path / "ddp")])
    run(
        [
            sys.executable,
            "-m",
            "cowin",
            "train",
            *COMMON,
            "--out",
            str(tmp_path / "one"),
            "--set",
            "train.accumulate=2",
        ]
    )
    ddp = torch.load(tmp_path / "ddp" / "last.pt", weights_only=True)
    one = torch.load(tmp_path / "one" / "last.pt", weights_only=True)
    assert ddp["step"] == one["step"] == 3
    assert ddp["config"]["train"]["accumulate"] == 1 and one["config"]["train"]["accumulate"] == 2
    from cowin.experiment import load_experiment
    from cowin.model import build_model

    torch.manual_seed(0)
    cfg = load_experiment(REPO / "configs" / "tiny.yaml", GRID)
    initial = build_model(cfg.model).state_dict()
    assert max_difference(one["model"], initial) > 10 * TOLERANCE  # the runs did learn
    assert max_difference(one["model"], ddp["model"]) < TOLERANCE
    assert len(list((tmp_path / "ddp" / "tensorboard").iterdir())) == 1  # rank 0 alone logs
