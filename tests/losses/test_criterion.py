# ruff: noqa: N803, N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""SetCriterion: a dense reference, degenerate inputs, invariants, gradients and normalisation."""

import itertools

import pytest
import torch
import torch.nn.functional as F

from cowin.losses import LossConfig, SetCriterion
from cowin.structures import Predictions, Targets

K = 2
EXACT = LossConfig(all_cells=True)
SMALL = LossConfig(num_points=50, match_points=40)


def dense_reference(preds: Predictions, targets: list[Targets], cfg: LossConfig) -> dict:
    """The §3.4 loss over every labelled cell, from the dense masks, matched by brute force."""
    num_masks = max(sum(t.num_instances for t in targets), 1)
    names = [f"_{i}" for i in range(len(preds.aux))] + [""]
    losses = {}
    for layer, suffix in zip(preds.layers, names, strict=True):
        classes = torch.full(layer.class_logits.shape[:2], K)
        bce_sum, dice_sum = torch.zeros(()), torch.zeros(())
        for b, target in enumerate(targets):
            labelled = ~target.ignore.flatten()
            logits = layer.mask_logits[b].flatten(1)[:, labelled]  # (Q, labelled cells)
            masks = target.masks.flatten(1)[:, labelled].float()
            probs = layer.class_logits[b].softmax(-1)

            def bce(i, j, logits=logits, masks=masks):
                return F.binary_cross_entropy_with_logits(logits[i], masks[j])

            def dice(i, j, logits=logits, masks=masks):
                p, t = logits[i].sigmoid(), masks[j]
                return 1 - (2 * (p * t).sum() + 1) / (p.sum() + t.sum() + 1)

            def cost(pairs, probs=probs, target=target):
                return sum(
                    float(
                        (-2 * probs[i, target.labels[j]] + 5 * bce(i, j) + 5 * dice(i, j)).detach()
                    )
                    for i, j in pairs
                )

            Q, M = len(logits), target.num_instances
            if M <= Q:
                options = [
                    zip(p, range(M), strict=True) for p in itertools.permutations(range(Q), M)
                ]
            else:
                options = [
                    zip(range(Q), p, strict=True) for p in itertools.permutations(range(M), Q)
                ]
            best = min((list(o) for o in options), key=cost)
            for i, j in best:
                classes[b, i] = target.labels[j]
                bce_sum = bce_sum + bce(i, j)
                dice_sum = dice_sum + dice(i, j)
        weight = torch.tensor([1.0] * K + [cfg.no_object_weight])
        ce = F.cross_entropy(layer.class_logits.flatten(0, 1), classes.flatten(), weight=weight)
        losses[f"loss_ce{suffix}"] = cfg.class_weight * ce
        losses[f"loss_bce{suffix}"] = cfg.bce_weight * bce_sum / num_masks
        losses[f"loss_dice{suffix}"] = cfg.dice_weight * dice_sum / num_masks
    return losses


def leaves(preds: Predictions) -> list[torch.Tensor]:
    return [t for p in preds.layers for t in (p.class_logits, p.mask_embedding)] + [
        preds.pixel_embedding
    ]


@pytest.mark.parametrize("counts", [(2, 3), (0, 2), (5, 1)])  # Q = 4: 5 targets exceed it
def test_point_loss_on_every_cell_equals_the_dense_reference(counts, make_scene) -> None:
    preds, targets = make_scene(counts, aux=2)
    got = SetCriterion(EXACT, K)(preds, targets)
    want = dense_reference(preds, targets, EXACT)
    assert got.keys() == want.keys()
    for name in want:
        torch.testing.assert_close(got[name], want[name], atol=1e-5, rtol=1e-5, msg=name)
    got_grads = torch.autograd.grad(sum(got.values()), leaves(preds))
    want_grads = torch.autograd.grad(sum(want.values()), leaves(preds))
    for got_grad, want_grad in zip(got_grads, want_grads, strict=True):
        torch.testing.assert_close(got_grad, want_grad, atol=1e-5, rtol=1e-4)


