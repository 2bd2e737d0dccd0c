"""Hungarian matching and the set-prediction loss of Co-Win (§3.4): `SetCriterion`, `LossConfig`."""

from cowin.losses.criterion import LossConfig, SetCriterion
from cowin.losses.matcher import HungarianMatcher

__all__ = ["HungarianMatcher", "LossConfig", "SetCriterion"]
