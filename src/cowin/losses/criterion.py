# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""The set-prediction loss of Co-Win (§3.4): Hungarian matching, then CE + BCE + Dice per layer.

Every supervised decoder layer is matched on its own (`HungarianMatcher`), then scored with a
cross-entropy over K + 1 classes (unmatched queries target "no object", weighted
``no_object_weight``) and, per matched pair, a BCE and a Dice loss on ``num_points`` points chosen
by Mask2Former's importance sampling. Points in ignored cells weigh zero. The readings are in
``docs/loss.md``. With denoising queries (``model.decoder.denoising``), each one is scored against
its own instance without matching (DN-DETR): the same CE, BCE and Dice, after every layer.

All random points of a call come from one `UniformStream` over ``generator``, in the order of one
``torch.rand`` call per draw (per layer: each sample's matching points, then each sample's
candidates and fresh points), so the draws are those ``torch.rand`` would give. Each sample's
targets are cast to float maps once for every layer (`TargetMaps`). Per chunk of matched pairs the
logit maps are formed once, without gradient, and serve both the importance pass and the loss
logits (`point_sample.sample_maps`, whose backward needs no maps).

Memory at the KITTI config (B = 2, Q = 100, E = 64, Y = X = 400, N = 12,544, 7 layers), P matched
pairs per layer: matching holds (E + Q) * N floats, 8 MB, per sample; a layer keeps its point
logits, point grids, targets and weights for backward (about 10 tensors of P * N: 20 MB at
P = 40), not the logit maps (chunks of at most 64 MiB, freed after the layer); each sample's masks
in fp32 (13 MB at 20 targets) live for the whole call. Keeping the sampled (P, E, N) features for
backward would cost 0.9 GB, and so would the dense (B, Q, Y, X) logits of 7 layers before any of
the loss's intermediates.
"""

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from jaxtyping import Float
from torch import Tensor, nn

from cowin.conventions import no_object_index
from cowin.errors import ConfigError
from cowin.losses.matcher import HungarianMatcher, Match, TargetMaps
from cowin.losses.point_sample import (
    cell_centres,
    chunks,
    grid_sample_at,
    importance_points,
    logit_maps,
    sample_maps,
    to_grid,
)
from cowin.losses.uniform import UniformStream
from cowin.structures import DenoisingOutput, Predictions, Targets


@dataclass(frozen=True, kw_only=True)
class LossConfig:
    """Weights of the matching cost and of the loss (Mask2Former / MaskBEV defaults)."""

    class_weight: float = 2.0
    # the study's mask_weight_2 row (2 for the mask terms of loss and cost): +1.4 mask AP50 on
    # seed 0 at kitti_cpu, one seed and inside the seed spread, so Mask2Former's 5 stay
    bce_weight: float = 5.0
    dice_weight: float = 5.0
    no_object_weight: float = 0.1  # CE weight of the "no object" class
    cost_class: float = 2.0
    cost_bce: float = 5.0
    cost_dice: float = 5.0
    # Mask2Former's 112 x 112 points; the study's points_3136 row (a quarter in both, importance
    # sampling kept): -4.7 mask AP50 on seed 0 at kitti_cpu (docs/results.md), so 12,544 stay
    num_points: int = 12_544  # mask points per (prediction, target) pair in the loss
    match_points: int = 12_544  # points shared by all predictions and targets for matching
    # importance sampling (Mask2Former); the study's cheap_loss row (3,136 uniform points, no
    # oversampling): -7.2 mask AP50 on seed 0, 2.5 below points_3136 (docs/results.md)
    oversample: float = 3.0
    importance: float = 0.75
    # A loss on every decoder layer's prediction (Mask2Former); the convergence study's
    # last_layer_only row: -2.6 mask AP50 on seed 0 at kitti_cpu (docs/results.md)
    deep_supervision: bool = True
    # Every cell centre, once, instead of random points in both the matcher and the loss: exact
    # (bilinear sampling at a centre is the cell's value), for tests and small maps.
    all_cells: bool = False

    def __post_init__(self) -> None:
        if self.num_points < 1 or self.match_points < 1:
            raise ConfigError("loss.num_points and loss.match_points must be >= 1")
        if self.oversample < 1.0 or not 0.0 <= self.importance <= 1.0:
            raise ConfigError("loss.oversample must be >= 1 and loss.importance in [0, 1]")


def bce_loss(
    logits: Float[Tensor, "_pairs N"],
    targets: Float[Tensor, "_pairs N"],
    weight: Float[Tensor, "_pairs N"],
) -> Float[Tensor, " _pairs"]:
    """Sigmoid BCE of each pair, averaged over its weighted points."""
    bce = F.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    return (bce * weight).sum(dim=-1) / weight.sum(dim=-1).clamp(min=1.0)


def dice_loss(
    logits: Float[Tensor, "_pairs N"],
    targets: Float[Tensor, "_pairs N"],
    weight: Float[Tensor, "_pairs N"],
) -> Float[Tensor, " _pairs"]:
    """Dice of each pair over its weighted points: ``1 - (2 |p t| + 1) / (|p| + |t| + 1)``."""
    probs = logits.sigmoid() * weight
    targets = targets * weight
    numerator = 2.0 * (probs * targets).sum(dim=-1)
    return 1.0 - (numerator + 1.0) / (probs.sum(dim=-1) + targets.sum(dim=-1) + 1.0)


def to_fp32(layers: list[Predictions]) -> list[Predictions]:
    """The layers in fp32 (without ``aux``); a tensor they share is cast once.

    All layers share the pixel embedding: one copy per layer would be 82 MB each under bf16 at the
    KITTI config.
    """
    cast: dict[int, Tensor] = {}

    def fp32(tensor: Tensor) -> Tensor:
        if id(tensor) not in cast:
            cast[id(tensor)] = tensor.float()
        return cast[id(tensor)]

    return [
        Predictions(fp32(p.class_logits), fp32(p.mask_embedding), fp32(p.pixel_embedding))
        for p in layers
    ]


def connected_zero(layer: Predictions) -> Tensor:
    """A zero that is part of the graph of the mask tensors (zero, not missing, gradients)."""
    return layer.mask_embedding.flatten()[:0].sum() + layer.pixel_embedding.flatten()[:0].sum()


class SetCriterion(nn.Module):
    """Predictions x targets -> the weighted loss terms of every supervised layer (§3.4).

    Names follow Mask2Former: ``loss_ce``, ``loss_bce``, ``loss_dice`` for the last layer and
    ``loss_ce_{i}`` ... for ``preds.aux[i]``; with denoising queries also ``dn_ce_layer{n}``,
    ``dn_bce_layer{n}``, ``dn_dice_layer{n}`` after decoder layer n = 1 .. L (the last only
    without deep supervision). The total loss is the sum of the values.
    """

    def __init__(self, cfg: LossConfig, num_classes: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.num_classes = num_classes
        self.matcher = HungarianMatcher(
            cost_class=cfg.cost_class,
            cost_bce=cfg.cost_bce,
            cost_dice=cfg.cost_dice,
            match_points=cfg.match_points,
            all_cells=cfg.all_cells,
        )

    def forward(
        self,
        preds: Predictions,
        targets: list[Targets],
        *,
        num_masks: float | None = None,
        generator: torch.Generator | None = None,
    ) -> dict[str, Tensor]:
        """Every term, already weighted.

        Args:
            num_masks: the mask terms' normaliser. Under DDP the trainer passes the target count
                all-reduced over the ranks and divided by the world size (Mask2Former), so every
                rank divides by the same mean; None counts the local batch. Clamped at >= 1.
            generator: the source of the random points; None draws from the global RNG of the
                predictions' device (reproducible under ``torch.manual_seed``).
        """
        self.check(preds, targets)
        if num_masks is None:
            num_masks = float(sum(t.num_instances for t in targets))
        num_masks = max(float(num_masks), 1.0)
        layers = preds.layers if self.cfg.deep_supervision else [preds]
        suffixes = [f"_{i}" for i in range(len(layers) - 1)] + [""]
        noised = self.denoising_layers(preds.denoising)  # (layer number, prediction) pairs
        losses: dict[str, Tensor] = {}
        device = preds.pixel_embedding.device
        # The loss runs in fp32 even after a bf16 forward: sigmoid, BCE and Dice sums need it.
        # Every layer draws from one stream, in the order of the former per-call draws; the
        # denoising layers draw after all of them.
        with torch.autocast(device.type, enabled=False), UniformStream(device, generator) as rng:
            maps = [TargetMaps.of(t) for t in targets]  # the float targets, once for all layers
            cast = to_fp32([*layers, *(layer for _, layer in noised)])
            for layer, suffix in zip(cast[: len(layers)], suffixes, strict=True):
                terms = self.layer_loss(layer, maps, num_masks, rng)
                losses.update({name + suffix: value for name, value in terms.items()})
            if preds.denoising is not None:
                numbered = list(zip([n for n, _ in noised], cast[len(layers) :], strict=True))
                losses |= self.denoising_loss(numbered, preds.denoising, maps, num_masks, rng)
        return losses

    def denoising_layers(self, denoising: DenoisingOutput | None) -> list[tuple[int, Predictions]]:
        """The denoising predictions the loss scores, numbered by their decoder layer (1 .. L)."""
        if denoising is None:
            return []
        numbered = list(enumerate(denoising.layers, start=1))
        return numbered if self.cfg.deep_supervision else numbered[-1:]

    def denoising_loss(
        self,
        layers: list[tuple[int, Predictions]],
        denoising: DenoisingOutput,
        targets: list[TargetMaps],
        num_masks: float,
        rng: UniformStream,
    ) -> dict[str, Tensor]:
        """DN-DETR's reconstruction terms of the (layer number, prediction) ``layers``: each
        denoising query against its own instance.

        Summed over the pairs and divided by ``num_masks * groups`` (DINO normalises its
        denoising terms by the boxes times the groups), so a term is a mean per instance and
        group, on the scale of the matching terms.
        """
        device = denoising.layers[-1].class_logits.device
        pairs = [denoising.pairs(b, device) for b in range(len(targets))]
        norm = num_masks * denoising.groups
        losses: dict[str, Tensor] = {}
        for number, layer in layers:
            bce, dice = self.mask_losses(layer, targets, pairs, rng)
            ce = self.denoising_class_loss(layer.class_logits, targets, pairs)
            losses[f"dn_ce_layer{number}"] = self.cfg.class_weight * ce / norm
            losses[f"dn_bce_layer{number}"] = self.cfg.bce_weight * bce / norm
            losses[f"dn_dice_layer{number}"] = self.cfg.dice_weight * dice / norm
        return losses

    @staticmethod
    def denoising_class_loss(
        class_logits: Float[Tensor, "B R K1"], targets: list[TargetMaps], pairs: list[Match]
    ) -> Tensor:
        """CE of the denoising queries to their instances' true labels, summed."""
        logits = torch.cat([class_logits[b, query] for b, (query, _) in enumerate(pairs)])
        labels = torch.cat([t.labels[index] for t, (_, index) in zip(targets, pairs, strict=True)])
        return F.cross_entropy(logits, labels, reduction="sum")  # (pairs, K+1) against (pairs,)

    def check(self, preds: Predictions, targets: list[Targets]) -> None:
        """Raise on predictions and targets that do not fit each other."""
        B, _, K1 = preds.class_logits.shape
        if self.num_classes + 1 != K1 or len(targets) != B:
            raise ValueError(
                f"expected {B} targets and {self.num_classes} + 1 class logits, "
                f"got {len(targets)} targets and {K1} logits"
            )
        grid = preds.pixel_embedding.shape[2:]
        for target in targets:
            if target.masks.shape[1:] != grid or target.ignore.shape != grid:
                raise ValueError(f"target masks {tuple(target.masks.shape)} do not fit {grid}")
            if ((target.labels < 0) | (target.labels >= self.num_classes)).any():
                raise ValueError(f"target labels must lie in [0, {self.num_classes})")
        counts = tuple(t.num_instances for t in targets)
        if preds.denoising is not None and preds.denoising.counts != counts:
            raise ValueError(
                f"the denoising queries were made for {preds.denoising.counts} instances, "
                f"the targets have {counts}"
            )

    def layer_loss(
        self,
        layer: Predictions,
        targets: list[TargetMaps],
        num_masks: float,
        rng: UniformStream,
    ) -> dict[str, Tensor]:
        """The three weighted terms of one layer, matched on its own."""
        matches = self.matcher.match_layer(layer, targets, rng)
        bce, dice = self.mask_losses(layer, targets, matches, rng)
        return {
            "loss_ce": self.cfg.class_weight
            * self.class_loss(layer.class_logits, targets, matches),
            "loss_bce": self.cfg.bce_weight * bce / num_masks,
            "loss_dice": self.cfg.dice_weight * dice / num_masks,
        }

    def class_loss(
        self,
        class_logits: Float[Tensor, "B Q K1"],
        targets: list[TargetMaps],
        matches: list[Match],
    ) -> Tensor:
        """CE over K + 1 classes; unmatched queries target "no object" (weight no_object_weight)."""
        B, Q, K1 = class_logits.shape
        no_object = no_object_index(K1 - 1)
        classes = torch.full((B, Q), no_object, dtype=torch.int64, device=class_logits.device)
        for b, ((pred_index, target_index), target) in enumerate(
            zip(matches, targets, strict=True)
        ):
            classes[b, pred_index] = target.labels[target_index]
        weight = torch.ones(K1, device=class_logits.device)
        weight[no_object] = self.cfg.no_object_weight
        # (B, Q, K+1) -> (B*Q, K+1); the mean is weighted by the targets' class weights (DETR).
        return F.cross_entropy(class_logits.flatten(0, 1), classes.flatten(), weight=weight)

    def mask_losses(
        self,
        layer: Predictions,
        targets: list[TargetMaps],
        matches: list[Match],
        rng: UniformStream,
    ) -> tuple[Tensor, Tensor]:
        """BCE and Dice summed over the matched pairs of the batch (not yet normalised)."""
        bce, dice = [], []
        for b, ((pred_index, target_index), target) in enumerate(
            zip(matches, targets, strict=True)
        ):
            if len(pred_index) == 0:
                continue
            embedding = layer.mask_embedding[b, pred_index]  # (pairs, E)
            pixel = layer.pixel_embedding[b]
            Y, X = pixel.shape[1:]
            draws = [rng.grid(shape) for shape in self.pair_draws(len(pred_index))]
            for part in chunks(len(pred_index), Y, X):
                maps = logit_maps(embedding[part].detach(), pixel.detach())  # (chunk, Y, X)
                grid, weight = self.pair_points(maps, target, [d[part] for d in draws])
                logits = sample_maps(embedding[part], pixel, maps, grid)  # (chunk, N)
                # Targets sampled bilinearly from the float masks, as Mask2Former does.
                masks = grid_sample_at(target.masks[target_index[part], None], grid)[:, 0]
                bce.append(bce_loss(logits, masks, weight))
                dice.append(dice_loss(logits, masks, weight))
        if not bce:  # no target in the batch: zero mask terms, still in the graph
            return connected_zero(layer), connected_zero(layer)
        return torch.cat(bce).sum(), torch.cat(dice).sum()

    def pair_draws(self, pairs: int) -> list[tuple[int, ...]]:
        """The shapes of the pairs' random grids, in the former order: the candidates of
        importance sampling, then the fresh points; the uniform points without importance."""
        if self.cfg.all_cells:
            return []
        N, kept = self.cfg.num_points, self.num_uncertain
        if kept == 0:
            return [(pairs, N, 2)]
        return [(pairs, int(self.cfg.oversample * N), 2), (pairs, N - kept, 2)]

    @property
    def num_uncertain(self) -> int:
        return int(self.cfg.importance * self.cfg.num_points)

    @torch.no_grad()
    def pair_points(
        self, maps: Float[Tensor, "_pairs Y X"], target: TargetMaps, draws: list[Tensor]
    ) -> tuple[Float[Tensor, "_pairs N 2"], Float[Tensor, "_pairs N"]]:
        """The grid of each pair's loss points and their weights: importance-sampled from
        ``draws`` (Mask2Former's ``get_uncertain_point_coords_with_randomness``), the uniform
        draw, or every cell centre (``all_cells``)."""
        pairs, Y, X = maps.shape
        if self.cfg.all_cells:
            grid = to_grid(cell_centres(Y, X, device=maps.device)).expand(pairs, -1, -1)
            return grid, target.weight(grid)
        if len(draws) == 1:
            return draws[0], target.weight(draws[0])
        candidates, fresh = draws
        kept = self.num_uncertain
        # Mask2Former's uncertainty -|logit|: the smallest |logit| are kept.
        certainty = grid_sample_at(maps[:, None], candidates)[:, 0].abs_()  # (pairs, S)
        target.rank_ignored_last(certainty, candidates)  # they would weigh zero
        grid = importance_points(candidates, certainty, fresh, kept)
        return grid, target.weight(grid)
