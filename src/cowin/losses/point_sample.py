# ruff: noqa: N803, N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""Point sampling of BEV maps for the matcher and the loss (§3.4; Mask2Former / PointRend).

The mask terms of §3.4 are evaluated at points, not at every cell. A point is ``(x, y)`` in
``[0, 1]^2``, x along the columns and y along the rows of a ``(.., Y, X)`` map (``grid_sample``'s
order, which is also the BEV order of `cowin.conventions`). Sampling is ``F.grid_sample`` with
``align_corners=False`` (Mask2Former's ``point_sample``): the centre of cell ``(i, j)`` is
``((j + 0.5) / X, (i + 0.5) / Y)``, where bilinear sampling returns the cell's value exactly.

Masks are linear in the pixel embedding (`cowin.structures.Predictions`) and bilinear sampling is
linear too, so the two commute: a mask logit at a point is the mask embedding times the embedding
sampled there, and equally the sampled value of the pair's logit map. The matcher samples the
embedding (one set of points shared by all queries); the loss forms the logit maps of a chunk of
matched pairs only, samples them and keeps only the sampled ``(pairs, N)`` logits (each chunk is
recomputed in backward). Sampling the 64-wide embedding at every pair's own points instead costs a
random gather per channel: at the KITTI config (40 pairs, 12,544 points, E = 64) 3.5 s per layer
on the 2-core CPU, against 0.13 s for the chunked maps. The dense ``(B, Q, Y, X)`` masks of all
queries and layers are never built. The ``_pairs`` axis counts matched (prediction, target) pairs.
"""

from collections.abc import Callable

import torch
import torch.nn.functional as F
from jaxtyping import Float
from torch import Tensor
from torch.utils.checkpoint import checkpoint

# The logit maps of one chunk of pairs, (chunk, Y, X) fp32, stay under this size: at the KITTI
# config (400 x 400) 104 pairs per chunk, so a layer is one chunk in practice.
CHUNK_BYTES = 64 * 2**20


def point_sample(
    features: Float[Tensor, "B C Y X"], points: Float[Tensor, "B N 2"], *, mode: str = "bilinear"
) -> Float[Tensor, "B C N"]:
    """``features`` at ``points`` (``(x, y)`` in ``[0, 1]``), zero outside the map."""
    grid = 2.0 * points[:, :, None, :] - 1.0  # (B, N, 2) -> (B, N, 1, 2), in [-1, 1]
    sampled = F.grid_sample(features, grid, mode=mode, align_corners=False)
    return sampled[..., 0]  # (B, C, N, 1) -> (B, C, N)


def cell_centres(Y: int, X: int, *, device: torch.device) -> Float[Tensor, "N 2"]:
    """The centre of every cell, row-major (``N = Y * X``): sampling there is exact."""
    xs = (torch.arange(X, device=device, dtype=torch.float32) + 0.5) / X
    ys = (torch.arange(Y, device=device, dtype=torch.float32) + 0.5) / Y
    grid_x, grid_y = torch.meshgrid(xs, ys, indexing="xy")  # each (Y, X)
    return torch.stack([grid_x, grid_y], dim=-1).reshape(Y * X, 2)  # (Y, X, 2) -> (Y*X, 2)


def random_points(
    shape: tuple[int, ...], *, device: torch.device, generator: torch.Generator | None
) -> Float[Tensor, "..."]:
    """Uniform points, ``shape + (2,)``; the global RNG of ``device`` when ``generator`` is None."""
    return torch.rand((*shape, 2), device=device, generator=generator)


def _chunk_logits(
    mask_embedding: Float[Tensor, "_pairs E"],
    pixel_embedding: Float[Tensor, "E Y X"],
    points: Float[Tensor, "_pairs N 2"],
) -> Float[Tensor, "_pairs N"]:
    maps = torch.einsum("pe,eyx->pyx", mask_embedding, pixel_embedding)  # the chunk's logit maps
    return point_sample(maps[:, None], points)[:, 0]  # (pairs, 1, Y, X) at (pairs, N) points


def sample_mask_logits(
    mask_embedding: Float[Tensor, "_pairs E"],
    pixel_embedding: Float[Tensor, "E Y X"],
    points: Float[Tensor, "_pairs N 2"],
) -> Float[Tensor, "_pairs N"]:
    """Mask logits of each pair at its own points (module docstring: why maps, then points).

    Pairs go in chunks whose logit maps stay under `CHUNK_BYTES`. With autograd on, each chunk is
    recomputed in backward (activation checkpointing): what a layer keeps for backward is then its
    ``(pairs, N)`` logits, not the ``(pairs, Y, X)`` maps (at the KITTI config 0.64 MB a pair:
    180 MB at 40 pairs over 7 layers).
    """
    Y, X = pixel_embedding.shape[1:]
    N = points.shape[1]
    chunk = max(1, CHUNK_BYTES // (4 * Y * X))
    recompute = torch.is_grad_enabled() and (
        mask_embedding.requires_grad or pixel_embedding.requires_grad
    )
    parts = []
    for start in range(0, points.shape[0], chunk):
        args = (
            mask_embedding[start : start + chunk],
            pixel_embedding,
            points[start : start + chunk],
        )
        if recompute:  # sampling draws no random number, so the RNG state need not be kept
            parts.append(
                checkpoint(_chunk_logits, *args, use_reentrant=False, preserve_rng_state=False)
            )
        else:
            parts.append(_chunk_logits(*args))
    return torch.cat(parts) if parts else points.new_zeros((0, N))


def importance_points(
    uncertainty: Callable[[Tensor], Tensor],
    pairs: int,
    num_points: int,
    *,
    oversample: float,
    importance: float,
    device: torch.device,
    generator: torch.Generator | None,
) -> Float[Tensor, "_pairs N 2"]:
    """Mask2Former's ``get_uncertain_point_coords_with_randomness`` (PointRend's training points).

    Draws ``oversample * N`` uniform candidates per pair, keeps the ``importance * N`` that score
    highest under ``uncertainty`` (candidates ``(pairs, S, 2)`` -> scores ``(pairs, S)``), and fills
    the rest with fresh uniform points.
    """
    num_uncertain = int(importance * num_points)
    if num_uncertain == 0:
        return random_points((pairs, num_points), device=device, generator=generator)
    candidates = random_points(
        (pairs, int(oversample * num_points)), device=device, generator=generator
    )
    # The set of the most uncertain, in no order: the loss is a mean over the points, and an
    # unsorted topk is ~2.3x faster on a CPU at the kitti_cpu sizes (benchmarks/bench_importance.py)
    scores = uncertainty(candidates)  # (pairs, S)
    top = scores.topk(num_uncertain, dim=1, sorted=False).indices  # (pairs, num_uncertain)
    chosen = torch.gather(candidates, 1, top[..., None].expand(-1, -1, 2))
    fresh = random_points((pairs, num_points - num_uncertain), device=device, generator=generator)
    return torch.cat([chosen, fresh], dim=1)
