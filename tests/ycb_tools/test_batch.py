"""ycb_tools.batch: collate stacks sample dicts into a Batch; Batch.to moves its tensors."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from ycb_tools.batch import Batch, collate

N, M, S, KR, KA = 5, 4, 8, 3, 1


def _sample(i: int) -> dict:
    """A PoseDataset-like item whose values all derive from ``i``."""
    f = torch.float32
    return {
        "points": torch.full((N, 3), float(i), dtype=f),
        "choose": torch.arange(N, dtype=torch.int64) + i,
        "pixel_rc": torch.full((N, 2), i, dtype=torch.int64),
        "img": torch.full((3, S, S), -float(i), dtype=f),
        "box": torch.tensor([0, 40, 40 * i, 40 * i + 40], dtype=torch.int64),
        "model_points": torch.zeros((M, 3), dtype=f),
        "target": torch.ones((M, 3), dtype=f),
        "R": torch.eye(3, dtype=f),
        "t": torch.tensor([0.0, 0.0, 1.0 + i], dtype=f),
        "class_id": torch.tensor(i + 1, dtype=torch.int64),
        "ref_point": torch.zeros((KR, 3), dtype=f),
        "ref_normal": torch.zeros((KR, 3), dtype=f),
        "ref_valid": torch.tensor([True, i == 1, False]),
        "rot_point": torch.zeros((KA, 3), dtype=f),
        "rot_axis": torch.zeros((KA, 3), dtype=f),
        "rot_order": torch.tensor([0], dtype=torch.int64),
        "rot_valid": torch.tensor([i == 0]),
        "frame": f"data_syn/{i:06d}",
        "index": torch.tensor(10 + i, dtype=torch.int64),
    }


@pytest.fixture
def batch() -> Batch:
    return collate([_sample(0), _sample(1)])


SHAPES = {
    "points": ((2, N, 3), torch.float32),
    "choose": ((2, N), torch.int64),
    "pixel_rc": ((2, N, 2), torch.int64),
    "img": ((2, 3, S, S), torch.float32),
    "box": ((2, 4), torch.int64),
    "model_points": ((2, M, 3), torch.float32),
    "target": ((2, M, 3), torch.float32),
    "R": ((2, 3, 3), torch.float32),
    "t": ((2, 3), torch.float32),
    "class_id": ((2,), torch.int64),
    "ref_point": ((2, KR, 3), torch.float32),
    "ref_normal": ((2, KR, 3), torch.float32),
    "ref_valid": ((2, KR), torch.bool),
    "rot_point": ((2, KA, 3), torch.float32),
    "rot_axis": ((2, KA, 3), torch.float32),
    "rot_order": ((2, KA), torch.int64),
    "rot_valid": ((2, KA), torch.bool),
    "index": ((2,), torch.int64),
}


def test_collate_gives_a_batch_of_every_field(batch: Batch):
    assert isinstance(batch, Batch)
    assert {f.name for f in dataclasses.fields(Batch)} == {*SHAPES, "frame"}


@pytest.mark.parametrize("name", list(SHAPES))
def test_collated_shape_and_dtype(batch: Batch, name: str):
    shape, dtype = SHAPES[name]
    value = getattr(batch, name)
    assert tuple(value.shape) == shape and value.dtype == dtype


def test_collate_stacks_in_sample_order(batch: Batch):
    assert batch.points[:, 0, 0].tolist() == [0.0, 1.0]
    assert batch.box[:, 2].tolist() == [0, 40]
    assert batch.class_id.tolist() == [1, 2] and batch.index.tolist() == [10, 11]
    assert batch.ref_valid.tolist() == [[True, False, False], [True, True, False]]


def test_collate_keeps_the_frame_names_as_a_list(batch: Batch):
    assert batch.frame == ["data_syn/000000", "data_syn/000001"]


def test_len_is_the_number_of_samples(batch: Batch):
    assert len(batch) == 2
    assert len(collate([_sample(k) for k in range(5)])) == 5


def test_to_moves_every_tensor(batch: Batch, device: str):
    moved = batch.to(device)
    for name in SHAPES:
        assert getattr(moved, name).device.type == device, name
    torch.testing.assert_close(moved.t.cpu(), batch.t)


def test_to_keeps_the_names_and_the_original(batch: Batch):
    moved = batch.to("meta")  # a device every torch has, where tensors hold no data
    assert moved is not batch and isinstance(moved, Batch)
    assert moved.frame == ["data_syn/000000", "data_syn/000001"]
    assert moved.points.device.type == "meta" and tuple(moved.points.shape) == (2, N, 3)
    assert batch.points.device.type == "cpu"


def test_collate_of_an_incomplete_sample_names_the_field():
    sample = _sample(0)
    del sample["frame"]
    with pytest.raises(TypeError, match="'frame'"):
        collate([sample])
