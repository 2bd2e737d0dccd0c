"""The whole experiment's config: the model and everything training and evaluation need.

A YAML file under ``configs/`` overrides the typed defaults section by section::

    model:       the network (`cowin.model.ModelConfig`), with its BEV grid under ``model.grid``
    data:        which dataset, splits, loading (`cowin.data.config.DataConfig`)
    targets:     Frame -> Targets (`cowin.data.config.TargetConfig`)
    augment:     training augmentation (`cowin.data.config.AugmentConfig`)
    loss:        matching and loss weights (`cowin.losses.criterion.LossConfig`)
    train:       optimiser, schedule, precision, cadence (`TrainConfig`, here: the root config
                 sits below training, which reads it)
    postprocess: threshold + mask-IoU NMS (`cowin.postprocess.detections.PostprocessConfig`)
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from cowin.config import load
from cowin.data.config import AugmentConfig, DataConfig, TargetConfig
from cowin.errors import ConfigError
from cowin.losses.criterion import LossConfig
from cowin.model import ModelConfig
from cowin.postprocess import PostprocessConfig

# What validation reports and ``train.best_metric`` may name (higher is better): the mask metrics
# on every layout, KITTI's official AP on KITTI-layout data, Waymo's on Waymo v2 folders.
MASK_METRICS = ("mask_ap", "mask_ap50", "mask_ap70", "miou", "iou_vehicle")
KITTI_METRICS = tuple(
    f"kitti_{m}_ap70_{level}" for m in ("bev", "3d") for level in ("easy", "moderate", "hard")
)
WAYMO_METRICS = tuple(
    f"waymo_{m}_{kind}_l{level}"
    for m in ("bev", "3d")
    for kind in ("map", "maph")
    for level in (1, 2)
)
BEST_METRICS = MASK_METRICS + KITTI_METRICS + WAYMO_METRICS
BestMetric = Literal[BEST_METRICS]  # type: ignore[valid-type]  # checked at load, names listed


@dataclass(frozen=True, kw_only=True)
class TrainConfig:
    """AdamW with warmup then cosine (MaskBEV: lr 1e-4, weight decay 1e-4)."""

    steps: int = 20_000  # optimiser steps (the schedule's length)
    batch_size: int = 2  # samples per step on each process
    # gradient accumulation: micro-batches per optimiser step; the study's batch_4 row (2 at
    # kitti_cpu): +8.3 mask AP50 on seed 0 for twice the samples of the recipe (docs/results.md)
    accumulate: int = 1
    lr: float = 1.0e-4
    weight_decay: float = 1.0e-4
    # encoder + backbone lr = lr * this. Mask2Former's 0.1 is for ImageNet-pretrained backbones;
    # ours train from scratch (§4 names no pretraining), so 1.0 by default
    backbone_lr_mult: float = 1.0
    # linear warmup (Mask2Former-style); the convergence study's warmup_50 row: -1.5 mask AP50
    # on seed 0 at kitti_cpu (docs/results.md), so 200 stays
    warmup_steps: int = 200
    min_lr_ratio: float = 0.01  # the cosine decays to lr * min_lr_ratio
    clip_grad_norm: float = 0.1  # 0 turns clipping off (Mask2Former: 0.01 full model)
    # autocast on CPU and GPU: fp32 (the published figures), bf16, or auto (bf16 where native);
    # cowin.runtime says why fp32 is the default
    precision: Literal["fp32", "bf16", "auto"] = "fp32"
    seed: int = 0
    threads: int = 0  # torch threads per process (0: the cores available / processes)
    log_every: int = 10
    val_every: int = 500  # validation (metrics + a BEV picture in TensorBoard); 0: at the end only
    checkpoint_every: int = 500
    validate_first: bool = False  # also validate the untrained weights before step 1 (a baseline)
    best_metric: BestMetric = "mask_ap50"  # a metric validation reports (`BEST_METRICS`)

    def __post_init__(self) -> None:
        for name in ("steps", "batch_size", "accumulate"):
            if getattr(self, name) < 1:
                raise ConfigError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("warmup_steps", "threads", "log_every", "val_every", "checkpoint_every"):
            if getattr(self, name) < 0:
                raise ConfigError(f"train.{name} must be >= 0, got {getattr(self, name)}")
        if not self.lr > 0 or self.weight_decay < 0 or self.backbone_lr_mult < 0:
            raise ConfigError("train.lr must be > 0, weight_decay and backbone_lr_mult >= 0")
        if not 0.0 <= self.min_lr_ratio <= 1.0:
            raise ConfigError(f"train.min_lr_ratio must lie in [0, 1], got {self.min_lr_ratio}")
        if self.clip_grad_norm < 0:
            raise ConfigError(f"train.clip_grad_norm must be >= 0, got {self.clip_grad_norm}")


@dataclass(frozen=True, kw_only=True)
class ExperimentConfig:
    """Every section of a run; ``model.num_classes`` must equal the number of target classes."""

    model: ModelConfig = field(default_factory=ModelConfig)
    data: DataConfig = field(default_factory=DataConfig)
    targets: TargetConfig = field(default_factory=TargetConfig)
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    postprocess: PostprocessConfig = field(default_factory=PostprocessConfig)

    def __post_init__(self) -> None:
        if self.model.num_classes != len(self.targets.classes):
            raise ConfigError(
                f"model.num_classes is {self.model.num_classes} but targets.classes names "
                f"{len(self.targets.classes)}: they must agree"
            )
        self._check_best_metric()
        if self.model.decoder.query_selection and not self.loss.deep_supervision:
            raise ConfigError(
                "model.decoder.query_selection needs loss.deep_supervision: the selected "
                "tokens' loss is what teaches the pixel decoder to propose (Mask DINO)"
            )

    def _check_best_metric(self) -> None:
        """A metric this data never reports would mean ``best.pt`` is never written."""
        metric, fmt = self.train.best_metric, self.data.format
        needs = "kitti" if metric in KITTI_METRICS else "waymo" if metric in WAYMO_METRICS else None
        if needs is not None and fmt not in (needs, "auto"):
            raise ConfigError(
                f"train.best_metric {metric!r} is reported on {needs} data only, not with "
                f"data.format {fmt!r}: choose one of {', '.join(MASK_METRICS)}"
            )


def load_experiment(path: str | Path | None, overrides: list[str] = ()) -> ExperimentConfig:  # type: ignore[assignment]
    """Defaults, then the YAML file, then ``--set`` overrides."""
    return load(ExperimentConfig, path, list(overrides))
