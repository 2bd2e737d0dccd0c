"""Point sampling: exact at cell centres, x along columns, chunking and importance sampling."""

import torch

from cowin.losses import point_sample as ps

CPU = torch.device("cpu")


def test_cell_centres_sample_every_cell_exactly() -> None:
    features = torch.randn(2, 3, 5, 7)
    points = ps.cell_centres(5, 7, device=CPU)
    sampled = ps.point_sample(features, points.expand(2, -1, -1))
    torch.testing.assert_close(sampled, features.flatten(2), atol=1e-6, rtol=0)


def test_x_indexes_columns_and_y_rows() -> None:
    features = torch.zeros(1, 1, 4, 8)
    features[0, 0, 1, 6] = 1.0  # row y = 1, column x = 6
    point = torch.tensor([[[(6 + 0.5) / 8, (1 + 0.5) / 4]]])
    assert ps.point_sample(features, point).item() == 1.0


def test_chunked_logits_equal_direct_sampling_with_gradients(monkeypatch) -> None:
    embedding = torch.randn(5, 3, requires_grad=True)
    pixel = torch.randn(3, 6, 7, requires_grad=True)
    points = torch.rand(5, 11, 2)
    direct = torch.stack(
        [embedding[p] @ ps.point_sample(pixel[None], points[p : p + 1])[0] for p in range(5)]
    )
    direct_grads = torch.autograd.grad(direct.square().sum(), (embedding, pixel))
    monkeypatch.setattr(ps, "CHUNK_BYTES", 1)  # one pair per chunk, each recomputed in backward
    chunked = ps.sample_mask_logits(embedding, pixel, points)
    chunked_grads = torch.autograd.grad(chunked.square().sum(), (embedding, pixel))
    torch.testing.assert_close(chunked, direct)
    for got, want in zip(chunked_grads, direct_grads, strict=True):
        torch.testing.assert_close(got, want)


def test_importance_points_keep_the_most_uncertain_candidates() -> None:
    torch.manual_seed(0)
    points = ps.importance_points(
        lambda candidates: -(candidates[..., 0] - 0.5).abs(),  # most uncertain at x = 0.5
        2,
        100,
        oversample=3.0,
        importance=0.5,
        device=CPU,
        generator=None,
    )
    assert points.shape == (2, 100, 2)
    # The best 50 of 300 uniform candidates lie within about 1/12 of x = 0.5.
    assert (points[:, :50, 0] - 0.5).abs().max() < 0.15
    assert (points[:, 50:, 0] - 0.5).abs().max() > 0.3  # the rest is uniform


def test_importance_zero_draws_uniform_points_only() -> None:
    def never(candidates: torch.Tensor) -> torch.Tensor:
        raise AssertionError("no uncertainty pass without importance")

    points = ps.importance_points(
        never, 3, 10, oversample=3.0, importance=0.0, device=CPU, generator=None
    )
    assert points.shape == (3, 10, 2)


def test_importance_points_keep_exactly_the_top_set_then_fresh_points() -> None:
    """The unsorted topk keeps the same set as a sorted one; the order is free (a mean follows)."""

    def score(candidates: torch.Tensor) -> torch.Tensor:
        return -(candidates[..., 0] - 0.3).abs() - (candidates[..., 1] - 0.6).abs()

    points = ps.importance_points(score, 3, 40, oversample=3.0, importance=0.5, device=CPU,
                                  generator=torch.Generator().manual_seed(7))  # fmt: skip
    replay = torch.Generator().manual_seed(7)  # the same draws: candidates, then fresh points
    candidates = ps.random_points((3, 120), device=CPU, generator=replay)
    best = torch.gather(candidates, 1, score(candidates).topk(20, dim=1).indices[..., None]
                        .expand(-1, -1, 2))  # fmt: skip
    for got, want in zip(points[:, :20], best, strict=True):
        assert sorted(map(tuple, got.tolist())) == sorted(map(tuple, want.tolist()))
    fresh = ps.random_points((3, 20), device=CPU, generator=replay)
    torch.testing.assert_close(points[:, 20:], fresh, rtol=0, atol=0)
