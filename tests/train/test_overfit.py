"""``slow``: the tiny config learns two synthetic frames (issue 8's overfit check).

Two streamed synthetic scans (5 vehicles in a 12.8 m x 12.8 m window at 0.4 m cells: a crowded
street, training seed 2, since the world's usual density leaves so small a window nearly empty),
no augmentation, 500 AdamW steps of batch 2 (about 2.5 minutes on 2 CPU cores); then the real
post-processing and the COCO mask AP of `cowin evaluate checkpoint` on those same frames.
"""

from pathlib import Path

import pytest

from cowin.inference.evaluate import evaluate_on_split
from cowin.train.trainer import fit

pytestmark = pytest.mark.slow


def test_tiny_model_overfits_two_frames(tmp_path: Path, small_config) -> None:
    cfg = small_config(
        "data.synthetic.train_scenes=2",
        "data.synthetic.seed=2",
        "data.synthetic.world.vehicles_mean=25.0",
        "augment.enabled=false",
        "train.steps=500",
        "train.batch_size=2",
        "train.lr=2.0e-3",
        "train.warmup_steps=20",
        "train.min_lr_ratio=0.1",
        "train.clip_grad_norm=1.0",
        "train.log_every=50",
        "train.threads=2",
        "loss.num_points=12544",  # more than the 1,024 cells: the loss's sampled points repeat
        "loss.match_points=12544",
    )
    result = fit(cfg, tmp_path, progress=False)
    assert result.state.step == 500 and result.state.skipped_steps == 0
    import torch

    from cowin.model import build_model

    model = build_model(cfg.model)
    model.load_state_dict(torch.load(tmp_path / "last.pt", weights_only=True)["model"])
    report = evaluate_on_split(model, cfg, "train", torch.device("cpu"), "fp32")
    assert report["frames"] == 2 and report["metrics"]["num_gt"] >= 5
    assert report["metrics"]["mask_ap50"] >= 95.0
