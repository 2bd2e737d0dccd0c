"""What the benchmark tests share: the small training setting and the benchmarks package."""

import importlib
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[2]
# configs/tiny.yaml on a 32 x 32 window of the synthetic world, few loss points
SMALL_TRAINING = (
    "model.grid.x_range=[0.0, 12.8]",
    "model.grid.y_range=[-6.4, 6.4]",
    "model.grid.cell_size=0.4",
    "data.synthetic.train_scenes=4",
    "train.batch_size=1",
    "loss.num_points=128",
    "loss.match_points=128",
)


@pytest.fixture
def small_training() -> list[str]:
    """`SMALL_TRAINING`'s overrides, for a benchmark's ``--set`` options."""
    return list(SMALL_TRAINING)


@pytest.fixture
def benchmark_module(monkeypatch) -> Callable[[str], ModuleType]:
    """``benchmark_module("bench_train")``: a module of the repository's benchmarks package."""
    monkeypatch.syspath_prepend(str(REPO))  # benchmarks is a package of the repository
    return lambda name: importlib.import_module(f"benchmarks.{name}")
