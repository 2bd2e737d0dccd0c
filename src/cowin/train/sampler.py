"""The training order: `DistributedSampler`'s shuffle, resumable in the middle of an epoch.

The order of epoch ``e`` depends only on ``(seed, e)`` and the rank's share, so a run resumed at
step k draws the very samples the uninterrupted run would have drawn after step k.
"""

from collections.abc import Iterator, Sized

from torch.utils.data import DistributedSampler


class ResumableSampler(DistributedSampler):
    """A `DistributedSampler` (``drop_last``) that starts ``skip`` samples into its epoch."""

    def __init__(self, dataset: Sized, *, rank: int, size: int, seed: int) -> None:
        super().__init__(
            dataset, num_replicas=size, rank=rank, shuffle=True, seed=seed, drop_last=True
        )
        self.skip = 0

    def start_at(self, epoch: int, skip: int) -> None:
        self.set_epoch(epoch)
        self.skip = skip

    def __iter__(self) -> Iterator[int]:
        order = list(super().__iter__())
        return iter(order[self.skip :])

    def __len__(self) -> int:
        return self.num_samples - self.skip
