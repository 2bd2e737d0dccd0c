"""experiments/sim2real.py: the probes change what they say and nothing else."""

import sys
from pathlib import Path

import numpy as np
import pytest

EXPERIMENTS = Path(__file__).resolve().parents[1] / "experiments"


@pytest.fixture(scope="module")
def sim2real():
    sys.path.insert(0, str(EXPERIMENTS))  # the script imports its sibling results.py
    try:
        import sim2real

        yield sim2real
    finally:
        sys.path.remove(str(EXPERIMENTS))


def test_matched_intensities_follow_the_reference_and_keep_the_order(sim2real) -> None:
    rng = np.random.default_rng(0)
    points = rng.random((5000, 4)).astype(np.float32)
    reference = np.quantile(rng.beta(2.0, 8.0, 100_000), sim2real.QUANTILES)
    matched = sim2real.match_intensity(points, reference)
    np.testing.assert_array_equal(matched[:, :3], points[:, :3])
    order = np.argsort(points[:, 3])
    assert np.all(np.diff(matched[order, 3]) >= 0)  # a monotone map of the old intensities
    assert abs(np.median(matched[:, 3]) - np.median(rng.beta(2.0, 8.0, 100_000))) < 0.01


def test_probes_touch_only_their_channel(sim2real) -> None:
    points = np.random.default_rng(1).random((10, 4)).astype(np.float32)
    table = sim2real.probes(np.linspace(0.0, 1.0, len(sim2real.QUANTILES)))
    np.testing.assert_array_equal(table["original"](points), points)
    zero = table["intensity_zero"](points)
    assert not zero[:, 3].any() and np.array_equal(zero[:, :3], points[:, :3])
    up = table["z_up"](points)
    np.testing.assert_allclose(up[:, 2] - points[:, 2], 0.1, atol=1e-6)
    np.testing.assert_array_equal(up[:, [0, 1, 3]], points[:, [0, 1, 3]])
    half = table["half_density"](points)
    np.testing.assert_array_equal(half, points[:: sim2real.ROW_STEP["half_density"]])
