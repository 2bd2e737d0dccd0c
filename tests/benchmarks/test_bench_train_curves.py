"""benchmarks.bench_train's bf16-vs-fp32 loss curves: the comparison and its code path."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def bench_train(benchmark_module):
    return benchmark_module("bench_train")


def test_running_mean_and_the_curve_gap(bench_train) -> None:
    assert bench_train.running_mean([1.0, 3.0, 5.0, 7.0], 2) == [1.0, 2.0, 4.0, 6.0]
    fp32 = [10.0, 8.0, 6.0, 4.0]
    close = bench_train.compare_curves(fp32, [10.0, 8.0, 6.2, 4.1], 2, 0.05)
    assert close["holds"] and close["at_step"] == 3
    assert close["max_relative_gap"] == pytest.approx(0.15 / 5.0)  # means 5.15 against 5
    far = bench_train.compare_curves(fp32, [10.0, 8.0, 9.0, 9.0], 2, 0.05)
    assert not far["holds"]


def test_the_curve_comparison_runs_and_writes_both_curves(tmp_path: Path, small_training) -> None:
    out = tmp_path / "train.json"
    command = [sys.executable, "-m", "benchmarks.bench_train", "--configs", "--threads", "1",
               "--bf16", "on", "--curve-steps", "3", "--curve-config", "tiny", "--curve-pool", "2",
               "--curve-set", *small_training, "--json", str(out)]  # fmt: skip
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert "tolerance 10 %" in done.stdout and done.stdout.startswith("CPU ")
    report = json.loads(out.read_text())
    curves = report["curves"]["curves"]
    assert len(curves["fp32"]) == len(curves["bf16"]) == 3
    assert isinstance(report["curves"]["holds"], bool)
