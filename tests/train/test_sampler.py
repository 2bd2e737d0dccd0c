"""The training order resumes in the middle of an epoch and splits across ranks."""

from cowin.train.sampler import ResumableSampler


def test_skip_continues_the_same_order() -> None:
    data = list(range(20))
    full = ResumableSampler(data, rank=0, size=1, seed=5)
    full.start_at(3, 0)
    order = list(full)
    resumed = ResumableSampler(data, rank=0, size=1, seed=5)
    resumed.start_at(3, 7)
    assert list(resumed) == order[7:] and len(resumed) == 13
    full.start_at(4, 0)
    assert list(full) != order and sorted(full) == data  # a new epoch, a new permutation


def test_two_ranks_share_one_permutation() -> None:
    data = list(range(10))
    one = ResumableSampler(data, rank=0, size=1, seed=1)
    one.start_at(0, 0)
    ranks = []
    for rank in (0, 1):
        sampler = ResumableSampler(data, rank=rank, size=2, seed=1)
        sampler.start_at(0, 0)
        ranks.append(list(sampler))
    order = list(one)
    assert ranks[0] == order[0::2] and ranks[1] == order[1::2]