def perfect(target: Targets, Q: int) -> Predictions:
    """Query j predicts target j with logits +-20 (one embedding channel per mask plus a bias)."""
    M, Y, X = target.masks.shape
    pixel = torch.cat([target.masks.float(), torch.ones(1, Y, X)])  # (M + 1, Y, X)
    embedding = torch.zeros(Q, M + 1)
    embedding[:M, :M] = 40.0 * torch.eye(M)
    embedding[:M, M] = -20.0
    class_logits = torch.full((Q, K + 1), -20.0)
    class_logits[torch.arange(M), target.labels] = 20.0
    class_logits[M:, K] = 20.0
    return Predictions(class_logits[None], embedding[None], pixel[None])


def test_a_perfect_prediction_has_near_zero_loss(make_scene) -> None:
    _, (target,) = make_scene((3,), Y=8, X=9)
    terms = SetCriterion(EXACT, K)(perfect(target, Q=5), [target])
    assert max(float(v) for v in terms.values()) < 1e-5  # fp32 rounding of the Dice ratio


def test_no_targets_leave_the_class_loss_only(make_scene) -> None:
    preds, targets = make_scene((0, 0))
    terms = SetCriterion(SMALL, K)(preds, targets)
    assert terms["loss_bce"].item() == terms["loss_dice"].item() == 0.0
    no_object = torch.full((2 * 4,), K)
    ce = F.cross_entropy(preds.class_logits.flatten(0, 1), no_object)  # all one class: plain mean
    torch.testing.assert_close(terms["loss_ce"], SMALL.class_weight * ce)
    sum(terms.values()).backward()  # the zero mask terms are in the graph: zero gradients
    assert torch.count_nonzero(preds.mask_embedding.grad) == 0


def test_more_targets_than_queries(make_scene) -> None:
    preds, targets = make_scene((6, 7), Q=3)
    terms = SetCriterion(SMALL, K)(preds, targets)
    assert all(torch.isfinite(v) for v in terms.values())


def test_the_loss_ignores_the_order_of_the_targets(make_scene) -> None:
    preds, targets = make_scene((3, 4), Q=6)
    shuffled = [
        Targets(t.labels[order], t.masks[order], t.ignore)
        for t, order in zip(
            targets, [torch.tensor([2, 0, 1]), torch.tensor([3, 1, 0, 2])], strict=True
        )
    ]
    criterion = SetCriterion(SMALL, K)
    torch.manual_seed(5)
    terms = criterion(preds, targets)
    torch.manual_seed(5)
    terms_shuffled = criterion(preds, shuffled)
    for name, value in terms.items():
        torch.testing.assert_close(terms_shuffled[name], value, msg=name)


def test_ignored_cells_do_not_change_the_loss(make_scene) -> None:
    preds, targets = make_scene((2, 3), Y=6, X=7)
    ignored = torch.stack([t.ignore for t in targets])[:, None]  # (B, 1, Y, X)
    pixel = preds.pixel_embedding + 10.0 * torch.randn(preds.pixel_embedding.shape) * ignored
    aux = [Predictions(p.class_logits, p.mask_embedding, pixel) for p in preds.aux]
    changed = Predictions(preds.class_logits, preds.mask_embedding, pixel, aux=aux)
    assert not torch.allclose(changed.mask_logits, preds.mask_logits)
    criterion = SetCriterion(EXACT, K)
    terms, terms_changed = criterion(preds, targets), criterion(changed, targets)
    assert terms.keys() == terms_changed.keys()
    for name, value in terms.items():
        torch.testing.assert_close(terms_changed[name], value, atol=1e-5, rtol=1e-5, msg=name)


