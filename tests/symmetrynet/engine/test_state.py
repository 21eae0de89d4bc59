"""symmetrynet.engine.state: run position, resume checks, the random generators' states."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest
import torch

from symmetrynet.config import TrainConfig, train_config_from_dict
from symmetrynet.engine.checkpoint import save_checkpoint
from symmetrynet.engine.distributed import Context
from symmetrynet.engine.state import (
    Position,
    load_resume_state,
    resume_position,
    rng_state,
    set_rng_state,
)
from symmetrynet.model import ModelConfig


def test_a_position_comes_back_from_its_dict():
    p = Position(epoch=2, step=5, global_step=17, totals={"total": 1.25}, world_size=2,
                 batch_size=4)  # fmt: skip
    d = p.to_dict()
    assert d == {"epoch": 2, "step": 5, "global_step": 17, "totals": {"total": 1.25},
                 "world_size": 2, "batch_size": 4}  # fmt: skip
    assert Position.from_dict({**d, "future_field": 1}) == p
    assert Position.from_dict({"epoch": 3}) == Position(epoch=3)


def test_a_mid_epoch_checkpoint_of_2_processes_does_not_resume_in_1():
    state = {"position": Position(epoch=1, step=3, world_size=2, batch_size=4).to_dict()}
    with pytest.raises(ValueError, match="saved mid-epoch by 2 process"):
        resume_position(state, Context(), 4)


def test_a_mid_epoch_checkpoint_does_not_resume_at_another_batch_size():
    state = {"position": Position(epoch=1, step=3, world_size=1, batch_size=4).to_dict()}
    with pytest.raises(ValueError, match="at batch size 4; .* \\(this run: 1 at 2\\)"):
        resume_position(state, Context(), 2)


def test_a_mid_epoch_checkpoint_resumes_with_the_same_processes_at_its_step():
    state = {"position": Position(epoch=1, step=3, world_size=2, batch_size=4).to_dict()}
    position = resume_position(state, Context(rank=1, world_size=2), 4)
    assert (position.epoch, position.step) == (1, 3)


def test_a_checkpoint_at_an_epochs_end_resumes_in_any_number_of_processes():
    at_end = {"position": Position(epoch=2, world_size=2, batch_size=4).to_dict()}
    position = resume_position(at_end, Context(), 8)
    assert position.epoch == 2
    assert (position.world_size, position.batch_size) == (1, 8)  # the new run's


def test_an_older_checkpoint_resumes_after_its_finished_epoch():
    position = resume_position({"epoch": 4}, Context(rank=0, world_size=3), 2)
    assert position == Position(epoch=5, world_size=3, batch_size=2)


def _saved_run(tmp_path: Path, **kw) -> TrainConfig:
    cfg = TrainConfig(out=str(tmp_path), epochs=2, lr=1e-3, model=ModelConfig(global_dim=64), **kw)
    save_checkpoint(tmp_path / "last.pt", "symmetrynet", {"config": cfg.to_dict(), "epoch": 1})
    return cfg


def test_a_run_resumes_with_more_epochs_in_a_moved_folder(tmp_path: Path):
    _saved_run(tmp_path / "a")
    (tmp_path / "a").rename(tmp_path / "b")
    cfg = TrainConfig(out=str(tmp_path / "b"), epochs=5, lr=1e-3, model=ModelConfig(global_dim=64))
    state = load_resume_state(tmp_path / "b", "symmetrynet", cfg, train_config_from_dict, "cpu")
    assert state["epoch"] == 1 and state["config"]["epochs"] == 2


def test_a_run_with_another_config_does_not_resume(tmp_path: Path):
    _saved_run(tmp_path)
    cfg = TrainConfig(out=str(tmp_path), epochs=2, lr=1e-4, model=ModelConfig(global_dim=64))
    with pytest.raises(ValueError, match="was trained with another configuration"):
        load_resume_state(tmp_path, "symmetrynet", cfg, train_config_from_dict, "cpu")


def test_a_run_resumes_in_another_precision(tmp_path: Path):
    _saved_run(tmp_path)
    cfg = TrainConfig(
        out=str(tmp_path), epochs=2, lr=1e-3, model=ModelConfig(global_dim=64), amp="bf16"
    )
    load_resume_state(tmp_path, "symmetrynet", cfg, train_config_from_dict, "cpu")
    assert cfg.amp == "bf16"  # the new run's


def test_only_the_trainers_changeable_fields_may_differ(tmp_path: Path):
    _saved_run(tmp_path)
    cfg = TrainConfig(out=str(tmp_path), epochs=2, lr=1e-4, model=ModelConfig(global_dim=64))
    load_resume_state(tmp_path, "symmetrynet", cfg, train_config_from_dict, "cpu", (), ("lr",))
    assert cfg.lr == 1e-4
    cfg.model.global_dim = 32
    with pytest.raises(ValueError, match="was trained with another configuration"):
        load_resume_state(tmp_path, "symmetrynet", cfg, train_config_from_dict, "cpu", (), ("lr",))


def test_derived_fields_take_the_saved_values(tmp_path: Path):
    _saved_run(tmp_path)
    cfg = TrainConfig(out=str(tmp_path), epochs=2, lr=1e-3, model=ModelConfig(global_dim=32))
    derived = ("model.global_dim",)
    load_resume_state(tmp_path, "symmetrynet", cfg, train_config_from_dict, "cpu", derived)
    assert cfg.model.global_dim == 64


def test_rng_states_round_trip():
    state = rng_state()
    draws = (torch.rand(3), np.random.rand(3), random.random())  # noqa: NPY002
    set_rng_state(state)
    again = (torch.rand(3), np.random.rand(3), random.random())  # noqa: NPY002
    assert torch.equal(draws[0], again[0]) and np.array_equal(draws[1], again[1])
    assert draws[2] == again[2]


def test_an_older_rng_state_restores_torch_alone():
    state = {"torch": torch.get_rng_state()}
    first = torch.rand(2)
    set_rng_state(state)
    assert torch.equal(torch.rand(2), first)
