"""Shared fixtures: the genuine samples (skipped when absent) and seeded random generators."""

import os
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def _real_data_root() -> Path | None:
    env = os.environ.get("COWIN_REAL_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(REPO_ROOT.parent / "shared" / "data" / "real")
    return next((path for path in candidates if path.is_dir()), None)


@pytest.fixture
def real_data() -> Path:
    """``shared/data/real`` (or ``$COWIN_REAL_DATA``); the test is skipped when it is absent."""
    root = _real_data_root()
    if root is None:
        pytest.skip("genuine samples not found: set COWIN_REAL_DATA or place ../shared/data/real")
    return root


@pytest.fixture(autouse=True)
def _private_cache(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Caches (the SemanticKITTI aggregation) go to a temporary folder, never to ``~/.cache``."""
    monkeypatch.setenv("COWIN_CACHE", str(tmp_path_factory.getbasetemp() / "cowin-cache"))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests on the genuine samples carry the ``data`` marker; ``gpu`` tests skip without CUDA."""
    import torch

    no_cuda = pytest.mark.skip(reason="needs CUDA; none is available")
    for item in items:
        if "real_data" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.data)
        if "gpu" in item.keywords and not torch.cuda.is_available():
            item.add_marker(no_cuda)


# configs/tiny.yaml on a 12.8 m x 12.8 m window at 0.4 m cells (32 x 32), fast settings: the
# checkpoint of the inference, predict and demo tests.
TINY_CHECKPOINT_OVERRIDES = [
    "model.grid.x_range=[0.0, 12.8]",
    "model.grid.y_range=[-6.4, 6.4]",
    "model.grid.cell_size=0.4",
    "data.format=synthetic",
    "data.synthetic.train_scenes=4",
    "data.synthetic.val_scenes=1",
    "train.steps=2",
    "train.batch_size=1",
    "train.warmup_steps=1",
    "train.val_every=0",
    "train.checkpoint_every=0",
    "train.threads=1",
    "loss.num_points=256",
    "loss.match_points=256",
]


@pytest.fixture(scope="session")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A checkpoint of the tiny model after two training steps (about 5 s, once per session)."""
    from cowin.experiment import load_experiment
    from cowin.train.trainer import fit

    cfg = load_experiment(REPO_ROOT / "configs" / "tiny.yaml", TINY_CHECKPOINT_OVERRIDES)
    run = tmp_path_factory.mktemp("tiny-run")
    fit(cfg, run, device="cpu", progress=False)
    return run / "last.pt"
