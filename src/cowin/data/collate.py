"""Samples -> one training batch: packed points and per-sample targets (STYLE.md §3.6).

``collate`` is the DataLoader's ``collate_fn``. Points are packed with a batch-index column
(`PointBatch`); targets stay one `Targets` per sample, since each has its own instance count.
The samples themselves ride along on the CPU, for the validation metrics (`gt_record`).
"""

from dataclasses import dataclass

import torch

from cowin.data.targets import Sample
from cowin.structures import PointBatch, Targets


@dataclass(frozen=True)
class TrainBatch:
    """A batch: ``points`` (packed), ``targets`` and ``frame_ids`` per sample, the CPU samples."""

    points: PointBatch
    targets: list[Targets]
    frame_ids: list[str]
    samples: list[Sample]

    def to(self, device: torch.device | str) -> "TrainBatch":
        """Points and targets on ``device``; ``samples`` stay where they are (CPU)."""
        return TrainBatch(
            points=self.points.to(device),
            targets=[targets.to(device) for targets in self.targets],
            frame_ids=self.frame_ids,
            samples=self.samples,
        )


def collate(samples: list[Sample]) -> TrainBatch:
    """Pack a list of samples (any may have no point or no instance) into a `TrainBatch`."""
    return TrainBatch(
        points=PointBatch.from_list([sample.points for sample in samples]),
        targets=[sample.targets for sample in samples],
        frame_ids=[sample.frame_id for sample in samples],
        samples=list(samples),
    )
