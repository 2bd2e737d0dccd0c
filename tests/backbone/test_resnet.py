# ruff: noqa: N806  (STYLE.md 3.2: single capitals are dimension sizes from the glossary)
"""ResNet-50 BEV backbone of the ablation baseline (§4.4): contract, size, gradients."""

import pytest
import torch

from cowin.backbone.resnet import Bottleneck, ResNet50Backbone, ResNet50Config
from cowin.errors import ConfigError


def test_parameter_count_matches_torchvision_resnet50_with_our_stem():
    # torchvision resnet50: 25,557,032 parameters; minus fc (2048 * 1000 + 1000); our stem is a
    # 3 x 3 conv from 64 BEV channels (36,864 weights) instead of 7 x 7 from RGB (9,408)
    model = ResNet50Backbone(ResNet50Config(), in_channels=64)
    expected = 25_557_032 - (2048 * 1000 + 1000) - 9_408 + 3 * 3 * 64 * 64
    assert sum(p.numel() for p in model.parameters()) == expected
    assert [len(stage) for stage in model.stages] == [3, 4, 6, 3]
    assert all(isinstance(block, Bottleneck) for stage in model.stages for block in stage)


def test_feature_contract_on_an_odd_map():
    model = ResNet50Backbone(ResNet50Config(width=8), in_channels=5).eval()
    features = model(torch.randn(2, 5, 37, 30), None)
    assert [s.stride for s in model.feature_specs] == [2, 4, 8, 16]
    assert [s.channels for s in model.feature_specs] == [32, 64, 128, 256]
    expected = [(19, 15), (10, 8), (5, 4), (3, 2)]  # ceil(37 / 2^l), ceil(30 / 2^l)
    for feature, spec, (Y, X) in zip(features, model.feature_specs, expected, strict=True):
        assert feature.shape == (2, spec.channels, Y, X) and feature.is_contiguous(
            memory_format=torch.channels_last
        )


def test_every_parameter_receives_a_gradient():
    torch.manual_seed(0)
    model = ResNet50Backbone(ResNet50Config(), in_channels=4)
    features = model(torch.randn(2, 4, 32, 32), None)
    sum(f.mean() for f in features).backward()
    for name, param in model.named_parameters():
        assert param.grad is not None and torch.isfinite(param.grad).all(), name
        assert param.grad.abs().sum() > 0, name


def test_bf16_autocast_and_determinism():
    torch.manual_seed(0)
    model = ResNet50Backbone(ResNet50Config(width=8), in_channels=4).eval()
    bev = torch.randn(1, 4, 32, 32)
    first, second = model(bev, None), model(bev, None)
    assert all(torch.equal(a, b) for a, b in zip(first, second, strict=True))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        low = model(bev, None)
    for a, b in zip(low, first, strict=True):
        assert a.dtype == torch.bfloat16
        assert (a.float() - b).norm() <= 0.05 * b.norm()  # bf16: ~3 significant digits per op


def test_bad_config_is_rejected():
    with pytest.raises(ConfigError, match="width"):
        ResNet50Config(width=0)
