"""Fixtures of the training tests: the tiny model on a small window of the synthetic world."""

from collections.abc import Callable
from pathlib import Path

import pytest

from cowin.experiment import ExperimentConfig, load_experiment

REPO = Path(__file__).resolve().parents[2]
# A 12.8 m x 12.8 m window at 0.4 m cells (32 x 32) ahead of the sensor: the tiny model, with
# the parked and passing vehicles of the synthetic streets inside it.
SMALL_WORLD = [
    "model.grid.x_range=[0.0, 12.8]",
    "model.grid.y_range=[-6.4, 6.4]",
    "model.grid.cell_size=0.4",
    "data.format=synthetic",
    "data.synthetic.train_scenes=8",
    "data.synthetic.val_scenes=2",
    "train.batch_size=1",
    "train.warmup_steps=2",
    "train.log_every=1",
    "train.val_every=0",
    "train.checkpoint_every=0",
    "train.threads=1",
    "loss.num_points=256",
    "loss.match_points=256",
]


@pytest.fixture
def small_config() -> Callable[..., ExperimentConfig]:
    """``small_config(*overrides)``: configs/tiny.yaml on the small window, fast settings."""

    def build(*extra: str) -> ExperimentConfig:
        return load_experiment(REPO / "configs" / "tiny.yaml", [*SMALL_WORLD, *extra])

    return build


@pytest.fixture
def small_world() -> list[str]:
    """`SMALL_WORLD`'s overrides themselves, for a child process that loads the config."""
    return list(SMALL_WORLD)
