"""The trainer end to end on the tiny config and the streamed synthetic world."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from cowin.train.trainer import fit

REPO = Path(__file__).resolve().parents[2]


def train_losses(run: Path) -> dict[int, dict[str, float]]:
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return {row["step"]: row for row in rows if row["kind"] == "train"}


def test_resume_continues_exactly(tmp_path: Path, small_config) -> None:
    cfg = small_config("train.steps=6")
    fit(cfg, tmp_path / "whole", progress=False)
    first = fit(cfg, tmp_path / "parts", progress=False, stop_after=3)
    assert first.stopped_by_budget and first.state.step == 3
    second = fit(cfg, tmp_path / "parts", resume=True, progress=False)
    assert second.state.step == 6 and not second.stopped_by_budget
    whole, parts = train_losses(tmp_path / "whole"), train_losses(tmp_path / "parts")
    assert sorted(whole) == sorted(parts) == [1, 2, 3, 4, 5, 6]
    loss_names = [k for k in whole[1] if k.startswith("loss")]
    assert "loss_ce" in loss_names and "loss_dice_0" in loss_names
    for step in range(1, 7):
        for name in loss_names:
            assert parts[step][name] == whole[step][name], (step, name)
    a = torch.load(tmp_path / "whole" / "last.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "parts" / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_run_writes_logs_summary_and_best(tmp_path: Path, small_config) -> None:
    cfg = small_config("train.steps=2", "train.val_every=1")
    result = fit(cfg, tmp_path, progress=False)
    assert result.state.step == 2 and "mask_ap50" in result.final_metrics
    names = {p.name for p in tmp_path.iterdir()}
    assert {"config.yaml", "last.pt", "best.pt", "metrics.jsonl", "summary.json"} <= names
    assert any((tmp_path / "tensorboard").glob("events.out.tfevents.*"))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["step"] == 2 and summary["seed"] == 0 and summary["machine"]["cpu"]
    kinds = [
        json.loads(line)["kind"] for line in (tmp_path / "metrics.jsonl").read_text().splitlines()
    ]
    assert kinds.count("val") == 2  # after step 1 (val_every) and at the end


def test_non_finite_steps_are_skipped_and_counted(tmp_path: Path, small_config) -> None:
    cfg = small_config("train.steps=2", "train.lr=1.0e+30", "train.clip_grad_norm=0.0")
    with pytest.MonkeyPatch.context() as patch:
        from cowin.losses import criterion as module

        original = module.SetCriterion.forward

        def poisoned(self, preds, targets, **kwargs):
            terms = original(self, preds, targets, **kwargs)
            return {**terms, "loss_ce": terms["loss_ce"] * float("nan")}

        patch.setattr(module.SetCriterion, "forward", poisoned)
        result = fit(cfg, tmp_path, progress=False)
    assert result.state.skipped_steps == 2 and result.state.step == 2
    from cowin.model import build_model

    torch.manual_seed(cfg.train.seed)  # the trainer's initial weights: no step may change them
    initial = build_model(cfg.model).state_dict()
    after = torch.load(tmp_path / "last.pt", weights_only=True)["model"]
    changed = [
        k
        for k in initial
        if "running" not in k and "num_batches" not in k and not torch.equal(initial[k], after[k])
    ]
    assert changed == []


TRAIN_CHILD = """
import sys
from pathlib import Path
from cowin.experiment import load_experiment
from cowin.train.trainer import fit

out, overrides = Path(sys.argv[1]), sys.argv[2:]
cfg = load_experiment("configs/tiny.yaml", [*overrides, "train.steps=2"])
fit(cfg, out / "eager", progress=False)
fit(cfg, out / "compiled", progress=False, compile=("backbone", "pixel_decoder"))
"""


@pytest.mark.slow
def test_training_with_compile_matches_eager(tmp_path: Path, small_world: list[str]) -> None:
    # a child process: the suite's jaxtyping hook wraps cowin in beartype, which dynamo cannot trace
    done = subprocess.run(
        [sys.executable, "-c", TRAIN_CHILD, str(tmp_path), *small_world],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    a = torch.load(tmp_path / "eager" / "last.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "compiled" / "last.pt", weights_only=True)["model"]
    assert list(a) == list(b)  # the compiled run's checkpoint has the plain names
    for name in a:
        torch.testing.assert_close(b[name], a[name], atol=1e-4, rtol=1e-3)


def test_loader_workers_train_the_same_steps(tmp_path: Path, small_config) -> None:
    """A niced loader worker casts the same batches in the same order: the same losses, the same
    weights as loading in the training process (`benchmarks/bench_loader.py` counts on it)."""
    inline = small_config("train.steps=3", "data.num_workers=0")
    worker = small_config("train.steps=3", "data.num_workers=1", "data.worker_nice=5")
    fit(inline, tmp_path / "inline", progress=False, stop_after=2)  # no final validation
    fit(worker, tmp_path / "worker", progress=False, stop_after=2)
    a, b = train_losses(tmp_path / "inline"), train_losses(tmp_path / "worker")
    assert sorted(a) == sorted(b) == [1, 2]
    for step in a:
        assert a[step]["loss"] == b[step]["loss"], step
    first = torch.load(tmp_path / "inline" / "last.pt", weights_only=True)["model"]
    second = torch.load(tmp_path / "worker" / "last.pt", weights_only=True)["model"]
    assert all(torch.equal(first[k], second[k]) for k in first)


def test_worker_nice_out_of_range_is_refused(small_config) -> None:
    from cowin.errors import ConfigError

    with pytest.raises(ConfigError, match=r"data.worker_nice must be 0-19, got 20"):
        small_config("data.worker_nice=20")


def test_a_loader_worker_lowers_its_own_priority_and_takes_one_blas_thread() -> None:
    code = (
        "import os; from threadpoolctl import threadpool_info; "
        "from cowin.train.trainer import _start_worker; before = os.nice(0); "
        "_start_worker(3, 0); print(os.nice(0) - before); "
        "print(sorted({p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas'}))"
    )
    # numpy's OpenBLAS starts a thread a core: 2 threads in a worker beside the training thread
    # took 1.3 of the 2 cores
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "2", "OMP_NUM_THREADS": "2"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    assert out.stdout.split("\n")[:2] == ["3", "[1]"]
