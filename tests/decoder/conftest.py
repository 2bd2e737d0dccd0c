"""A tiny mask decoder and its inputs, shared by the decoder's tests (test_mask_decoder.py and the
accelerators' tests: query selection, denoising) through the ``tiny`` fixture."""

import dataclasses
from types import SimpleNamespace

import pytest
import torch

from cowin.decoder import DecoderConfig, MaskDecoder
from cowin.structures import FeatureSpec

SPECS = tuple(FeatureSpec(channels=c, stride=s) for c, s in [(8, 2), (16, 4), (32, 8), (64, 16)])
TINY = DecoderConfig(
    num_queries=5,
    hidden_dim=32,
    heads=4,
    ffn_dim=64,
    layers=3,
    pixel_dim=16,
    pixel_heads=4,
    pixel_points=2,
    pixel_layers=1,
    pixel_ffn_dim=32,
    mask_dim=8,
)
BEV_CHANNELS, GGIT_DIM, NUM_CLASSES = 6, 12, 2


def inputs(batch: int = 2, size: int = 32, seed: int = 0):
    """Random backbone levels, BEV map and GGIT tokens of a ``size`` x ``size`` map."""
    gen = torch.Generator().manual_seed(seed)
    features = [
        torch.randn(batch, s.channels, size // s.stride, size // s.stride, generator=gen)
        for s in SPECS
    ]
    return (
        features,
        torch.randn(batch, BEV_CHANNELS, size, size, generator=gen),
        torch.randn(batch, 3, GGIT_DIM, generator=gen),
    )


def build(seed: int = 0, ggit_dim: int | None = GGIT_DIM, **changes) -> MaskDecoder:
    """The tiny decoder with ``changes`` to its config, initialised under ``seed``; ``ggit_dim``
    None builds it for a model without GGIT tokens."""
    torch.manual_seed(seed)
    return MaskDecoder(dataclasses.replace(TINY, **changes), SPECS, BEV_CHANNELS, ggit_dim,
                       NUM_CLASSES)  # fmt: skip


@pytest.fixture
def tiny() -> SimpleNamespace:
    """``tiny.build(**changes)``, ``tiny.inputs(...)``, ``tiny.cfg``, ``tiny.specs``,
    ``tiny.bev_channels``, ``tiny.num_classes``."""
    return SimpleNamespace(cfg=TINY, build=build, inputs=inputs, specs=SPECS,
                           bev_channels=BEV_CHANNELS, num_classes=NUM_CLASSES)  # fmt: skip