def test_gradients_reach_both_embeddings_and_are_finite(make_scene) -> None:
    preds, targets = make_scene((2, 3), aux=2, Y=12, X=10)
    torch.manual_seed(0)
    sum(SetCriterion(SMALL, K)(preds, targets).values()).backward()
    for tensor in leaves(preds):
        assert tensor.grad is not None and torch.isfinite(tensor.grad).all()
        assert tensor.grad.abs().sum() > 0


def test_mask_terms_are_normalised_by_num_masks(make_scene) -> None:
    preds, targets = make_scene((2, 3))
    criterion = SetCriterion(EXACT, K)
    local = criterion(preds, targets)  # None: the local count, 5
    given = {n: criterion(preds, targets, num_masks=n) for n in [5.0, 10.0, 0.25, 1.0]}
    for name, value in local.items():
        torch.testing.assert_close(given[5.0][name], value)
        scale = 1.0 if name.startswith("loss_ce") else 2.0
        torch.testing.assert_close(given[10.0][name] * scale, value)
        torch.testing.assert_close(given[0.25][name], given[1.0][name])  # clamped at 1


def test_names_follow_deep_supervision(make_scene) -> None:
    preds, targets = make_scene((2, 1), aux=2)
    deep = SetCriterion(EXACT, K)(preds, targets)
    last = SetCriterion(LossConfig(all_cells=True, deep_supervision=False), K)(preds, targets)
    terms = ["loss_ce", "loss_bce", "loss_dice"]
    assert set(deep) == {f"{t}{s}" for t in terms for s in ["", "_0", "_1"]}
    assert set(last) == set(terms)
    for name in terms:
        torch.testing.assert_close(last[name], deep[name])


def test_zero_weights_keep_their_terms(make_scene) -> None:
    preds, targets = make_scene((2, 1))
    cfg = LossConfig(all_cells=True, class_weight=0.0, dice_weight=0.0, deep_supervision=False)
    terms = SetCriterion(cfg, K)(preds, targets)
    assert set(terms) == {"loss_ce", "loss_bce", "loss_dice"}
    assert terms["loss_ce"].item() == terms["loss_dice"].item() == 0.0


def test_random_points_are_reproducible(make_scene) -> None:
    preds, targets = make_scene((2, 3), Y=12, X=10)
    criterion = SetCriterion(SMALL, K)

    def run(seed: int, generator: bool) -> dict:
        if generator:
            return criterion(preds, targets, generator=torch.Generator().manual_seed(seed))
        torch.manual_seed(seed)
        return criterion(preds, targets)

    for generator in (False, True):
        first, again, other = run(1, generator), run(1, generator), run(2, generator)
        assert all(torch.equal(first[n], again[n]) for n in first)
        assert any(not torch.equal(first[n], other[n]) for n in first)


def test_bf16_predictions_give_fp32_terms_under_autocast(make_scene) -> None:
    preds, targets = make_scene((2, 3), Y=12, X=10)
    half = Predictions(
        preds.class_logits.bfloat16(),
        preds.mask_embedding.bfloat16(),
        preds.pixel_embedding.bfloat16(),
    )
    with torch.autocast("cpu", dtype=torch.bfloat16):
        terms = SetCriterion(SMALL, K)(half, targets)
    assert all(v.dtype == torch.float32 and torch.isfinite(v) for v in terms.values())
    sum(terms.values()).backward()
    assert torch.isfinite(preds.pixel_embedding.grad).all()


def test_mismatched_inputs_raise(make_scene) -> None:
    preds, targets = make_scene((2, 3))
    with pytest.raises(ValueError, match="class logits"):
        SetCriterion(SMALL, K + 1)(preds, targets)
    with pytest.raises(ValueError, match="targets"):
        SetCriterion(SMALL, K)(preds, targets[:1])
    bad = Targets(targets[0].labels + K, targets[0].masks, targets[0].ignore)
    with pytest.raises(ValueError, match="labels"):
        SetCriterion(SMALL, K)(preds, [bad, targets[1]])
