"""Run logs on rank 0: TensorBoard event files and a ``metrics.jsonl`` of the same scalars.

TensorBoard holds every loss term, the learning rate, the throughput, the validation metrics and a
BEV image of predictions against targets; ``metrics.jsonl`` (one JSON object per logged step or
validation) is what tests and scripts read without TensorBoard.
"""

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from jaxtyping import Bool, UInt8


class RunLogger:
    """Scalars and images of one run; a no-op on every rank but 0."""

    def __init__(self, run_dir: Path, enabled: bool) -> None:
        self.enabled = enabled
        self.writer = None
        self.jsonl = None
        if enabled:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(log_dir=str(run_dir / "tensorboard"))
            self.jsonl = (run_dir / "metrics.jsonl").open("a", encoding="utf-8")

    def scalars(self, step: int, values: dict[str, float], *, kind: str) -> None:
        """Log ``values`` under ``kind/`` (train, val) at ``step``."""
        if not self.enabled:
            return
        for name, value in values.items():
            if math.isfinite(value):
                self.writer.add_scalar(f"{kind}/{name}", value, step)
        record = {"kind": kind, "step": step, **{k: _jsonable(v) for k, v in values.items()}}
        self.jsonl.write(json.dumps(record) + "\n")
        self.jsonl.flush()

    def image(self, step: int, name: str, picture: UInt8[np.ndarray, "_Y _X 3"]) -> None:
        if self.enabled:
            self.writer.add_image(name, picture, step, dataformats="HWC")

    def close(self) -> None:
        if self.enabled:
            self.writer.close()
            self.jsonl.close()


def _jsonable(value: Any) -> Any:
    return value if isinstance(value, int | str) or math.isfinite(value) else None


def comparison_picture(
    predicted: Bool[np.ndarray, "Y X"],
    target: Bool[np.ndarray, "Y X"],
    ignore: Bool[np.ndarray, "Y X"],
    occupied: Bool[np.ndarray, "Y X"],
) -> UInt8[np.ndarray, "Y X 3"]:
    """One BEV picture (row 0 = y_min at the bottom): green both, red predicted only, blue target
    only, grey cells with points, dark yellow ignored cells."""
    picture = np.zeros((*target.shape, 3), dtype=np.uint8)
    picture[occupied] = (90, 90, 90)
    picture[ignore] = (70, 60, 0)
    picture[predicted & target] = (40, 200, 60)
    picture[predicted & ~target] = (220, 50, 50)
    picture[~predicted & target] = (60, 110, 240)
    return picture[::-1]  # y grows upwards
