"""The NeRF-style height encoding of the AFN (§3.1, "Advanced Height Encoding").

``gamma(z) = {sin(2^l pi z), cos(2^l pi z)}_{l=0}^{L-1}``, weighted per band, on the height ``z``
normalised to the ROI's z range ([0, 1]: z_min -> 0, z_max -> 1; §3.1 does not say, and over [0, 1]
the l = 0 pair is still one-to-one). Output layout: the L sines, then the L cosines.
"""

import math
from typing import Literal

import torch
from jaxtyping import Float
from torch import Tensor

BandWeighting = Literal["first_band", "per_band"]


def band_weights(bands: int, weighting: BandWeighting) -> Float[Tensor, " _L"]:
    """Frequency weights of the L bands.

    §3.1 writes ``exp(-0.5 * [0, 1, ..., 1])``: read literally ("first_band") the lowest band keeps
    weight 1 and every other band gets e^-0.5; "per_band" reads it as ``exp(-0.5 * l)``.
    """
    levels = torch.arange(bands, dtype=torch.float32)
    exponents = levels if weighting == "per_band" else (levels > 0).float()
    return torch.exp(-0.5 * exponents)


def height_encoding(
    z_normalised: Float[Tensor, " V"], bands: int, weighting: BandWeighting
) -> Float[Tensor, "V _E"]:
    """``gamma_weighted(z)`` for heights already normalised to [0, 1]: ``(V,) -> (V, 2L)``."""
    levels = torch.arange(bands, dtype=torch.float32, device=z_normalised.device)
    frequencies = 2.0**levels * math.pi
    weights = band_weights(bands, weighting).to(z_normalised.device)
    angles = z_normalised.float().unsqueeze(1) * frequencies  # (V, 1) * (L,) -> (V, L)
    return torch.cat([torch.sin(angles) * weights, torch.cos(angles) * weights], dim=1)
