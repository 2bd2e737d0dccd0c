# ruff: noqa: N803  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""The Hungarian matcher: brute-force agreement, empty and crowded samples, target order."""

import pytest
import torch
import torch.nn.functional as F

from cowin.losses.criterion import bce_loss, dice_loss
from cowin.losses.matcher import HungarianMatcher, bce_cost, dice_cost, hungarian
from cowin.structures import Targets


def matcher(**overrides) -> HungarianMatcher:
    args = {"cost_class": 2.0, "cost_bce": 5.0, "cost_dice": 5.0, "match_points": 64}
    return HungarianMatcher(**(args | overrides))


@pytest.mark.parametrize("Q", [1, 2, 3, 4])
@pytest.mark.parametrize("M", [1, 2, 3, 4])
def test_hungarian_equals_brute_force(Q: int, M: int, brute_force) -> None:
    cost = torch.rand((Q, M), generator=torch.Generator().manual_seed(10 * Q + M))
    pred_index, target_index = hungarian(cost)
    pairs, best = brute_force(cost)
    assert list(zip(pred_index.tolist(), target_index.tolist(), strict=True)) == pairs
    assert float(cost[pred_index, target_index].sum()) == pytest.approx(best)


def test_hungarian_beats_greedy_on_a_hand_built_cost() -> None:
    cost = torch.tensor([[1.0, 2.0], [1.0, 10.0]])  # greedy takes (0, 0) then (1, 1): 11
    pred_index, target_index = hungarian(cost)
    assert pred_index.tolist() == [0, 1] and target_index.tolist() == [1, 0]  # 3


def test_hungarian_rejects_non_finite_costs() -> None:
    with pytest.raises(ValueError, match="not finite"):
        hungarian(torch.tensor([[0.0, float("nan")]]))


def test_pairwise_costs_equal_the_per_pair_losses() -> None:
    logits, targets = torch.randn(3, 20), torch.rand(4, 20).round()
    weight = (torch.rand(20) > 0.3).float()
    for cost, loss in [(bce_cost, bce_loss), (dice_cost, dice_loss)]:
        pairwise = cost(logits, targets, weight)
        per_pair = loss(
            logits.repeat_interleave(4, 0), targets.repeat(3, 1), weight.expand(12, -1)
        ).view(3, 4)
        torch.testing.assert_close(pairwise, per_pair)


def dense_cost(class_logits, mask_logits, target: Targets) -> torch.Tensor:
    """The matching cost over every labelled cell, one (query, target) pair at a time."""
    probs = class_logits.softmax(-1)
    logits, masks = mask_logits.flatten(1), target.masks.flatten(1).float()
    labelled = ~target.ignore.flatten()
    cost = torch.empty(len(logits), len(masks))
    for i in range(len(logits)):
        for j in range(len(masks)):
            x, t = logits[i][labelled], masks[j][labelled]
            bce = F.binary_cross_entropy_with_logits(x, t)
            p = x.sigmoid()
            dice = 1 - (2 * (p * t).sum() + 1) / (p.sum() + t.sum() + 1)
            cost[i, j] = -2 * probs[i, target.labels[j]] + 5 * bce + 5 * dice
    return cost


@pytest.mark.parametrize("counts", [(2, 3), (1, 4), (6, 5)])  # Q = 4: (6, 5) has more targets
def test_matcher_on_every_cell_equals_brute_force(counts, make_scene, brute_force) -> None:
    preds, targets = make_scene(counts)
    matches = matcher(all_cells=True)(preds, targets)
    mask_logits = preds.mask_logits.detach()
    for b, (pred_index, target_index) in enumerate(matches):
        pairs, _ = brute_force(
            dense_cost(preds.class_logits[b].detach(), mask_logits[b], targets[b])
        )
        assert list(zip(pred_index.tolist(), target_index.tolist(), strict=True)) == pairs
        assert len(pairs) == min(4, counts[b])


def test_matcher_with_no_targets_returns_empty_indices(make_scene) -> None:
    preds, targets = make_scene((0, 2))
    (pred_index, target_index), second = matcher()(preds, targets)
    assert pred_index.dtype == target_index.dtype == torch.int64
    assert pred_index.numel() == target_index.numel() == 0
    assert second[0].numel() == 2


def test_more_targets_than_queries_matches_every_query_once(make_scene) -> None:
    preds, targets = make_scene((7,), Q=3)
    ((pred_index, target_index),) = matcher()(preds, targets)
    assert pred_index.tolist() == [0, 1, 2]
    assert len(set(target_index.tolist())) == 3


def test_matching_follows_a_permutation_of_the_targets(make_scene) -> None:
    preds, (target,) = make_scene((4,), Q=6)
    order = torch.tensor([2, 0, 3, 1])
    shuffled = Targets(target.labels[order], target.masks[order], target.ignore)
    torch.manual_seed(3)
    ((pred_index, target_index),) = matcher()(preds, [target])
    torch.manual_seed(3)
    ((pred_shuffled, target_shuffled),) = matcher()(preds, [shuffled])
    assert torch.equal(pred_shuffled, pred_index)
    assert torch.equal(order[target_shuffled], target_index)
