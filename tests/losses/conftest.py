# ruff: noqa: N803, N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Tiny random scenes and a brute-force assignment, shared by the loss tests."""

import itertools
from collections.abc import Callable

import pytest
import torch

from cowin.structures import Predictions, Targets

Scene = tuple[Predictions, list[Targets]]


def random_targets(M: int, K: int, Y: int, X: int, generator: torch.Generator) -> Targets:
    """M random masks (each one a random blob of about a third of the cells), 20 % ignored."""
    masks = torch.rand((M, Y, X), generator=generator) < 0.35
    labels = torch.randint(0, K, (M,), generator=generator)
    ignore = torch.rand((Y, X), generator=generator) < 0.2
    return Targets(labels, masks, ignore)


@pytest.fixture
def make_scene() -> Callable[..., Scene]:
    """``make_scene(counts, Q=.., ...)``: predictions with ``aux`` layers, a target per count."""

    def make(
        counts: tuple[int, ...] = (2, 3),
        *,
        Q: int = 4,
        K: int = 2,
        E: int = 3,
        Y: int = 5,
        X: int = 6,
        aux: int = 1,
        seed: int = 0,
    ) -> Scene:
        generator = torch.Generator().manual_seed(seed)
        B = len(counts)

        def leaf(*shape: int) -> torch.Tensor:
            return (2.0 * torch.randn(shape, generator=generator)).requires_grad_()

        pixel = leaf(B, E, Y, X)
        layers = [Predictions(leaf(B, Q, K + 1), leaf(B, Q, E), pixel) for _ in range(aux + 1)]
        preds = Predictions(
            layers[-1].class_logits, layers[-1].mask_embedding, pixel, aux=layers[:-1]
        )
        return preds, [random_targets(M, K, Y, X, generator) for M in counts]

    return make


def brute_force_assignment(cost: torch.Tensor) -> tuple[list[tuple[int, int]], float]:
    """The cheapest set of min(Q, M) (query, target) pairs, by trying every injection."""
    Q, M = cost.shape
    if M <= Q:
        options = [
            list(zip(perm, range(M), strict=True)) for perm in itertools.permutations(range(Q), M)
        ]
    else:
        options = [
            list(zip(range(Q), perm, strict=True)) for perm in itertools.permutations(range(M), Q)
        ]
    best = min(options, key=lambda pairs: sum(float(cost[i, j]) for i, j in pairs))
    return sorted(best), sum(float(cost[i, j]) for i, j in best)


@pytest.fixture
def brute_force() -> Callable[[torch.Tensor], tuple[list[tuple[int, int]], float]]:
    return brute_force_assignment
