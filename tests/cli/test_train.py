"""``cowin train`` and ``cowin evaluate checkpoint`` through typer's CliRunner (a smoke run)."""

import json
from pathlib import Path

from typer.testing import CliRunner

from cowin.cli import app

TINY = str(Path(__file__).resolve().parents[2] / "configs" / "tiny.yaml")
FAST = [
    "--set",
    "model.grid.x_range=[0.0, 12.8]",
    "--set",
    "model.grid.y_range=[-6.4, 6.4]",
    "--set",
    "model.grid.cell_size=0.4",
    "--set",
    "data.synthetic.val_scenes=2",
    "--set",
    "train.batch_size=1",
    "--set",
    "train.threads=1",
    "--set",
    "loss.num_points=256",
    "--set",
    "loss.match_points=256",
    "--no-progress",
]


def invoke(*args: str):
    return CliRunner().invoke(app, list(args))


def test_train_then_evaluate_then_extend(tmp_path: Path) -> None:
    run = tmp_path / "run"
    result = invoke(
        "train",
        "--config",
        TINY,
        "--data",
        "synthetic",
        "--out",
        str(run),
        *FAST,
        "--set",
        "train.steps=3",
    )
    assert result.exit_code == 0, result.output
    assert "finished at step 3/3" in result.output and "val mask_ap50" in result.output
    assert (run / "last.pt").is_file() and any((run / "tensorboard").iterdir())

    scored = invoke("evaluate", "checkpoint", "--checkpoint", str(run / "last.pt"), "--json")
    assert scored.exit_code == 0, scored.output
    report = json.loads(scored.stdout)
    assert report["step"] == 3 and report["frames"] == 2 and report["split"] == "val"
    assert {"mask_ap", "mask_ap50", "mask_ap70", "miou"} <= set(report["metrics"])

    kitti = tmp_path / "kitti"  # the same checkpoint on generated KITTI-layout files
    made = invoke(
        "generate", "--format", "kitti", "--out", str(kitti), "--scenes", "2", "--seed", "3"
    )
    assert made.exit_code == 0, made.output
    scored = invoke(
        "evaluate",
        "checkpoint",
        "--checkpoint",
        str(run / "last.pt"),
        "--data",
        str(kitti),
        "--json",
    )
    assert scored.exit_code == 0, scored.output
    report = json.loads(scored.stdout)
    assert report["frames"] == 1  # ImageSets/val.txt: the second scene
    assert {"mask_ap50", "kitti_bev_ap70_moderate", "kitti_3d_ap70_moderate"} <= set(
        report["metrics"]
    )

    again = invoke("train", "--config", TINY, "--data", "synthetic", "--out", str(run), *FAST)
    assert again.exit_code == 2 and "not empty" in again.output and "--resume" in again.output

    other = invoke(
        "train",
        "--config",
        TINY,
        "--data",
        "synthetic",
        "--out",
        str(run),
        *FAST,
        "--set",
        "train.steps=3",
        "--set",
        "train.lr=0.5",
        "--resume",
    )
    assert other.exit_code == 2 and "differing keys: train.lr" in other.output

    longer = invoke(
        "train", "--out", str(run), "--resume", "--set", "train.steps=4", "--no-progress"
    )
    assert longer.exit_code == 0, longer.output
    assert "finished at step 4/4" in longer.output


def test_bad_arguments_are_one_line(tmp_path: Path) -> None:
    missing = invoke("train", "--config", TINY, "--out", str(tmp_path / "a"))
    assert missing.exit_code == 2 and "--data is required" in missing.output
    bad_key = invoke(
        "train",
        "--config",
        TINY,
        "--data",
        "synthetic",
        "--out",
        str(tmp_path / "b"),
        "--set",
        "train.stepz=3",
    )
    assert bad_key.exit_code == 2 and "train.stepz" in bad_key.output
    assert not (tmp_path / "b").exists()  # nothing written for a refused config
    no_ckpt = invoke("evaluate", "checkpoint", "--checkpoint", str(tmp_path / "none.pt"))
    assert no_ckpt.exit_code == 2 and "checkpoint not found" in no_ckpt.output
    for result in (missing, bad_key, no_ckpt):
        assert result.output.count("\n") == 1
