"""symmetrynet.engine.loaders: per-epoch training batches and the ranks' validation shares."""

from __future__ import annotations

import math

import pytest

from symmetrynet.engine.distributed import Context
from symmetrynet.engine.loaders import epoch_loader, validation_loader


@pytest.fixture(scope="module")
def train_set(engine_data, ddp_worker):
    """The worker's training set of ``engine_data`` (64 points, 64-pixel crops)."""
    return ddp_worker.training_set(engine_data)


def _order(train_set, epoch: int, rank: int = 0, world: int = 1) -> list[int]:
    loader, _ = epoch_loader(train_set, 1, 0, 0, epoch, Context(rank=rank, world_size=world))
    return [int(i) for b in loader for i in b.index]


@pytest.fixture(scope="module")
def orders(train_set) -> dict:
    """The samples' order of (epoch, rank, world size), read from the batches."""
    keys = [(0, 0, 1), (1, 0, 1), (0, 0, 2), (0, 1, 2)]
    out = {key: _order(train_set, *key) for key in keys}
    out["again", 1] = _order(train_set, 1)
    return out


def test_every_epoch_reshuffles_all_samples(orders, train_set):
    e0, e1 = orders[0, 0, 1], orders[1, 0, 1]
    assert e0 != e1 and sorted(e0) == sorted(e1) == list(range(len(train_set)))


def test_the_same_epoch_has_the_same_order(orders):
    assert orders["again", 1] == orders[1, 0, 1]


def test_the_ranks_split_the_samples(orders):
    r0, r1 = orders[0, 0, 2], orders[0, 1, 2]
    assert len(r0) == len(r1) and set(r0) | set(r1) == set(orders[0, 0, 1])


def test_the_epochs_steps_count_the_full_batches_of_a_rank(train_set):
    n = len(train_set)
    for world, batch_size in ((1, 2), (2, 2), (1, 3)):
        loader, steps = epoch_loader(train_set, batch_size, 0, 0, 0, Context(0, world))
        assert steps == math.ceil(n / world) // batch_size, (world, batch_size)
        assert len(loader) == steps


def test_a_batch_larger_than_the_share_is_one_step(train_set):
    loader, steps = epoch_loader(train_set, len(train_set) + 5, 0, 0, 0, Context())
    assert steps == 1 and len(loader) == 1


def test_skip_leaves_out_the_first_batches_of_the_same_order(train_set):
    full, _ = epoch_loader(train_set, 2, 0, 0, 1, Context())
    rest, steps = epoch_loader(train_set, 2, 0, 0, 1, Context(), skip=2)
    assert list(rest.sampler) == list(full.sampler)[4:]
    assert steps == len(train_set) // 2  # the steps of the whole epoch


@pytest.mark.parametrize(
    ("rank", "world", "limit", "expected"),
    [(0, 1, 0, None), (0, 1, 3, [0, 1, 2]), (1, 2, 5, [1, 3]), (0, 2, 5, [0, 2, 4])],
)
def test_validation_takes_every_world_sizeth_of_the_first_items(
    train_set, rank, world, limit, expected
):
    loader = validation_loader(train_set, 2, 0, 0, limit, Context(rank, world))
    assert list(loader.sampler) == (expected or list(range(len(train_set))))
