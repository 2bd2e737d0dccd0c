"""benchmarks.bench_loader: the arms' parsing, the summary, and one small run end to end."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def bench_loader(benchmark_module):
    return benchmark_module("bench_loader")


def test_an_arm_is_threads_workers_and_nice(bench_loader) -> None:
    assert bench_loader.parse_arm("2:1:10") == (2, 1, 10)
    assert bench_loader.parse_arm("1:0") == (1, 0, 0)
    for bad in ("2", "0:1", "2:-1", "1:2:3:4"):
        with pytest.raises(ValueError, match="THREADS:WORKERS"):
            bench_loader.parse_arm(bad)


def test_the_summary_compares_losses_within_a_thread_count(bench_loader) -> None:
    def round_(seconds: list[float], loss: float) -> dict:
        return {"window_seconds": seconds, "window_steps": 10, "losses": {"10": loss}}

    results = {
        "2:0": [round_([8.0, 7.0], 1.0), round_([6.0, 6.0], 1.0)],  # best: 0.6 s a step
        "2:1": [round_([4.0, 5.0], 1.0)],  # 0.45 s
        "2:1:10": [round_([3.0, 3.0], 1.5)],  # other losses: not the same training
        "1:1": [round_([12.0, 12.0], 2.0)],  # another thread count: its own reference
    }
    summary = bench_loader.summarise(results)
    arms = summary["arms"]
    assert summary["baseline"] == "2:0"
    assert arms["2:0"]["seconds_per_step"] == pytest.approx(0.6)
    assert arms["2:0"]["rounds_seconds_per_step"] == pytest.approx([0.75, 0.6])
    assert arms["2:1"]["speedup"] == pytest.approx(0.6 / 0.45)
    assert arms["2:1"]["steps_per_hour"] == pytest.approx(3600 / 0.45)
    assert [arms[a]["max_loss_gap"] for a in results] == [0.0, 0.0, pytest.approx(0.5), 0.0]
    assert bench_loader.loss_gap({"10": 1.0}, {"10": 1.0, "20": 2.0}) == float("inf")


def test_a_small_run_times_both_arms_on_the_same_losses(tmp_path: Path, small_training) -> None:
    small = [*small_training, "train.log_every=1"]  # a logged window after every step
    out = tmp_path / "loader.json"
    command = [sys.executable, "-m", "benchmarks.bench_loader", "--config", "tiny",
               "--arms", "1:0", "1:1:5", "--steps", "3", "--rounds", "1",
               "--set", *small, "--json", str(out)]  # fmt: skip
    done = subprocess.run(command, cwd=REPO, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("CPU ")
    report = json.loads(out.read_text())
    arms = report["arms"]
    assert list(arms) == ["1:0", "1:1:5"] and arms["1:0"]["speedup"] == 1.0
    assert all(row["max_loss_gap"] == 0 and row["seconds_per_step"] > 0 for row in arms.values())
    assert report["set"] == small
