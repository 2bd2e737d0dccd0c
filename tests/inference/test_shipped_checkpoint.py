"""The checkpoint that ships in the repository (issue 10): weights only, small, loadable safely."""

import numpy as np
import pytest
import torch

import cowin
from cowin.inference.api import SHIPPED_CHECKPOINT

pytestmark = pytest.mark.skipif(
    not SHIPPED_CHECKPOINT.is_file(), reason=f"{SHIPPED_CHECKPOINT} is not in this copy"
)


def test_weights_only_and_at_most_25_mb():
    assert SHIPPED_CHECKPOINT.stat().st_size <= 25 * 2**20
    payload = torch.load(SHIPPED_CHECKPOINT, map_location="cpu", weights_only=True)
    assert "optimizer" not in payload and "model" in payload
    card = payload["card"]
    for key in ("config", "train_data", "val_data", "steps", "seed", "wall_seconds", "machine"):
        assert key in card, key


def test_it_loads_and_predicts_a_scan():
    predictor = cowin.load(SHIPPED_CHECKPOINT)
    assert predictor.trained
    rng = np.random.default_rng(0)
    points = rng.uniform([0, -40, -2, 0], [70, 40, 1, 1], (5000, 4)).astype(np.float32)
    found = predictor.predict(points)
    assert found.masks.shape[1:] == predictor.grid.shape


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="bf16 moves the trained masks past mask IoU 0.95 on some detections (the checkpoint "
    "shipped before the new world: 92 of 278 fp32 detections on 8 scans without a partner, "
    "benchmarks/bench_bf16_parity.py, docs/benchmarks/); the new world's checkpoint fails it "
    "too. Strict: a passing checkpoint drops this.",
)
def test_bf16_detections_match_fp32(monkeypatch: pytest.MonkeyPatch):
    """Issue 11: the trained checkpoint under bf16 autocast finds what it finds in fp32 (the same
    detections, mask IoU >= 0.95 per pair) on synthetic KITTI-layout scans. On a CPU without
    native bf16 it is emulated: slow, but the numerics are the same."""
    from contextlib import nullcontext

    from cowin import machine
    from cowin.data.synth.sequence import generate_sequence
    from cowin.eval.completion import footprint_ious

    monkeypatch.setattr(machine, "_warned_slow_bf16", set())
    fp32 = cowin.load(SHIPPED_CHECKPOINT, precision="fp32")
    with nullcontext() if machine.cpu_bf16_flags() else pytest.warns(UserWarning):
        bf16 = cowin.load(SHIPPED_CHECKPOINT, precision="bf16")
    found = 0
    for i in range(3):
        points = next(generate_sequence(20261218, i, 1)).frame.points
        a, b = fp32.predict(points), bf16.predict(points)
        assert len(a) == len(b)
        ious = footprint_ious(a.masks, b.masks)  # each fp32 detection's best partner, 0 if none
        assert (ious >= 0.95).all(), ious
        found += len(a)
    assert found >= 5  # the scans have vehicles and the model finds them
