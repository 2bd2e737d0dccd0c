"""benchmarks/bench_ggit.py: its baseline (the former scatter code) agrees with the current code."""

import re
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_ggit.py"


def test_former_and_current_descriptors_agree() -> None:
    command = [sys.executable, str(SCRIPT), "--repeats", "1", "--threads", "1"]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    found = re.findall(r"(statistics|ground plane): ([\d.]+)x faster, outputs within (\S+)",
                       done.stdout)  # fmt: skip
    assert len(found) == 4, done.stdout  # two parts at batch 1 and batch 2
    for _, ratio, diff in found:
        assert float(ratio) > 0 and float(diff) < 1e-4
