# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Hungarian matching of predictions to ground-truth instances (§3.4, the matching cost L_match).

Per sample and decoder layer: ``cost = cost_class * (-p(label)) + cost_bce * BCE + cost_dice *
Dice`` between every query and every target, the two mask terms on ``match_points`` uniform points
shared by all queries and targets (Mask2Former), points in ignored cells left out. The assignment
is scipy's ``linear_sum_assignment``; with more targets than queries only Q of them are matched.
Pure and gradient-free: it returns indices only.
"""

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from jaxtyping import Float, Int
from scipy.optimize import linear_sum_assignment
from torch import Tensor

from cowin.losses.point_sample import cell_centres, point_sample, random_points
from cowin.structures import Predictions, Targets

Match = tuple[Int[Tensor, " _pairs"], Int[Tensor, " _pairs"]]  # (pred_index, target_index)


def class_cost(
    class_logits: Float[Tensor, "Q K1"], labels: Int[Tensor, " M"]
) -> Float[Tensor, "Q M"]:
    """Minus the predicted probability of each target's class (DETR; the 1 - p constant dropped)."""
    return -class_logits.softmax(dim=-1)[:, labels]


def bce_cost(
    logits: Float[Tensor, "Q N"], targets: Float[Tensor, "M N"], weight: Float[Tensor, " N"]
) -> Float[Tensor, "Q M"]:
    """Mean BCE over the weighted points of every (query, target) pair, as two matrix products."""
    weight = weight / weight.sum().clamp(min=1.0)
    positive = F.softplus(-logits) * weight  # BCE against target 1
    negative = F.softplus(logits) * weight  # BCE against target 0
    return positive @ targets.T + negative @ (1.0 - targets).T


def dice_cost(
    logits: Float[Tensor, "Q N"], targets: Float[Tensor, "M N"], weight: Float[Tensor, " N"]
) -> Float[Tensor, "Q M"]:
    """``1 - (2 |p t| + 1) / (|p| + |t| + 1)`` over the weighted points of every pair."""
    probs = logits.sigmoid() * weight
    targets = targets * weight
    numerator = 2.0 * probs @ targets.T
    denominator = probs.sum(dim=-1)[:, None] + targets.sum(dim=-1)[None, :]
    return 1.0 - (numerator + 1.0) / (denominator + 1.0)


def hungarian(cost: Float[Tensor, "Q M"]) -> Match:
    """Minimum-cost assignment of ``min(Q, M)`` pairs, ordered by query (the one CPU/scipy call)."""
    if not torch.isfinite(cost).all():
        raise ValueError("matching cost is not finite: the predictions hold NaN or inf")
    rows, cols = linear_sum_assignment(cost.detach().cpu().numpy())
    return (
        torch.as_tensor(rows, dtype=torch.int64, device=cost.device),
        torch.as_tensor(cols, dtype=torch.int64, device=cost.device),
    )


def mask_points(
    shape: tuple[int, int],
    count: int,
    *,
    all_cells: bool,
    device: torch.device,
    generator: torch.Generator | None,
) -> Float[Tensor, "N 2"]:
    """``count`` uniform points, or every cell centre (exact sampling) when ``all_cells``."""
    if all_cells:
        return cell_centres(*shape, device=device)
    return random_points((count,), device=device, generator=generator)


def ignore_weight(
    ignore: Float[Tensor, "B 1 Y X"], points: Float[Tensor, "B N 2"]
) -> Float[Tensor, "B N"]:
    """1 at points in labelled cells, 0 in ignored ones (the ignore mask sampled nearest)."""
    return 1.0 - point_sample(ignore, points, mode="nearest")[:, 0]


@dataclass(frozen=True, kw_only=True)
class HungarianMatcher:
    """Matches each layer's queries to the targets of each sample (§3.4)."""

    cost_class: float
    cost_bce: float
    cost_dice: float
    match_points: int
    all_cells: bool = False  # every cell centre instead of `match_points` random points

    @torch.no_grad()
    def __call__(
        self,
        preds: Predictions,
        targets: list[Targets],
        *,
        generator: torch.Generator | None = None,
    ) -> list[Match]:
        """``(pred_index, target_index)`` per sample for one layer (``preds.aux`` is not read)."""
        samples = zip(
            preds.class_logits, preds.mask_embedding, preds.pixel_embedding, targets, strict=True
        )
        with torch.autocast(preds.pixel_embedding.device.type, enabled=False):  # costs in fp32
            return [
                self.match_sample(logits, embedding, pixel, target, generator=generator)
                for logits, embedding, pixel, target in samples
            ]

    def match_sample(
        self,
        class_logits: Float[Tensor, "Q K1"],
        mask_embedding: Float[Tensor, "Q E"],
        pixel_embedding: Float[Tensor, "E Y X"],
        target: Targets,
        *,
        generator: torch.Generator | None = None,
    ) -> Match:
        """The assignment for one sample; empty index tensors when it has no target."""
        if target.num_instances == 0:
            empty = torch.zeros(0, dtype=torch.int64, device=class_logits.device)
            return empty, empty.clone()
        Y, X = pixel_embedding.shape[1:]
        points = mask_points(
            (Y, X),
            self.match_points,
            all_cells=self.all_cells,
            device=pixel_embedding.device,
            generator=generator,
        )[None]  # (1, N, 2): one set of points for every query and target
        # Sample the embedding, then one (Q, E) @ (E, N) product: (E + Q) * N floats, 8 MB at the
        # KITTI config (Q = 100, E = 64, N = 12,544), never (Q, Y, X).
        features = point_sample(pixel_embedding[None].float(), points)[0]
        logits = mask_embedding.float() @ features
        masks = point_sample(target.masks[None].float(), points)[0]  # bilinear (Mask2Former)
        weight = ignore_weight(target.ignore[None, None].float(), points)[0]
        cost = (
            self.cost_class * class_cost(class_logits.float(), target.labels)
            + self.cost_bce * bce_cost(logits, masks, weight)
            + self.cost_dice * dice_cost(logits, masks, weight)
        )
        return hungarian(cost)
