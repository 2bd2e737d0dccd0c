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
