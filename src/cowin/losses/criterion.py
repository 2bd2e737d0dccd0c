"""The set-prediction loss of Co-Win (§3.4): Hungarian matching, then CE + BCE + Dice per layer."""

from dataclasses import dataclass

from cowin.errors import ConfigError


@dataclass(frozen=True, kw_only=True)
class LossConfig:
    """Weights of the matching cost and of the loss (Mask2Former / MaskBEV defaults)."""

    class_weight: float = 2.0
    bce_weight: float = 5.0
    dice_weight: float = 5.0
    no_object_weight: float = 0.1  # CE weight of the "no object" class
    cost_class: float = 2.0
    cost_bce: float = 5.0
    cost_dice: float = 5.0
    num_points: int = 12_544  # mask points per (prediction, target) pair in the loss
    match_points: int = 12_544  # points shared by all predictions and targets for matching
    oversample: float = 3.0  # importance sampling (Mask2Former)
    importance: float = 0.75
    deep_supervision: bool = True  # a loss on every decoder layer's prediction

    def __post_init__(self) -> None:
        if self.num_points < 1 or self.match_points < 1:
            raise ConfigError("loss.num_points and loss.match_points must be >= 1")
        if self.oversample < 1.0 or not 0.0 <= self.importance <= 1.0:
            raise ConfigError("loss.oversample must be >= 1 and loss.importance in [0, 1]")
